// Linux clocks for the firmware's port: CLOCK_MONOTONIC as the control clock, CLOCK_REALTIME only
// to compare with the kernel's CAN receive timestamps.
#pragma once

#include <cstdint>
#include <ctime>

#include "port/clock.hpp"

namespace ilvs::port {

inline std::uint64_t microsecondsOf(const timespec& t) {
  return static_cast<std::uint64_t>(t.tv_sec) * 1000000u + static_cast<std::uint64_t>(t.tv_nsec) / 1000u;
}

inline std::uint64_t monotonicNowUs() {
  timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return microsecondsOf(t);
}

inline std::uint64_t realtimeNowUs() {
  timespec t;
  clock_gettime(CLOCK_REALTIME, &t);
  return microsecondsOf(t);
}

class MonotonicClock final : public Clock {
 public:
  std::uint64_t now_us() override { return monotonicNowUs(); }
};

}  // namespace ilvs::port
