// Independent simulation runs spread over the cores, with progress on long steps: "runs done of
// total, elapsed, estimate" lines at most every few seconds. Each task's result depends on its
// inputs only, so the order the threads take them in changes nothing.
#pragma once

#include <cstddef>
#include <functional>
#include <iosfwd>
#include <string>

namespace ilvs::sim {

// Calls `task(i)` for i in 0..count−1 on `threads` threads (0: one per core). The first exception
// a task throws is rethrown here once every thread has stopped. `progress` (may be null) gets a
// line per `every_s` seconds, prefixed with `what`.
void runParallel(std::size_t count, const std::function<void(std::size_t)>& task, std::ostream* progress,
                 const std::string& what, unsigned threads = 0, double every_s = 10.0);

unsigned defaultThreads();  // one per core, at least 1

}  // namespace ilvs::sim
