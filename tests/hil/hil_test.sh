#!/usr/bin/env bash
# Usage: hil_test.sh [--vm-only] BUILD_DIR
# The hardware-in-the-loop test: ilvs-firmware and ilvs-sim as separate processes over a real
# vcan0, inside a QEMU VM with Debian's kernel (this machine's own kernel has no SocketCAN).
# Builds the initramfs from BUILD_DIR's binaries, boots it, runs the same quick experiment
# in-process here, and judges the guest's metrics with check_hil.py (every stage).
# --vm-only: stops before the judging (CTest's hil.vm; each stage is then a CTest test of its own,
# tests/CMakeLists.txt). It fails only if the guest never started its stages: a guest that stopped
# early, or a VM killed at the timeout, leaves its stages' results missing, and their tests fail.
set -euo pipefail

vm_only=0
[ "${1:-}" = --vm-only ] && { vm_only=1; shift; }
[ $# -eq 1 ] || { echo "usage: $0 [--vm-only] BUILD_DIR" >&2; exit 2; }
here=$(cd "$(dirname "$0")" && pwd)
source_dir=$(cd "$here/../.." && pwd)
build=$(cd "$1" && pwd)
out=$build/hil
mkdir -p "$out"
rm -f "$out/hil-notes.txt" "$out/hil-serial.log" "$out/quick-in-process.md"
# Generous: a loaded machine runs the VM two to three times slower than an idle one (docs/can_link.md).
timeout_s=${ILVS_HIL_TIMEOUT_S:-2700}

kernel=$("$here/vm_kernel.sh" "$out/kernel")
"$here/build_initramfs.sh" --kernel-cache "$out/kernel" --out "$out/ilvs-initrd.gz" \
  --guest-script "$here/ilvs_hil_guest.sh" --can-bitrate 500000 \
  --bin "$build/bin/ilvs-firmware" --bin "$build/bin/ilvs-sim" --bin "$build/bin/ilvs-experiments" --bin "$build/bin/ilvs-fault-proxy" \
  --bin "$build/bin/test_socketcan" \
  --file "$source_dir/hostsim/scenarios:/hil/scenarios" \
  --file "$source_dir/hostsim/models/panda.urdf:/hil/panda.urdf"
start=$SECONDS
rc=0
"$here/run_vm.sh" --kernel "$kernel" --initrd "$out/ilvs-initrd.gz" --timeout "$timeout_s" --mem 1024 --can-controllers 3 \
  --log "$out/hil-serial.log" > "$out/hil-console.txt" || rc=$?
grep -E "^(HIL|ilvs|compare)" "$out/hil-console.txt" | tr -d '\r' || true
echo "HIL: the VM ran $((SECONDS - start)) s (guest status $rc)"
if ! grep -q "^HIL: 1/8" <(tr -d '\r' < "$out/hil-serial.log"); then
  echo "HIL: the guest never started its stages (status $rc); serial log: $out/hil-serial.log" >&2
  exit 1
fi
[ "$rc" -eq 0 ] || echo "HIL: the guest did not finish cleanly (status $rc: 124 is the ${timeout_s} s timeout); the stages without results fail" >&2
# The same experiment in-process, here: the table the VM's run over vcan must reproduce.
"$build/bin/ilvs-experiments" --quick --without-visp > "$out/quick-in-process.md"
[ "$vm_only" -eq 1 ] && exit 0
/usr/bin/python3 "$here/check_hil.py" "$out/hil-serial.log" --quick "$out/quick-in-process.md" --notes "$out/hil-notes.txt"
