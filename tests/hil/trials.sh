#!/usr/bin/env bash
# Usage: trials.sh BUILD_DIR OUT_DIR RUNS [idle|stress]...
# Runs the whole HIL test (hil_test.sh) RUNS times for each load named (default: idle, then
# stress), keeps each run's serial log and verdicts in OUT_DIR/<load>-<n>/, and prints the table of
# docs/can_link.md ("The gate under load"): time, slow-motion attempts, stalls, overruns, latency
# and the verdict of each stage. stress: stress-ng with a CPU worker per core beside the VM for the
# whole run (installed from Debian if missing). Exit status 1 if any run failed. RUNS 0: only the
# table of the runs already in OUT_DIR.
set -euo pipefail

[ $# -ge 3 ] || { echo "usage: $0 BUILD_DIR OUT_DIR RUNS [idle|stress]..." >&2; exit 2; }
here=$(cd "$(dirname "$0")" && pwd)
build=$(cd "$1" && pwd)
out=$2
runs=$3
shift 3
loads=("$@")
((${#loads[@]})) || loads=(idle stress)
mkdir -p "$out"
out=$(cd "$out" && pwd)

if [[ " ${loads[*]} " == *" stress "* ]] && ! command -v stress-ng > /dev/null; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends stress-ng
fi

failed=0
for load in "${loads[@]}"; do
  for n in $(seq 1 "$runs"); do
    [ "$runs" -gt 0 ] || break
    dir=$out/$load-$n
    mkdir -p "$dir"
    stress=""
    if [ "$load" = stress ]; then
      stress-ng --cpu "$(nproc)" --timeout 7200s > "$dir/stress.txt" 2>&1 &
      stress=$!
    fi
    start=$SECONDS
    rc=0
    bash "$here/hil_test.sh" "$build" > "$dir/hil_test.txt" 2>&1 || rc=$?
    seconds=$((SECONDS - start))
    [ -n "$stress" ] && { kill "$stress" 2> /dev/null || true; wait "$stress" 2> /dev/null || true; }
    cp "$build/hil/hil-serial.log" "$dir/" 2> /dev/null || true
    summary=$(/usr/bin/python3 "$here/check_hil.py" "$dir/hil-serial.log" --quick "$build/hil/quick-in-process.md" --summary-json \
      | sed -n 's/^HIL-SUMMARY //p')
    echo "{\"load\": \"$load\", \"run\": $n, \"seconds\": $seconds, \"rc\": $rc, \"summary\": $summary}" > "$dir/trial.json"
    [ "$rc" -eq 0 ] || failed=1
    echo "trials: $load $n: rc $rc in $seconds s" >&2
  done
done

/usr/bin/python3 - "$out" "${loads[@]}" <<'PY'
import glob, json, os, sys
out, loads = sys.argv[1], sys.argv[2:]
trials = [json.load(open(p)) for p in sorted(glob.glob(os.path.join(out, "*", "trial.json")))]
trials = [t for t in trials if t["load"] in loads]
trials.sort(key=lambda t: (loads.index(t["load"]), t["run"]))
stages = ("socketcan", "lockstep", "free_run", "latency", "loss", "experiments", "faults")
print("| run | load | time | free run: attempts (xK:fed tail s), stall | faults: attempts, stall | fw restart | host restart "
      "| overruns free run / latency | latency p50 / p99 | steady px free / faults | host rejected / queue drops | "
      + " | ".join(stages) + " | test |")
print("|" + "---|" * (12 + len(stages)))
for t in trials:
    s = t["summary"]
    a, st, v = s["attempts"], s["stalls_ms"], s["verdicts"]
    print("| %d | %s | %d s | %s, %s ms | %s, %s ms | %s, %s ms | %s, %s ms | %s / %s | %s / %s µs | %s / %s | %s / %s | %s | %s |" % (
        t["run"], t["load"], t["seconds"], a["free_run"], st["free_run"], a["faults_run"], st["faults_run"],
        a["firmware_restart"], st["firmware_restart"], a["host_restart"], st["host_restart"],
        s["free_run_overruns"], s["latency_overruns"], s["latency_p50_us"], s["latency_p99_us"],
        s["free_run_steady_px"], s["faults_steady_px"], s["host_rejected"], s["host_queue_drops"],
        " | ".join(v[x] for x in stages), "passed" if t["rc"] == 0 else "FAILED"))
PY
exit $failed
