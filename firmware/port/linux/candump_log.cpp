#include "port/linux/candump_log.hpp"

#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cstring>

namespace ilvs::port {

namespace {
constexpr char kHex[] = "0123456789ABCDEF";

int hexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}
}  // namespace

std::size_t formatCandumpLine(std::uint64_t time_us, const char* interface, const can::CanFrame& frame, char* out) {
  const int head = std::snprintf(out, kCandumpLineMax, "(%llu.%06llu) %.16s %03X#",
                                 static_cast<unsigned long long>(time_us / 1000000u),
                                 static_cast<unsigned long long>(time_us % 1000000u), interface,
                                 static_cast<unsigned>(frame.id & 0x7FFu));
  std::size_t n = head > 0 ? static_cast<std::size_t>(head) : 0;
  const int dlc = frame.dlc <= 8 ? frame.dlc : 8;
  for (int i = 0; i < dlc && n + 3 < kCandumpLineMax; ++i) {
    out[n++] = kHex[frame.data[i] >> 4];
    out[n++] = kHex[frame.data[i] & 0x0F];
  }
  out[n++] = '\n';
  out[n] = '\0';
  return n;
}

CandumpParse parseCandumpLine(const std::string& line, CandumpEntry& entry, std::string& reason) {
  // (seconds.micros)
  const std::size_t open = line.find('(');
  const std::size_t close = line.find(')');
  if (open != 0 || close == std::string::npos) {
    reason = "expected '(seconds.microseconds)' at the start";
    return CandumpParse::kMalformed;
  }
  const std::string stamp = line.substr(1, close - 1);
  const std::size_t dot = stamp.find('.');
  if (dot == std::string::npos || dot == 0 || stamp.size() - dot - 1 != 6 ||
      stamp.find_first_not_of("0123456789.") != std::string::npos) {
    reason = "timestamp '" + stamp + "' is not seconds with 6 decimals";
    return CandumpParse::kMalformed;
  }
  entry.time_us = std::strtoull(stamp.substr(0, dot).c_str(), nullptr, 10) * 1000000u +
                  std::strtoull(stamp.substr(dot + 1).c_str(), nullptr, 10);
  // interface
  std::size_t at = close + 1;
  while (at < line.size() && line[at] == ' ') ++at;
  const std::size_t space = line.find(' ', at);
  if (space == std::string::npos || space == at) {
    reason = "expected an interface name and a frame after the timestamp";
    return CandumpParse::kMalformed;
  }
  entry.interface = line.substr(at, space - at);
  at = space + 1;
  std::string frame = line.substr(at);
  while (!frame.empty() && std::isspace(static_cast<unsigned char>(frame.back()))) frame.pop_back();
  // Optional trailing flags of newer can-utils (" R", " T"): the frame is the first word.
  const std::size_t end = frame.find(' ');
  if (end != std::string::npos) frame.resize(end);
  const std::size_t hash = frame.find('#');
  if (hash == std::string::npos || hash == 0) {
    reason = "frame '" + frame + "' is not ID#DATA";
    return CandumpParse::kMalformed;
  }
  const std::string id = frame.substr(0, hash);
  const std::string data = frame.substr(hash + 1);
  for (char c : id) {
    if (hexValue(c) < 0) {
      reason = "CAN ID '" + id + "' is not hexadecimal";
      return CandumpParse::kMalformed;
    }
  }
  if (id.size() != 3) return CandumpParse::kNotIlvs;  // 8 digits: an extended ID
  if (!data.empty() && (data[0] == '#' || data[0] == 'R' || data[0] == 'r')) return CandumpParse::kNotIlvs;  // FD, remote
  if (data.size() % 2 != 0 || data.size() > 16) {
    reason = "data '" + data + "' is not 0 to 8 hex bytes";
    return CandumpParse::kMalformed;
  }
  entry.frame = can::CanFrame{};
  entry.frame.id = static_cast<std::uint32_t>(std::strtoul(id.c_str(), nullptr, 16));
  if (entry.frame.id > 0x7FFu) {
    reason = "standard ID " + id + " is above 0x7FF";
    return CandumpParse::kMalformed;
  }
  entry.frame.dlc = static_cast<std::uint8_t>(data.size() / 2);
  for (std::size_t i = 0; i < data.size(); i += 2) {
    const int hi = hexValue(data[i]);
    const int lo = hexValue(data[i + 1]);
    if (hi < 0 || lo < 0) {
      reason = "data '" + data + "' is not hexadecimal";
      return CandumpParse::kMalformed;
    }
    entry.frame.data[i / 2] = static_cast<std::uint8_t>(hi * 16 + lo);
  }
  return CandumpParse::kFrame;
}

CandumpWriter::~CandumpWriter() { close(); }

bool CandumpWriter::open(const std::string& path, const std::string& interface, std::string& error) {
  close();
  file_ = std::fopen(path.c_str(), "w");
  if (file_ == nullptr) {
    error = path + ": " + std::strerror(errno);
    return false;
  }
  constexpr std::size_t kBufferBytes = 1 << 20;
  buffer_ = static_cast<char*>(std::malloc(kBufferBytes));
  if (buffer_ != nullptr) std::setvbuf(file_, buffer_, _IOFBF, kBufferBytes);
  std::snprintf(interface_, sizeof interface_, "%s", interface.c_str());
  return true;
}

void CandumpWriter::write(std::uint64_t time_us, const can::CanFrame& frame) {
  if (file_ == nullptr) return;
  char line[kCandumpLineMax + 1];
  const std::size_t n = formatCandumpLine(time_us, interface_, frame, line);
  std::fwrite(line, 1, n, file_);
}

void CandumpWriter::close() {
  if (file_ != nullptr) std::fclose(file_);
  file_ = nullptr;
  std::free(buffer_);
  buffer_ = nullptr;
}

}  // namespace ilvs::port
