#!/usr/bin/env bash
# Usage: sja1000_selftest.sh BUILD_DIR
# The HIL VM on emulated CAN controllers: two SJA1000 boards (QEMU's kvaser_pci) on one QEMU CAN
# bus, driven by Debian's sja1000 and kvaser_pci drivers in the guest. Checks that can0 and can1
# come up at 500 kbit/s and at 1 Mbit/s, that all 201 frames sent on can0 arrive on can1 at each
# rate with no receive error (overrun) counted on can1, and that a flood fills can0's transmit
# queue (ENOBUFS) and the bus works after it.
set -euo pipefail

[ $# -eq 1 ] || { echo "usage: $0 BUILD_DIR" >&2; exit 2; }
here=$(cd "$(dirname "$0")" && pwd)
out=$1/hil
mkdir -p "$out"
start=$(date +%s%N)

kernel=$("$here/vm_kernel.sh" "$out/kernel")
"$here/build_initramfs.sh" --kernel-cache "$out/kernel" --out "$out/sja1000-initrd.gz" \
  --guest-script "$here/sja1000_selftest_guest.sh" --can-bitrate 500000
log=$out/sja1000-serial.log
rc=0
"$here/run_vm.sh" --kernel "$kernel" --initrd "$out/sja1000-initrd.gz" --timeout 240 --log "$log" \
  --can-controllers 2 || rc=$?

field() { tr -d '\r' < "$log" | sed -n "s/^HIL-SJA1000 $1 .*$2=\([0-9]*\).*/\1/p" | tail -n1; }
failures=()
expect() { [ "$2" = "$3" ] || failures+=("$1: $2, expected $3"); }
[ "$rc" -eq 0 ] || failures+=("guest status $rc")
for rate in 500k 1M; do
  bits=$([ "$rate" = 500k ] && echo 500000 || echo 1000000)
  expect "$rate can0 bit rate" "$(field $rate bitrate_can0)" "$bits"
  expect "$rate can1 bit rate" "$(field $rate bitrate_can1)" "$bits"
  expect "$rate frames on can1" "$(field $rate frames)" 201
  expect "$rate fixed frame on can1" "$(field $rate fixed_frame)" 1
  expect "$rate receive errors on can1" "$(field $rate rx_errors_can1)" 0
done
refused=$(field flood enobufs)
[ "${refused:-0}" -ge 1 ] || failures+=("the flood was never refused (no ENOBUFS): the queue did not fill")
ms=$(( ($(date +%s%N) - start) / 1000000 ))
if [ ${#failures[@]} -gt 0 ]; then
  printf 'HIL SJA1000 selftest: FAILED: %s (log %s)\n' "$(IFS=';'; echo "${failures[*]}")" "$log" >&2
  exit 1
fi
echo "HIL SJA1000 selftest: OK, 201 frames can0 -> can1 at 500 kbit/s and 1 Mbit/s, flood refused (ENOBUFS) after $(field flood tx_frames) frames, in $((ms / 1000)).$(printf %03d $((ms % 1000))) s"
