#!/usr/bin/env bash
# Re-records the lockstep run the host, aarch64 and Cortex-M7 replays are held to
# (recorded_similar_start.hpp), with build/host's binaries: needed when the default model or a
# frame the firmware sends changes. Then rebuild; RecordedReplay and the M7 images check it.
set -euo pipefail
cd "$(dirname "$0")/../../.."
log=$(mktemp)
trap 'rm -f "$log"' EXIT
run="build/host/bin/ilvs-sim run hostsim/scenarios/similar_start.toml --source ideal --duration 1 --loopback --can-log"
$run "$log" > /dev/null
crc=$(build/host/bin/ilvs-export check firmware/model/default_model.json | sed -n 's/.*CRC-32 \(0x[0-9A-F]*\).*/\1/p')
[ -n "$crc" ] || { echo "record.sh: no CRC from ilvs-export check" >&2; exit 1; }
/usr/bin/python3 firmware/targets/replay/candump_to_header.py "$log" -o firmware/targets/replay/recorded_similar_start.hpp \
  --name kSimilarStartFrames --model-crc "$crc" \
  --note 'Replay: port::replayRecordedRun(kSimilarStartFrames, kSimilarStartFramesCount, defaultModel(),' \
  --note '  port::lockstepConfig(CompensationMode::kGmr, 2, 500), tolerance) (port/replay/frame_replay.hpp).' \
  --note "Recorded with the default model of CRC-32 $crc: bash firmware/targets/replay/record.sh when it changes." \
  --made-with "$run /tmp/similar_start.log"
