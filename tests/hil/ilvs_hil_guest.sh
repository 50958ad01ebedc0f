#!/bin/sh
# Runs inside the HIL VM (vcan0 is up, and can0..can2: three emulated SJA1000 controllers on one
# QEMU CAN bus): the firmware and the simulation as separate processes over vcan0, then over the
# controllers (stage 8). Prints "HIL-RESULT <name> key=value ..." lines that check_hil.py asserts
# on the host.
set -u
S=/hil/scenarios/similar_start.toml
U=/hil/panda.urdf
T=/tmp
SIM="ilvs-sim --urdf $U"
# Authenticated frames, as by default: both ends read the image's link key (build_initramfs.sh).
KEY=/hil/link.key
FW_ARGS="--mode gmr --lambda 2 --ki 1 --rate 500 --key $KEY"
K=4
ip=/usr/sbin/ip  # busybox sh runs its own applets before PATH: iproute2 by its path

# start_firmware OUT IFACE [OPTION ...]: ilvs-firmware --can IFACE in the background (its pid in
# $fw, its output in OUT), then waits until it has opened the bus (its banner), at most 20 s.
start_firmware() {
  out=$1; iface=$2; shift 2
  ilvs-firmware --can "$iface" "$@" > "$out" 2>&1 &
  fw=$!
  i=0
  while ! grep -q " on $iface" "$out" 2>/dev/null; do
    i=$((i + 1))
    [ $i -gt 200 ] && { echo "HIL-ERROR: ilvs-firmware did not come up"; cat "$out"; return 1; }
    sleep 0.1
  done
}
metrics() { grep "$2" "$1" | tail -n1 | sed "s/.*$2 //"; }
# The boot seed an ilvs-firmware run printed (an authenticated replay of its log needs it).
seed_of() { sed -n 's/.*boot seed \(0x[0-9a-f]*\).*/\1/p' "$1" | head -n1; }
# From ilvs-sim run's output: the error in the last 2 s, and the controller's final state.
steady_of() { sed -n 's/.*steady-state image error (last 2 s): \([0-9.]*\) px.*/\1/p' "$1"; }
state_of() { sed -n 's/.*final state: \([a-z-]*\).*/\1/p' "$1"; }
start=$(date +%s)
elapsed() { echo "HIL: ... $(( $(date +%s) - start )) s"; }

# The slow-motion stages judge the firmware on how a run ends (its error in the last 2 s, its
# final state). On a starved VM the simulation may not keep its (scaled) pace: a gap between its
# feature sets beyond the firmware's 100 ms feature timeout stops the firmware for the simulation's
# sake, not for the bus's. The simulation measures that itself: fed_tail_s, how long its run's end
# had every gap within the timeout. A run's end can be judged when that tail holds the judged 2 s and
# 2 s before them to recover from such a stop (NEEDED_TAIL_S). A run that cannot be judged is
# repeated, at most three attempts, each slower than the last by what the previous one measured
# (its wall time over its simulated time, with half again of margin): the controller still runs its
# nominal rate in its own clock. Every attempt's lines stay in the log, the last counts, and
# check_hil.py says which checks it could not judge.
NEEDED_TAIL_S=4
link_value() { sed -n "s/.*link metrics.* $2=\([0-9.-]*\) .*/\1/p" "$1" | tail -n1; }
stall_of() { for f in "$@"; do link_value "$f" max_stall_ms; done | sort -g | tail -n1; }
# paced NAME STAGE K LOG...: runs STAGE (which uses $KS) until the end of its last LOG's run can be judged.
paced() {
  name=$1; stage=$2; KS=$3; shift 3
  for last in "$@"; do :; done
  attempt=1; tried=""
  while :; do
    $stage
    tail=$(link_value "$last" fed_tail_s); tail=${tail:-none}
    tried="$tried${tried:+,}x$KS:$tail"
    if [ "$tail" != none ] && awk "BEGIN { exit !($tail >= $NEEDED_TAIL_S) }"; then break; fi
    [ $attempt -ge 3 ] && break
    wall=$(link_value "$last" run_wall_s); sim=$(link_value "$last" sim_s)
    KS=$(awk -v k="$KS" -v w="${wall:-0}" -v s="${sim:-0}" 'BEGIN {
      n = s > 0 ? int(1.5 * w / s + 0.999) : 0; m = int(1.5 * k + 0.999); print (n > m ? n : m) }')
    attempt=$((attempt + 1))
    echo "HIL: $name: the run's end had the firmware fed for ${tail} s only (needs $NEEDED_TAIL_S s): the VM was starved; attempt $attempt in slow motion x$KS"
  done
  echo "HIL-RESULT ${name}_pace attempts=$attempt time_scale=$KS fed_tail_s=$tail needed_tail_s=$NEEDED_TAIL_S max_stall_ms=$(stall_of "$@") tried=$tried"
}

