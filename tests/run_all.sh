#!/bin/bash
# Every test of the project, preset by preset: configure, build, test. Stops at the first failure.
#   host       everything, natively (unit, closed-loop, sklearn cross-checks, the vcan HIL VM,
#              the firmware and protocol tests once more under valgrind memcheck)
#   asan       the same suite under AddressSanitizer + UndefinedBehaviorSanitizer (HIL and valgrind aside)
#   fuzz       the libFuzzer harnesses, each for a bounded time from its checked-in corpus (clang)
#   aarch64    the firmware, its Linux port and their tests, cross-compiled, under qemu-aarch64
#   cortex-m7  the bare-metal test and control images under qemu-system-arm
# Usage: bash tests/run_all.sh [PRESET ...]   (default: all of them, in this order)
set -euo pipefail
cd "$(dirname "$0")/.."

presets=("$@")
((${#presets[@]})) || presets=(host asan fuzz aarch64 cortex-m7)

summary=()
for preset in "${presets[@]}"; do
  start=$SECONDS
  echo "=== $preset: configure, build, test"
  cmake --preset "$preset"
  cmake --build --preset "$preset"
  built=$SECONDS
  ctest --preset "$preset"
  summary+=("$preset: passed in $((SECONDS - start)) s (configure and build $((built - start)) s, tests $((SECONDS - built)) s)")
  # What the HIL could not judge on this run (a starved VM): said here, not only in its test logs.
  notes=build/$preset/hil/hil-notes.txt
  if [ -s "$notes" ]; then while IFS= read -r line; do summary+=("  $line"); done < "$notes"; fi
done
printf '%s\n' "=== all passed" "${summary[@]}"
