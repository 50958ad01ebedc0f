#!/usr/bin/env bash
# The main job: the paper's experiment end to end, on this machine, and ILVS+ beside it.
#   oracle demonstrations → K by leave-one-demonstration-out → GMM (the paper's ILVS)
#   → ILVS+: the oracle over a plan of envelope cases, then DAgger rounds (ILVS+ drives, the oracle
#     labels) → its GMM added to the model (and the paper's GMM on the oracle's envelope runs, for
#     experiment 7's ablation) → tables compiled into the firmware → every experiment
#   → docs/results.md and docs/results/*.png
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

plan_cases=60    # ILVS+'s demonstration plan: envelope cases per round (seeds 101, 102, ...)
dagger_rounds=2

step "1/6 build the simulation, the experiments and the exporter"
cmake --preset host > "$out/configure.log"
cmake --build --preset host --target ilvs-sim ilvs-export ilvs-experiments

step "2/6 record the oracle's 3 demonstrations (paper eq. 3) in the Simbody work cell"
build/host/bin/ilvs-sim record-demos hostsim/scenarios/demonstrations.toml -o "$out/demos.csv"

step "3/6 choose K by leave-one-demonstration-out error and train the GMM"
build/host/bin/ilvs-export train "$out/demos.csv" -o "$out/model.json" --components auto -q | tee "$out/train.log"

step "4/6 ILVS+: the oracle on $plan_cases envelope cases, then $dagger_rounds DAgger rounds"
samples=()
for round in $(seq 0 "$dagger_rounds"); do
  learner=()
  [ "$round" -gt 0 ] && learner=(--learner "$out/plus_round$((round - 1)).json")
  echo "round $round: $([ "$round" -eq 0 ] && echo "the oracle drives" || echo "ILVS+ of round $((round - 1)) drives, the oracle labels")"
  build/host/bin/ilvs-experiments --model "$out/model.json" --record-plus "$out/plus_samples$round.csv" \
    --plan-count "$plan_cases" --plan-seed $((101 + round)) "${learner[@]}"
  samples+=("$out/plus_samples$round.csv")
  if [ "$round" -eq 0 ]; then
    # Experiment 7's ablation: the paper's GMM on the same oracle runs (their epsilon and rho*), K by
    # 5 folds. K 1..8: the held-out error is flat beyond K = 3, and the grid to 15 chose 3 as well (in 14 s, not 3).
    echo "the paper's GMM on the oracle's runs of round 0 (experiment 7's ablation)"
    build/host/bin/ilvs-export train "$out/plus_samples0.csv" --folds 5 --max-k 8 -o "$out/envelope_ilvs.json" -q \
      | tee "$out/train_envelope_ilvs.log" | tail -1
  fi
  build/host/bin/ilvs-export train-plus "${samples[@]}" --base "$out/model.json" -o "$out/plus_round$round.json" -q \
    | tee "$out/train_plus$round.log"
done
# The default model is the oracle round's: the DAgger rounds' model is experiment 7's ablation row
# (docs/ilvs_plus.md: on the reduced check's speed step it took 1.55 s, past the 1.5 s target).
cp "$out/plus_round0.json" "$out/default_model.json"
# Experiment 7's ablation of the sensor handling: the oracle round again, its trust's input raw
# (not in units of the noise), and on a plan at one sensor (0.3 px, 30 Hz, no latency).
for variant in raw-input fixed-sensor; do
  flag=--plus-raw-input
  [ "$variant" = fixed-sensor ] && flag=--plan-fixed-sensor
  echo "the oracle round, $variant (experiment 7's ablation)"
  build/host/bin/ilvs-experiments --model "$out/model.json" --record-plus "$out/plus_samples_$variant.csv" \
    --plan-count "$plan_cases" --plan-seed 101 "$flag"
  build/host/bin/ilvs-export train-plus "$out/plus_samples_$variant.csv" --base "$out/model.json" \
    -o "$out/plus_$variant.json" -q | tee "$out/train_plus_$variant.log" | tail -1
done

step "5/6 compile the model's tables (the paper's GMM and ILVS+'s) into the firmware"
# The build is deterministic: tables equal to build/host's compiled-in ones (the checked-in model,
# when this run reproduced it) need no build of their own.
bin=$out/build/bin
if build/host/bin/ilvs-export check "$out/default_model.json" --header build/host/generated/model/default_model_tables.hpp \
    > "$out/check-model.log" 2>&1; then
  cmake --build --preset host --target ilvs-firmware
  bin=build/host/bin
  echo "the tables this run trained are build/host's compiled-in ones ($(grep -o 'CRC-32 0x[0-9A-F]*' "$out/check-model.log" | head -1)): using build/host"
else
  cmake -S . -B "$out/build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DILVS_MODEL_JSON="$PWD/$out/default_model.json" > "$out/configure-model.log"
  cmake --build "$out/build" --target ilvs-experiments ilvs-firmware
  build/host/bin/ilvs-export check "$out/default_model.json" --header "$out/build/generated/model/default_model_tables.hpp"
fi

step "6/6 run the experiments"
chosen=$(grep -o "chosen K = [0-9]*" "$out/train.log" | head -1)
chosen_plus=$(grep -o "chosen K = [0-9]*" "$out/train_plus0.log" | head -1)
link=()
if [ -n "$vcan" ]; then
  # Authenticated frames: a fresh link key for this run's firmware processes and the simulation
  # (in-process, each run draws its own).
  ( umask 077; od -An -tx1 -N16 /dev/urandom | tr -d ' \n' > "$out/link.key" )
  link=(--can "$vcan" --key "$out/link.key" --firmware "$bin/ilvs-firmware")
fi
"$bin/ilvs-experiments" "${link[@]}" --out docs/results.md --figures docs/results --logs "$out/logs" \
  --demos "$out/demos.csv" --plus-dagger-model "$out/plus_round$dagger_rounds.json" --envelope-ilvs "$out/envelope_ilvs.json" \
  --plus-raw-input-model "$out/plus_raw-input.json" --plus-fixed-sensor-model "$out/plus_fixed-sensor.json" \
  --model-note "trained by this run: the paper's GMM on its own 3 oracle demonstrations (${chosen#chosen }, \`ilvs-export train --components auto\`, defaults); ILVS+'s on the oracle's $plan_cases envelope cases (${chosen_plus#chosen }, \`ilvs-export train-plus\`, defaults; its $dagger_rounds DAgger rounds of $plan_cases train experiment 7's ablation row); both compiled into the firmware build in ${bin%/bin}."
step "done: docs/results.md"