echo "HIL: 1/8 SocketCAN unit tests on a real kernel"
test_socketcan > $T/socketcan.txt 2>&1
rc=$?
grep -A8 'Failure' $T/socketcan.txt | head -n 40
grep 'receive queue:' $T/socketcan.txt
tail -n 3 $T/socketcan.txt
echo "HIL-RESULT socketcan_tests rc=$rc passed=$(grep -c '^\[       OK \]' $T/socketcan.txt) skipped=$(grep -c '^\[  SKIPPED \]' $T/socketcan.txt)"

elapsed
echo "HIL: 2/8 lockstep: ilvs-firmware --sync over vcan0 against the core in-process (loopback bus)"
$SIM run $S --source ideal --loopback --log $T/loopback.csv > $T/loopback.out 2>&1
echo "HIL-RESULT loopback rc=$? $(metrics $T/loopback.out 'link metrics')"
start_firmware $T/fw_sync.out vcan0 --sync $FW_ARGS --log $T/fw_sync.log || exit 1
$SIM run $S --source ideal --can vcan0 --key $KEY --sync --link-timeout-ms 10000 --log $T/vcan_sync.csv > $T/vcan_sync.out 2>&1
sim_rc=$?
kill -TERM $fw; wait $fw
echo "HIL-RESULT sync_run rc=$sim_rc fw_rc=$? $(metrics $T/vcan_sync.out 'link metrics')"
echo "HIL-RESULT sync_firmware $(metrics $T/fw_sync.out 'metrics')"
cmp=$(ilvs-sim compare $T/loopback.csv $T/vcan_sync.csv 2>&1)
echo "HIL-RESULT sync_compare rc=$? $(echo "$cmp" | sed -n 's/.*twist max |diff| \([^ ]*\).* \([0-9]*\) steps differ.*/max_twist_diff=\1 steps_differ=\2/p') $(echo "$cmp" | sed -n 's/compare: \([0-9]*\) common steps.*/steps=\1/p')"
rep=$(ilvs-firmware --replay $T/fw_sync.log --sync $FW_ARGS --boot-seed "$(seed_of $T/fw_sync.out)" 2>&1)
echo "HIL-RESULT sync_replay rc=$? $(echo "$rep" | sed -n 's/.*: \([0-9]*\) steps, .* \([0-9]*\) mismatches/steps=\1 mismatches=\2/p')"

