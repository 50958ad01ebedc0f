// ilvs-firmware as a child process on a SocketCAN interface, configured for a scenario's
// controller: how the experiments run with the firmware as a separate process over vcan.
#pragma once

#include <string>
#include <sys/types.h>

#include "scenario.hpp"

namespace ilvs::sim {

class FirmwareProcess {
 public:
  // Starts `binary --can interface` with the settings' mode, λ, k_i and rate (and --sync), and
  // `--key key_path` (empty: --no-auth), its output going to `output_path`; returns once the
  // firmware is up on the bus. Throws std::runtime_error if it cannot start or exits at once (its
  // output is in the message).
  FirmwareProcess(const std::string& binary, const std::string& interface, const ControllerSettings& settings,
                  bool bus_synchronous, const std::string& output_path, const std::string& key_path);
  ~FirmwareProcess();
  FirmwareProcess(const FirmwareProcess&) = delete;
  FirmwareProcess& operator=(const FirmwareProcess&) = delete;

  // SIGTERM, then waits (SIGKILL after 5 s). Returns the exit status; the output file has the
  // firmware's metrics line.
  int stop();

 private:
  pid_t pid_ = -1;
  std::string output_path_;
};

// The text of a file, for error messages and metrics ("" if it cannot be read).
std::string readTextFile(const std::string& path);

}  // namespace ilvs::sim
