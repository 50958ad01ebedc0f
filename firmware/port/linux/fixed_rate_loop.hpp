// A fixed-rate loop on CLOCK_MONOTONIC with absolute deadlines: period k starts at t0 + k·T
// whatever the work took, so the rate does not drift. A period whose deadline has already passed
// by more than a whole period when the loop comes back is missed: it is counted as an overrun and
// skipped (the loop does not try to catch up with a burst of late steps).
#pragma once

#include <cstdint>
#include <ctime>

namespace ilvs::port {

class FixedRateLoop {
 public:
  explicit FixedRateLoop(std::uint64_t period_ns) : period_ns_(period_ns) {
    clock_gettime(CLOCK_MONOTONIC, &next_);
  }

  // Sleeps until the next deadline and returns it [µs, CLOCK_MONOTONIC]. Returns early (false in
  // `on_time`) only if a signal interrupted the sleep: the caller checks its stop flag.
  std::uint64_t waitNext(bool& on_time) {
    advance(next_, period_ns_);
    timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    const std::int64_t late_ns = difference_ns(now, next_);
    if (late_ns > static_cast<std::int64_t>(period_ns_)) {
      const auto missed = static_cast<std::uint64_t>(late_ns) / period_ns_;
      overruns_ += static_cast<std::uint32_t>(missed);
      advance(next_, missed * period_ns_);
    }
    on_time = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next_, nullptr) == 0;
    return static_cast<std::uint64_t>(next_.tv_sec) * 1000000u + static_cast<std::uint64_t>(next_.tv_nsec) / 1000u;
  }

  std::uint32_t overruns() const { return overruns_; }
  std::uint64_t periodNs() const { return period_ns_; }

 private:
  static void advance(timespec& t, std::uint64_t ns) {
    const std::uint64_t total = static_cast<std::uint64_t>(t.tv_nsec) + ns;
    t.tv_sec += static_cast<time_t>(total / 1000000000u);
    t.tv_nsec = static_cast<long>(total % 1000000000u);
  }
  static std::int64_t difference_ns(const timespec& a, const timespec& b) {  // a − b
    return (static_cast<std::int64_t>(a.tv_sec) - b.tv_sec) * 1000000000 + (a.tv_nsec - b.tv_nsec);
  }

  std::uint64_t period_ns_;
  timespec next_{};
  std::uint32_t overruns_ = 0;
};

}  // namespace ilvs::port
