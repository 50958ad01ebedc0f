#!/bin/sh
# Guest side of sja1000_selftest.sh (busybox sh in the HIL VM, can0 and can1 up: two emulated
# SJA1000 boards on one QEMU CAN bus). At 500 kbit/s and again at 1 Mbit/s: 200 generated frames
# and one fixed frame sent on can0 must all arrive on can1, with no receive error counted on can1;
# then a flood with no gap between frames, at a real bus's frame rate, must fill can0's transmit
# queue (the send refused with ENOBUFS, which vcan never does), and the bus must carry frames again
# once the flood stops.
set -u
ip=/usr/sbin/ip  # busybox sh runs its own applets before PATH: iproute2 by its path

bitrate_of() { $ip -details link show "$1" | sed -n 's/.*bitrate \([0-9]*\).*/\1/p' | head -n1; }
# counter IFACE tx|rx [packets|errors]: the driver's count (default packets), read from sysfs by the
# shell itself (no process to start: send_paced polls it, and a process costs milliseconds under TCG).
counter() {
  read -r n < "/sys/class/net/$1/statistics/$2_${3:-packets}"
  echo "$n"
}
# send_paced N: N generated frames (a multiple of 4) on can0 in bursts of 4, each burst on can1 (its driver's receive
# count) before the next, at most 5 s per burst. Why paced: the emulated SJA1000 keeps 64 bytes of
# received frames (5 of 8 bytes) and drops what does not fit; on a loaded host the guest takes
# can1's receive interrupt late (seen: 197 of 201 arrived under TCG). -p 1000: a full transmit queue
# (can0's transmit interrupt taken late) waits instead of ending cangen (seen: 14 of 200 sent).
send_paced() {
  received_before=$(counter can1 rx)
  sent=0
  while [ "$sent" -lt "$1" ]; do
    cangen can0 -n 4 -g 0 -p 1000 -I 123 || { echo "HIL-SJA1000-ERROR cangen failed"; exit 1; }
    sent=$((sent + 4))
    i=0
    while [ "$(counter can1 rx)" -lt $((received_before + sent)) ] && [ "$i" -lt 250 ]; do
      i=$((i + 1)); sleep 0.02
    done
  done
}
# crossing LABEL: 201 frames from can0 must reach a raw socket on can1.
crossing() {
  candump -L can1 > /tmp/bus.log &
  dump=$!
  i=0
  until grep -q '^ *can1 .* raw$' /proc/net/can/rcvlist_all 2>/dev/null; do
    i=$((i + 1))
    [ "$i" -lt 200 ] || { echo "HIL-SJA1000-ERROR candump did not start"; exit 1; }
    sleep 0.05
  done
  rx_errors_before=$(counter can1 rx errors)
  send_paced 200
  cansend can0 101#1122334455667788
  # A real controller sends asynchronously: wait until can1 has counted them, at most 10 s.
  i=0
  while [ "$(grep -c ' can1 ' /tmp/bus.log || true)" -lt 201 ] && [ "$i" -lt 100 ]; do i=$((i + 1)); sleep 0.1; done
  kill -TERM "$dump"
  wait "$dump" 2>/dev/null || true
  n=$(grep -c ' can1 ' /tmp/bus.log || true)
  fixed=$(grep -c ' can1 101#1122334455667788$' /tmp/bus.log || true)
  echo "HIL-SJA1000 $1 bitrate_can0=$(bitrate_of can0) bitrate_can1=$(bitrate_of can1) frames=$n fixed_frame=$fixed rx_errors_can1=$(( $(counter can1 rx errors) - rx_errors_before ))"
}

crossing 500k
# The flood: cangen without -i stops at the first refused send and says why. QEMU's bus takes a
# frame in no time, so the queue fills only at a real bus's frame rate (/hil/bus-rate.sh); without
# it, only when the guest is slow to take the transmit interrupt (seen under load, never idle).
sh /hil/bus-rate.sh can0 || { echo "HIL-SJA1000-ERROR cannot rate can0"; exit 1; }
tx_before=$(counter can0 tx)
flood=$(cangen can0 -g 0 -n 20000 -I 3A5 -L 8 2>&1)
refused=$(echo "$flood" | grep -c 'No buffer space available' || true)
sleep 1  # the queue drains onto the bus
tx_after=$(counter can0 tx)
echo "HIL-SJA1000 flood enobufs=$refused tx_frames=$((tx_after - tx_before))"
echo "$flood" | head -n 3
sh /hil/bus-rate.sh can0 off

for dev in can0 can1; do
  { $ip link set "$dev" down && $ip link set "$dev" type can bitrate 1000000 && $ip link set "$dev" up; } ||
    { echo "HIL-SJA1000-ERROR cannot set $dev to 1 Mbit/s"; exit 1; }
done
crossing 1M
$ip -details -statistics link show can0
$ip -details -statistics link show can1
