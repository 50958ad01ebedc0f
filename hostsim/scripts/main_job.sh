#!/usr/bin/env bash
# The main job: the paper's experiment end to end, on this machine.
#   oracle demonstrations → K by leave-one-demonstration-out → GMM → tables compiled into the
#   firmware → every experiment → docs/results.md and docs/results/*.png
# Deterministic; progress on stdout. Run from anywhere; needs the packages of toolchain/install-deps.sh.
#
#   main_job.sh                 the firmware core in-process, behind the loopback CAN bus
#   main_job.sh --vcan vcan0    the firmware as separate ilvs-firmware processes over that SocketCAN
#                               interface (a kernel with vcan: ip link add dev vcan0 type vcan)
set -euo pipefail
vcan=""
while [ $# -gt 0 ]; do
  case $1 in
    --vcan) vcan=${2:?--vcan needs an interface}; shift 2 ;;
    *) echo "usage: $0 [--vcan IFACE]" >&2; exit 2 ;;
  esac
done
cd "$(dirname "$0")/../.."
out=build/main_job
mkdir -p "$out"
start=$(date +%s)
step() { echo; echo "== [$(( $(date +%s) - start )) s] $*"; }

step "1/5 build the simulation and the exporter"
cmake --preset host > "$out/configure.log"
cmake --build --preset host --target ilvs-sim ilvs-export

step "2/5 record the oracle's 3 demonstrations (paper eq. 3) in the Simbody work cell"
build/host/bin/ilvs-sim record-demos hostsim/scenarios/demonstrations.toml -o "$out/demos.csv"

step "3/5 choose K by leave-one-demonstration-out error and train the GMM"
build/host/bin/ilvs-export train "$out/demos.csv" -o "$out/model.json" --components auto -q | tee "$out/train.log"

step "4/5 compile the model's tables into the firmware (a build of its own)"
cmake -S . -B "$out/build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DILVS_MODEL_JSON="$PWD/$out/model.json" > "$out/configure-model.log"
cmake --build "$out/build" --target ilvs-experiments ilvs-firmware
build/host/bin/ilvs-export check "$out/model.json" --header "$out/build/generated/model/default_model_tables.hpp"

step "5/5 run the experiments"
chosen=$(grep -o "chosen K = [0-9]*" "$out/train.log" | head -1)
link=()
[ -n "$vcan" ] && link=(--can "$vcan" --firmware "$out/build/bin/ilvs-firmware")
"$out/build/bin/ilvs-experiments" "${link[@]}" --out docs/results.md --figures docs/results --logs "$out/logs" \
  --demos "$out/demos.csv" \
  --model-note "trained by this run on its own 3 oracle demonstrations (${chosen#chosen }, \`ilvs-export train --components auto\`, defaults), compiled into the firmware build in $out/build."
step "done: docs/results.md"