elapsed
echo "HIL: 3/8 free-running with foreign traffic (cangen) on the bus, in slow motion x$K"
# Under emulation Simbody runs 25-40x slower than natively, too slow for a 1 kHz simulation in real
# time: firmware and simulation both run K times slower than the wall clock (--time-scale), so the
# controller still sees its 500 Hz and the simulation keeps pace.
free_stage() {
  candump -L vcan0 > $T/bus.log &
  dump=$!
  # A real-time controller: SCHED_FIFO above the simulation and the traffic generators, memory locked.
  start_firmware $T/fw_free.out vcan0 $FW_ARGS --time-scale $KS --fifo 80 --mlockall --log $T/fw_free.log || exit 1
  cangen vcan0 -I 3A5 -L 8 -D i -g 2 > /dev/null 2>&1 &
  gen1=$!
  cangen vcan0 -I 050 -L 8 -D r -g 10 > /dev/null 2>&1 &
  gen2=$!
  $SIM run $S --source ideal --can vcan0 --key $KEY --time-scale $KS --log $T/vcan_free.csv > $T/vcan_free.out 2>&1
  sim_rc=$?
  kill $gen1 $gen2
  kill -TERM $fw; wait $fw
  fw_rc=$?
  sleep 0.2
  kill $dump
  steady=$(steady_of $T/vcan_free.out)
  state=$(state_of $T/vcan_free.out)
  echo "HIL-RESULT free_run rc=$sim_rc fw_rc=$fw_rc steady_px=${steady:-none} final_state=${state:-none} $(metrics $T/vcan_free.out 'link metrics')"
  echo "HIL-RESULT free_firmware $(metrics $T/fw_free.out 'metrics')"
  foreign=$(grep -c -E ' (3A5|050)#' $T/bus.log)
  ours=$(grep -c -E ' (060|061|080|081|088|0C0|0C1|0C2|101|102|103|104|105|200|201|202)#' $T/bus.log)
  echo "HIL-RESULT bus foreign_frames=$foreign ilvs_frames=$ours"
  rep=$(ilvs-firmware --replay $T/fw_free.log $FW_ARGS --boot-seed "$(seed_of $T/fw_free.out)" 2>&1)
  echo "HIL-RESULT free_replay rc=$? $(echo "$rep" | sed -n 's/.*: \([0-9]*\) steps, .* \([0-9]*\) mismatches/steps=\1 mismatches=\2/p')"
  echo "$rep" | grep "first mismatch"
}
paced free_run free_stage $K $T/vcan_free.out

elapsed
echo "HIL: 4/8 latency benchmark: 500 Hz in real time (SCHED_FIFO), feature set complete -> twist frames sent"
start_firmware $T/fw_latency.out vcan0 $FW_ARGS --fifo 80 --mlockall || exit 1
$SIM run $S --source ideal --can vcan0 --key $KEY --duration 6 > $T/vcan_latency.out 2>&1
kill -TERM $fw; wait $fw
echo "HIL-RESULT latency_run $(metrics $T/vcan_latency.out 'link metrics')"
echo "HIL-RESULT latency_firmware $(metrics $T/fw_latency.out 'metrics')"

elapsed
echo "HIL: 5/8 communication loss: the firmware is killed mid-run, the robot stops"
start_firmware $T/fw_kill.out vcan0 $FW_ARGS || exit 1
( sleep 4; kill -KILL $fw ) &
$SIM run $S --source ideal --can vcan0 --key $KEY --duration 6 --log $T/vcan_kill.csv > $T/vcan_kill.out 2>&1
sim_rc=$?
wait $fw 2>/dev/null
# The commanded twist in the last second (well after the loss): all zero?
moving_after=$(awk -F, '!/^#/ && $1+0 >= 5.0 && NR > 4 { for (i = 21; i <= 26; i++) if ($i != 0) { n++; break } } END { print n + 0 }' $T/vcan_kill.csv)
echo "HIL-RESULT loss rc=$sim_rc moving_steps_after_loss=$moving_after $(metrics $T/vcan_kill.out 'link metrics')"

