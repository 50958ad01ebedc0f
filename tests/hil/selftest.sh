#!/usr/bin/env bash
# Usage: selftest.sh BUILD_DIR
# Proves the HIL VM works: fetches the kernel (cached in BUILD_DIR/hil/kernel), builds
# an initramfs around selftest_guest.sh, boots it and checks that all 201 CAN frames
# crossed vcan0.
set -euo pipefail

[ $# -eq 1 ] || { echo "usage: $0 BUILD_DIR" >&2; exit 2; }
here=$(cd "$(dirname "$0")" && pwd)
out=$1/hil
mkdir -p "$out"
start=$(date +%s%N)

kernel=$("$here/vm_kernel.sh" "$out/kernel")
"$here/build_initramfs.sh" --kernel-cache "$out/kernel" --out "$out/selftest-initrd.gz" \
  --guest-script "$here/selftest_guest.sh"
rc=0
"$here/run_vm.sh" --kernel "$kernel" --initrd "$out/selftest-initrd.gz" --timeout 120 \
  --log "$out/selftest-serial.log" || rc=$?

# Check the marker here too: a zero exit alone could come from a wrong guest script.
frames=$(tr -d '\r' < "$out/selftest-serial.log" | sed -n 's/^HIL-SELFTEST frames=\([0-9]*\)$/\1/p' | tail -n1)
ms=$(( ($(date +%s%N) - start) / 1000000 ))
elapsed=$((ms / 1000)).$(printf %03d $((ms % 1000)))
if [ "$rc" -ne 0 ] || [ "$frames" != 201 ]; then
  echo "HIL selftest: FAILED (guest status $rc, frames=${frames:-none}, log $out/selftest-serial.log)" >&2
  exit 1
fi
echo "HIL selftest: OK, 201 frames over vcan0 in a QEMU VM (${elapsed}s)"
