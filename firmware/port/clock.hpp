// The firmware's view of time: a monotonic microsecond clock provided by the port.
// Real-time: now_us() is non-blocking and does not allocate.
#pragma once

#include <cstdint>

namespace ilvs::port {

class Clock {
 public:
  virtual std::uint64_t now_us() = 0;  // monotonic, never goes backwards

 protected:
  ~Clock() = default;
};

}  // namespace ilvs::port
