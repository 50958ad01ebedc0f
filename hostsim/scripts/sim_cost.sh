#!/usr/bin/env bash
# Instructions per unit of the simulated work cell, old path against new (bench-sim count, under
# valgrind's callgrind): each unit is run at two counts and the difference divided, so the
# process's set-up (URDF, Simbody, libapriltag's tables) is not counted. Deterministic: the same
# binary gives the same counts on any machine.
#   sim_cost.sh [BUILD_DIR]        every unit (the rendered 10 s runs take some minutes)
#   SIM_COST_UNITS="tick frame" sim_cost.sh   those units only (sensor-frame, sensor-run: the
#                                  rendered frame and run with the sensor model, not by default)
set -euo pipefail
build=${1:-build/host}
bench=$build/bin/bench-sim
[ -x "$bench" ] || { echo "sim_cost: $bench is missing (cmake --build --preset host --target bench-sim)" >&2; exit 1; }
command -v valgrind > /dev/null || { echo "sim_cost: valgrind is missing (bash toolchain/install-deps.sh)" >&2; exit 1; }
units=${SIM_COST_UNITS:-tick frame ideal-run rendered-run}

instructions() {  # UNIT PATH N → instructions of the whole process
  valgrind --tool=callgrind --callgrind-out-file=/dev/null "$bench" count "$1" "$2" "$3" 2>&1 |
    awk '/Collected :/ {print $NF}'
}

printf '| unit | count | old [instructions per unit] | new | new / old |\n|---|---|---|---|---|\n'
for unit in $units; do
  case $unit in
    tick) low=1000 high=3000 ;;
    frame | sensor-frame) low=10 high=40 ;;
    *) low=0 high=1 ;;
  esac
  declare -A per=()
  for path in old new; do
    a=$(instructions "$unit" "$path" "$low")
    b=$(instructions "$unit" "$path" "$high")
    [ -n "$a" ] && [ -n "$b" ] || { echo "sim_cost: bench-sim count $unit $path failed" >&2; exit 1; }
    per[$path]=$(( (b - a) / (high - low) ))
  done
  printf '| %s | %d − %d | %d | %d | %.3f |\n' "$unit" "$high" "$low" "${per[old]}" "${per[new]}" \
    "$(echo "${per[new]} / ${per[old]}" | bc -l)"
done
