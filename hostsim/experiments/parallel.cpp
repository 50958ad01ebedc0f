#include "parallel.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <exception>
#include <mutex>
#include <ostream>
#include <thread>
#include <vector>

namespace ilvs::sim {

unsigned defaultThreads() { return std::max(1u, std::thread::hardware_concurrency()); }

void runParallel(std::size_t count, const std::function<void(std::size_t)>& task, std::ostream* progress,
                 const std::string& what, unsigned threads, double every_s) {
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  std::atomic<std::size_t> next{0}, done{0};
  std::mutex mutex;  // the progress stream and the first error
  std::exception_ptr error;
  double last_report = 0;
  auto report = [&](bool final) {
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    if (!final && elapsed - last_report < every_s) return;
    last_report = elapsed;
    const std::size_t d = done.load();
    char line[200];
    if (final || d == 0) {
      std::snprintf(line, sizeof line, "  %s: %zu/%zu runs, %.0f s\n", what.c_str(), d, count, elapsed);
    } else {
      std::snprintf(line, sizeof line, "  %s: %zu/%zu runs, %.0f s, about %.0f s to go\n", what.c_str(), d, count, elapsed,
                    elapsed / double(d) * double(count - d));
    }
    *progress << line << std::flush;
  };
  auto worker = [&] {
    for (std::size_t i = next++; i < count; i = next++) {
      try {
        task(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!error) error = std::current_exception();
        next = count;  // stop handing out work
      }
      ++done;
      if (progress != nullptr) {
        std::lock_guard<std::mutex> lock(mutex);
        report(false);
      }
    }
  };
  const unsigned n = std::max(1u, std::min<unsigned>(threads == 0 ? defaultThreads() : threads,
                                                     static_cast<unsigned>(std::max<std::size_t>(count, 1))));
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < n; ++t) pool.emplace_back(worker);
  worker();
  for (std::thread& th : pool) th.join();
  if (error) std::rethrow_exception(error);
  if (progress != nullptr) report(true);
}

}  // namespace ilvs::sim