elapsed
echo "HIL: 6/8 the main job's experiments with ilvs-firmware processes over vcan0 (reduced: experiment 1)"
ilvs-experiments --quick --without-visp --scenarios /hil/scenarios --urdf $U --can vcan0 --key $KEY --firmware /usr/bin/ilvs-firmware > $T/quick_vcan.md 2>&1
rc_vcan=$?
[ $rc_vcan -eq 0 ] || tail -n 5 $T/quick_vcan.md
grep -E '^\| (plain VS|ILVS)' $T/quick_vcan.md | sed 's/^/HIL-ROW /'
echo "HIL-RESULT experiments rc_vcan=$rc_vcan rows=$(grep -c -E '^\| (plain VS|ILVS)' $T/quick_vcan.md)"
elapsed
echo "HIL: 7/8 faults: through ilvs-fault-proxy (vcan0 <-> vcan1, slow motion x8), a firmware restart, a host restart (x$K)"
# From a run log: the largest commanded |v| and |w| (columns 21-23 and 24-26: the twist the host
# got), how many values are not finite numbers, how often the firmware's Status left "servoing"
# (state 2) after servoing began and when it last did (Status comes every 100 ms, so a shorter stop
# may not show: a lower bound), and the mean image error (column 44) over the last 0.5 s.
run_check() {
  awk -F, '!/^#/ && $1 != "time_s" {
    for (i = 21; i <= 26; i++) {
      if ($i !~ /^-?[0-9.]+(e[-+]?[0-9]+)?$/) { bad++; continue }
      a = $i < 0 ? -$i : $i
      if (i <= 23 && a > v) v = a
      if (i >= 24 && a > w) w = a
    }
    if ($2 == 2) servoed = 1
    else if (servoed && last_state == 2) { stops++; last_stop = $1 }
    last_state = $2
    t[n] = $1; e[n] = $44; n++
  } END {
    for (i = n - 1; i >= 0 && t[i] >= t[n - 1] - 0.5; i--) { sum += e[i]; m++ }
    printf "max_v=%.4f max_w=%.4f non_finite=%d status_stops=%d last_status_stop_s=%.3f end_px=%.3f", v, w, bad, stops, last_stop, m ? sum / m : -1
  }' "$1"
}
$ip link add dev vcan1 type vcan 2>/dev/null; $ip link set up vcan1
# 7a. Frames dropped, corrupted and replayed (5 % each), 3 % with a wrong length (a few in every
# run), a foreign node on our IDs (wrong CRCs, and valid CRCs with stale or jumped counters), both
# ways, from 1 s to 3 s simulated; clean after. With the 30 Hz camera about one set in
# three is lost, and three lost in a row make the watchdog stop the robot: a few stops, each
# followed by servoing again (in-process: faults.ClosedLoopFaults.MixedFaultsWithA30HzCamera).
# 8 s in all: 5 s to converge after the faults. Slower motion than the other stages (x8): the
# proxy's work on every frame must not starve the simulation. The proxy in slow motion too: its
# foreign node's 2 ms tick is simulated time, the in-process test's load per simulated second.
faults_stage() {
  start_firmware $T/fw_faults.out vcan1 $FW_ARGS --time-scale $KS --log $T/fw_faults.log || exit 1
  ilvs-fault-proxy --host-side vcan0 --firmware-side vcan1 --direction both --time-scale $KS --start 1 --stop 3 --seed 7 \
    --drop 0.05 --corrupt 0.05 --wrong-dlc 0.03 --replay 0.05 --replay-depth 3 --foreign-bad-crc 0.05 --foreign-valid-crc 0.01 \
    > $T/proxy.out 2>&1 &
  proxy=$!
  sleep 0.5
  $SIM run $S --source ideal --can vcan0 --key $KEY --time-scale $KS --duration 8 --log $T/vcan_faults.csv > $T/vcan_faults.out 2>&1
  sim_rc=$?
  kill -TERM $proxy; wait $proxy
  kill -TERM $fw; wait $fw
  echo "HIL-RESULT faults_run rc=$sim_rc steady_px=$(steady_of $T/vcan_faults.out) final_state=$(state_of $T/vcan_faults.out) $(run_check $T/vcan_faults.csv) $(metrics $T/vcan_faults.out 'link metrics')"
  echo "HIL-RESULT faults_firmware $(metrics $T/fw_faults.out 'metrics')"
  echo "HIL-RESULT faults_proxy $(metrics $T/proxy.out 'fault-proxy stats')"
}
paced faults_run faults_stage 8 $T/vcan_faults.out
# 7b. The firmware is killed 2 s into the run (simulated) and started again at once.
firmware_restart_stage() {
  start_firmware $T/fw_restart1.out vcan0 $FW_ARGS --time-scale $KS || exit 1
  ( sleep $((2 * KS)); kill -KILL $fw; ilvs-firmware --can vcan0 $FW_ARGS --time-scale $KS > $T/fw_restart2.out 2>&1 & echo $! > $T/fw_restart2.pid ) &
  restarter=$!
  $SIM run $S --source ideal --can vcan0 --key $KEY --time-scale $KS --duration 6 --log $T/vcan_fw_restart.csv > $T/vcan_fw_restart.out 2>&1
  sim_rc=$?
  wait $restarter
  kill -TERM "$(cat $T/fw_restart2.pid)"; sleep 0.5
  echo "HIL-RESULT firmware_restart rc=$sim_rc steady_px=$(steady_of $T/vcan_fw_restart.out) final_state=$(state_of $T/vcan_fw_restart.out) $(run_check $T/vcan_fw_restart.csv) $(metrics $T/vcan_fw_restart.out 'link metrics')"
  echo "HIL-RESULT firmware_restart_second $(metrics $T/fw_restart2.out 'metrics')"
}
paced firmware_restart firmware_restart_stage $K $T/vcan_fw_restart.out
# 7c. The host stops 2 s into a run; a new host (fresh counters and sequence numbers) runs on.
host_restart_stage() {
  start_firmware $T/fw_hostrestart.out vcan0 $FW_ARGS --time-scale $KS || exit 1
  $SIM run $S --source ideal --can vcan0 --key $KEY --time-scale $KS --duration 2 > $T/vcan_host1.out 2>&1
  rc1=$?
  $SIM run $S --source ideal --can vcan0 --key $KEY --time-scale $KS --duration 6 --log $T/vcan_host2.csv > $T/vcan_host2.out 2>&1
  rc2=$?
  kill -TERM $fw; wait $fw
  echo "HIL-RESULT host_restart rc=$rc1 rc_second=$rc2 steady_px=$(steady_of $T/vcan_host2.out) final_state=$(state_of $T/vcan_host2.out) $(run_check $T/vcan_host2.csv) $(metrics $T/vcan_host2.out 'link metrics')"
  echo "HIL-RESULT host_restart_firmware $(metrics $T/fw_hostrestart.out 'metrics')"
}
paced host_restart host_restart_stage $K $T/vcan_host1.out $T/vcan_host2.out

