// can-utils' candump log format, one frame per line:
//
//   (1436509052.249713) vcan0 101#11223344AABBCCDD
//
// the time in seconds with 6 decimals, the interface, the 3-digit hex standard ID and the data
// bytes in hex. canplayer, candump -L and python-can read and write it. Only classic frames with
// standard IDs are ilvs frames; other lines are reported as not ilvs (extended IDs, remote frames,
// CAN FD "##"), not as errors.
//
// Error contract: parseCandumpLine() returns kMalformed with a reason for anything that is not a
// candump line; it never throws.
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>

#include "ilvs/protocol/can_protocol.hpp"

namespace ilvs::port {

struct CandumpEntry {
  std::uint64_t time_us = 0;
  std::string interface;
  can::CanFrame frame{};
};

enum class CandumpParse { kFrame, kNotIlvs, kMalformed };

// Writes one line into `out` (at least kCandumpLineMax bytes); returns its length, newline included.
inline constexpr std::size_t kCandumpLineMax = 64;
std::size_t formatCandumpLine(std::uint64_t time_us, const char* interface, const can::CanFrame& frame, char* out);

CandumpParse parseCandumpLine(const std::string& line, CandumpEntry& entry, std::string& reason);

// A log file written from a real-time loop: the buffer is allocated once at open, lines are
// formatted without allocating, and the OS sees a write only when the buffer fills.
class CandumpWriter {
 public:
  CandumpWriter() = default;
  CandumpWriter(const CandumpWriter&) = delete;
  CandumpWriter& operator=(const CandumpWriter&) = delete;
  ~CandumpWriter();
  bool open(const std::string& path, const std::string& interface, std::string& error);
  void write(std::uint64_t time_us, const can::CanFrame& frame);
  void close();
  bool isOpen() const { return file_ != nullptr; }

 private:
  std::FILE* file_ = nullptr;
  char* buffer_ = nullptr;
  char interface_[24] = {};
};

}  // namespace ilvs::port
