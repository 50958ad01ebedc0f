// Invariant checks for the fuzz harnesses: a violation traps, so libFuzzer reports it with the
// input that caused it (and saves that input as a crash file).
#pragma once

#include <cstdio>

[[noreturn]] inline void fuzzInvariantViolated(const char* file, int line, const char* what) {
  std::fprintf(stderr, "%s:%d: invariant violated: %s\n", file, line, what);
  std::fflush(stderr);
  __builtin_trap();
}

#define FUZZ_CHECK(condition)                                                    \
  do {                                                                           \
    if (!(condition)) fuzzInvariantViolated(__FILE__, __LINE__, #condition);     \
  } while (0)