elapsed
echo "HIL: 8/8 on emulated SJA1000 controllers: the firmware on can0, the simulation on can1, can2 a third node"
# set_bitrate BITS: every controller down, to that bit rate, up again.
set_bitrate() {
  for d in can0 can1 can2; do
    { $ip link set $d down && $ip link set $d type can bitrate $1 && $ip link set $d up; } || { echo "HIL-ERROR: $d at $1 bit/s"; return 1; }
  done
}
bitrate_of() { $ip -details link show "$1" | sed -n 's/.*bitrate \([0-9]*\).*/\1/p' | head -n1; }
# QEMU's CAN bus delivers a frame in no time: a sender's burst (a signed feature set is 5 frames)
# reaches the other SJA1000s at once, and one whose 64-byte receive FIFO the emulated guest has not
# drained in time overruns (the driver reports a controller error frame; seen in this stage, at the
# slow motion of a loaded VM, before the senders were paced). A real bus carries at most its
# bit rate's frames: every sender gets that rate (/hil/bus-rate.sh), FRAMES_PER_S, or its default.
pace() { for d in can0 can1 can2; do sh /hil/bus-rate.sh $d ${1:-} || { echo "HIL-ERROR: pacing $d"; return 1; }; done; }
# 8a. Lockstep at 1 Mbit/s: the commands of the loopback run, command for command. Exact equality
# allows no lost frame, and at the bus's own 7407 frames/s (and at 2000) the loaded emulated guest
# still let its receive FIFO overrun now and then: the senders go at 500 frames/s, the bus in slow
# motion (a lockstep step waits for its reply whatever the pace).
set_bitrate 1000000 || exit 1
pace 500 || exit 1
start_firmware $T/fw_sja_sync.out can0 --sync $FW_ARGS --log $T/fw_sja_sync.log || exit 1
$SIM run $S --source ideal --can can1 --key $KEY --sync --link-timeout-ms 10000 --log $T/sja_sync.csv > $T/sja_sync.out 2>&1
sim_rc=$?
kill -TERM $fw; wait $fw
echo "HIL-RESULT sja_sync_run rc=$sim_rc fw_rc=$? bitrate=$(bitrate_of can0) $(metrics $T/sja_sync.out 'link metrics')"
cmp=$(ilvs-sim compare $T/loopback.csv $T/sja_sync.csv 2>&1)
echo "HIL-RESULT sja_sync_compare rc=$? $(echo "$cmp" | sed -n 's/.*twist max |diff| \([^ ]*\).* \([0-9]*\) steps differ.*/max_twist_diff=\1 steps_differ=\2/p') $(echo "$cmp" | sed -n 's/compare: \([0-9]*\) common steps.*/steps=\1/p')"
set_bitrate 500000 || exit 1
pace || exit 1
# 8b. Free-running in slow motion at 500 kbit/s, as stage 3 (without the foreign traffic), a
# listener on can2 counting each message's frames: the bus load at the default rates (check_hil.py
# divides by each sender's own time: the simulation cannot run its 30 Hz camera in real time here).
sja_free_stage() {
  candump -L can2 > $T/sja_bus.log &
  dump=$!
  start_firmware $T/fw_sja_free.out can0 $FW_ARGS --time-scale $KS --fifo 80 --mlockall || exit 1
  $SIM run $S --source ideal --can can1 --key $KEY --time-scale $KS --log $T/sja_free.csv > $T/sja_free.out 2>&1
  sim_rc=$?
  kill -TERM $fw; wait $fw
  fw_rc=$?
  sleep 0.2
  kill $dump
  echo "HIL-RESULT sja_free_run rc=$sim_rc fw_rc=$fw_rc bitrate=$(bitrate_of can0) steady_px=$(steady_of $T/sja_free.out) final_state=$(state_of $T/sja_free.out) $(metrics $T/sja_free.out 'link metrics')"
  echo "HIL-RESULT sja_free_firmware $(metrics $T/fw_sja_free.out 'metrics')"
  echo "HIL-RESULT sja_bus_frames $(awk '{ split($3, f, "#"); c[f[1]]++ } END { for (k in c) printf " id_%s=%d", k, c[k]; printf "\n" }' $T/sja_bus.log)"
}
paced sja_free_run sja_free_stage $K $T/sja_free.out
# 8c. The latency benchmark of stage 4 on the controllers.
start_firmware $T/fw_sja_latency.out can0 $FW_ARGS --fifo 80 --mlockall || exit 1
$SIM run $S --source ideal --can can1 --key $KEY --duration 6 > $T/sja_latency.out 2>&1
kill -TERM $fw; wait $fw
echo "HIL-RESULT sja_latency_run $(metrics $T/sja_latency.out 'link metrics')"
echo "HIL-RESULT sja_latency_firmware $(metrics $T/fw_sja_latency.out 'metrics')"
# 8d. Communication loss on the controllers: the firmware killed mid-run, the robot commanded to zero.
start_firmware $T/fw_sja_kill.out can0 $FW_ARGS || exit 1
( sleep 4; kill -KILL $fw ) &
$SIM run $S --source ideal --can can1 --key $KEY --duration 6 --log $T/sja_kill.csv > $T/sja_kill.out 2>&1
sim_rc=$?
wait $fw 2>/dev/null
moving_after=$(awk -F, '!/^#/ && $1+0 >= 5.0 && NR > 4 { for (i = 21; i <= 26; i++) if ($i != 0) { n++; break } } END { print n + 0 }' $T/sja_kill.csv)
echo "HIL-RESULT sja_loss rc=$sim_rc moving_steps_after_loss=$moving_after $(metrics $T/sja_kill.out 'link metrics')"
# 8e. A full transmit queue, which vcan never shows: from 2 s to 4 s of a 6 s real-time run, can0
# may send only 300 frames/s (/hil/bus-rate.sh: the bus taken by other nodes; QEMU's bus itself
# takes frames in no time), fewer than the firmware's 1530 (a signed twist pair every period). Its queue fills: the firmware must keep
# its period, never block, and count the sends refused. (A flood from another sender alone did
# not do it every time: the firmware's sends sometimes found room.)
start_firmware $T/fw_sja_flood.out can0 $FW_ARGS --fifo 80 --mlockall || exit 1
( sleep 2; sh /hil/bus-rate.sh can0 300; sleep 2; sh /hil/bus-rate.sh can0 ) &
flooder=$!
$SIM run $S --source ideal --can can1 --key $KEY --duration 6 --log $T/sja_flood.csv > $T/sja_flood.out 2>&1
sim_rc=$?
wait $flooder
kill -TERM $fw; wait $fw
echo "HIL-RESULT sja_flood_run rc=$sim_rc $(metrics $T/sja_flood.out 'link metrics')"
echo "HIL-RESULT sja_flood_firmware $(metrics $T/fw_sja_flood.out 'metrics')"
$ip -details -statistics link show can0 | sed 's/^/HIL: can0: /'
elapsed
exit 0
