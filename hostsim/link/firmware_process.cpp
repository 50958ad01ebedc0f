#include "firmware_process.hpp"

#include "can_link.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <vector>

namespace ilvs::sim {

namespace {
std::string number(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.17g", value);
  return text;
}
}  // namespace

std::string readTextFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

FirmwareProcess::FirmwareProcess(const std::string& binary, const std::string& interface,
                                 const ControllerSettings& settings, bool bus_synchronous,
                                 const std::string& output_path, const std::string& key_path)
    : output_path_(output_path) {
  std::vector<std::string> args = {binary,   "--can",  interface,   "--mode", compensationModeName(compensationModeOf(settings.kind)),
                                   "--lambda", number(settings.lambda), "--ki", number(settings.integral_gain),
                                   "--rate", number(settings.rate_hz)};
  if (bus_synchronous) args.push_back("--sync");
  if (key_path.empty()) {
    args.push_back("--no-auth");
  } else {
    args.push_back("--key");
    args.push_back(key_path);
  }
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  const int out = ::open(output_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (out < 0) throw std::runtime_error(output_path + ": cannot write the firmware's output");
  pid_ = ::fork();
  if (pid_ < 0) {
    ::close(out);
    throw std::runtime_error("fork failed");
  }
  if (pid_ == 0) {
    ::dup2(out, STDOUT_FILENO);
    ::dup2(out, STDERR_FILENO);
    ::execv(argv[0], argv.data());
    std::fprintf(stderr, "ilvs-sim: cannot run %s\n", argv[0]);
    ::_exit(127);
  }
  ::close(out);
  // Up once it has printed its banner (after opening the bus); gone if it exited.
  for (int i = 0; i < 500; ++i) {
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      throw std::runtime_error("ilvs-firmware exited at start: " + readTextFile(output_path));
    }
    const std::string text = readTextFile(output_path);
    if (text.find("ilvs-firmware: bus-synchronous on ") != std::string::npos ||
        text.find("ilvs-firmware: free-running on ") != std::string::npos) {
      return;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  stop();
  throw std::runtime_error("ilvs-firmware did not come up within 5 s: " + readTextFile(output_path));
}

FirmwareProcess::~FirmwareProcess() { stop(); }

int FirmwareProcess::stop() {
  if (pid_ < 0) return -1;
  ::kill(pid_, SIGTERM);
  int status = 0;
  for (int i = 0; i < 500; ++i) {
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ::kill(pid_, SIGKILL);
  ::waitpid(pid_, &status, 0);
  pid_ = -1;
  return 137;
}

}  // namespace ilvs::sim
