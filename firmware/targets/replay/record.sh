#!/usr/bin/env bash
# Re-records the lockstep runs the host, aarch64 and Cortex-M7 replays are held to, with
# build/host's binaries: needed when the default model or a frame the firmware sends changes.
# Then rebuild; RecordedReplay and the M7 images check them.
# - recorded_similar_start.hpp: the paper's ILVS (kGmr), 1 s of similar_start;
# - recorded_ilvs_plus_speed_step.hpp: ILVS+ (kIlvsPlus), 2 s of ilvs_plus_speed_step: a yawed
#   start, 0.07 m/s, the step to 0.12 m/s at 1 s (both of the law's branches, and the restart).
set -euo pipefail
cd "$(dirname "$0")/../../.."
log=$(mktemp)
trap 'rm -f "$log"' EXIT
crc=$(build/host/bin/ilvs-export check firmware/model/default_model.json | sed -n 's/.*CRC-32 \(0x[0-9A-F]*\).*/\1/p')
[ -n "$crc" ] || { echo "record.sh: no CRC from ilvs-export check" >&2; exit 1; }

# record SCENARIO DURATION_S HEADER NAME MODE
record() {
  local scenario=$1 duration=$2 header=$3 name=$4 mode=$5
  # The replays run the unauthenticated lockstep (port::lockstepConfig): recorded without authentication.
  local run="build/host/bin/ilvs-sim run hostsim/scenarios/$scenario.toml --source ideal --duration $duration --loopback --no-auth --can-log"
  $run "$log" > /dev/null
  /usr/bin/python3 firmware/targets/replay/candump_to_header.py "$log" -o "firmware/targets/replay/$header" \
    --name "$name" --model-crc "$crc" --shown-log "/tmp/$scenario.log" \
    --note "Replay: port::replayRecordedRun($name, ${name}Count, defaultModel()," \
    --note "  port::lockstepConfig(CompensationMode::$mode, 2, 500), tolerance) (port/replay/frame_replay.hpp)." \
    --note "Recorded with the default model of CRC-32 $crc: bash firmware/targets/replay/record.sh when it changes." \
    --made-with "$run /tmp/$scenario.log"
}
record similar_start 1 recorded_similar_start.hpp kSimilarStartFrames kGmr
record ilvs_plus_speed_step 2 recorded_ilvs_plus_speed_step.hpp kIlvsPlusSpeedStepFrames kIlvsPlus
