#!/usr/bin/env bash
# Usage: hil_test.sh BUILD_DIR
# The hardware-in-the-loop test: ilvs-firmware and ilvs-sim as separate processes over a real
# vcan0, inside a QEMU VM with Debian's kernel (this machine's own kernel has no SocketCAN).
# Builds the initramfs from BUILD_DIR's binaries, boots it, and asserts the guest's metrics.
set -euo pipefail

[ $# -eq 1 ] || { echo "usage: $0 BUILD_DIR" >&2; exit 2; }
here=$(cd "$(dirname "$0")" && pwd)
source_dir=$(cd "$here/../.." && pwd)
build=$(cd "$1" && pwd)
out=$build/hil
mkdir -p "$out"

kernel=$("$here/vm_kernel.sh" "$out/kernel")
"$here/build_initramfs.sh" --kernel-cache "$out/kernel" --out "$out/ilvs-initrd.gz" \
  --guest-script "$here/ilvs_hil_guest.sh" \
  --bin "$build/bin/ilvs-firmware" --bin "$build/bin/ilvs-sim" --bin "$build/bin/ilvs-experiments" --bin "$build/bin/ilvs-fault-proxy" \
  --bin "$build/bin/test_socketcan" \
  --file "$source_dir/hostsim/scenarios:/hil/scenarios" \
  --file "$source_dir/hostsim/models/panda.urdf:/hil/panda.urdf"
rc=0
"$here/run_vm.sh" --kernel "$kernel" --initrd "$out/ilvs-initrd.gz" --timeout 900 --mem 1024 \
  --log "$out/hil-serial.log" > "$out/hil-console.txt" || rc=$?
grep -E "^(HIL|ilvs|compare)" "$out/hil-console.txt" | tr -d '\r' || true
if [ "$rc" -ne 0 ]; then
  echo "HIL: the VM run failed (status $rc); serial log: $out/hil-serial.log" >&2
  exit 1
fi
# The same experiment in-process, here: the table the VM's run over vcan must reproduce.
"$build/bin/ilvs-experiments" --quick > "$out/quick-in-process.md"
/usr/bin/python3 "$here/check_hil.py" "$out/hil-serial.log" "$out/quick-in-process.md"
