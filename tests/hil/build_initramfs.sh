#!/usr/bin/env bash
# Usage: build_initramfs.sh --kernel-cache DIR --out initrd.gz --guest-script GUEST.sh
#                           [--bin /path/to/prog ...] [--file SRC:DEST_IN_GUEST ...] [--no-gzip]
#                           [--can-bitrate BITS_PER_S]
# Builds a gzip newc initramfs: static busybox, iproute2's ip and tc, can-utils, the CAN
# modules from DIR (made by vm_kernel.sh), each --bin in /usr/bin, each --file at its
# guest path, and every shared library those ELF files need at its host path. Its /init
# brings up vcan0, runs GUEST.sh and prints "HIL-VM-EXIT <status>" on the console.
# --can-bitrate: the guest also loads the SJA1000 drivers and brings up every CAN controller
# it finds (can0, can1, ...: run_vm.sh --can-controllers) at that bit rate. QEMU's CAN bus
# carries a frame in no time, whatever the bit rate: /hil/bus-rate.sh IFACE (bus_rate.sh) gives an
# interface a real bus's frame rate, for the tests of a full transmit queue.
# --no-gzip writes a plain newc cpio: the emulated kernel inflates about 25 MB/s, so a
# large image boots seconds sooner uncompressed.
set -euo pipefail

die() { echo "build_initramfs: ERROR: $*" >&2; exit 1; }

kcache="" out="" guest="" bins=() files=() compress=(gzip -n -1) bitrate=""
while [ $# -gt 0 ]; do
  case $1 in
    --kernel-cache) kcache=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --guest-script) guest=$2; shift 2 ;;
    --bin) bins+=("$2"); shift 2 ;;
    --file) files+=("$2"); shift 2 ;;
    --no-gzip) compress=(cat); shift ;;
    --can-bitrate) bitrate=$2; shift 2 ;;
    *) die "unknown argument: $1" ;;
  esac
done
[ -n "$kcache" ] && [ -n "$out" ] && [ -n "$guest" ] ||
  die "usage: $0 --kernel-cache DIR --out initrd.gz --guest-script GUEST.sh [--bin PROG ...] [--file SRC:DEST ...] [--no-gzip]"
modules=(can can-raw can-dev vcan)
if [ -n "$bitrate" ]; then
  [[ $bitrate =~ ^[0-9]+$ ]] || die "--can-bitrate wants bits per second, got $bitrate"
  modules+=(sja1000 kvaser_pci sch_tbf)
fi
for m in "${modules[@]}"; do
  [ -f "$kcache/modules/$m.ko" ] || die "no $kcache/modules/$m.ko: run tests/hil/vm_kernel.sh $kcache first"
done
[ -f "$guest" ] || die "no guest script $guest"
busybox=$(command -v busybox) || die "busybox not found (apt-get install busybox-static)"
ldd /bin/true >/dev/null 2>&1 || die "ldd does not work here"
ldd "$busybox" >/dev/null 2>&1 && die "$busybox is dynamically linked: install busybox-static"

stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT

# Mirror the host's merged /usr, so a library keeps the path ldd printed and the
# loader finds it without LD_LIBRARY_PATH.
mkdir -p "$stage"/{usr/bin,usr/sbin,usr/lib,usr/lib64,proc,sys,dev,tmp,etc,hil/modules}
for d in bin sbin lib lib64; do
  if [ -L "/$d" ]; then ln -s "$(readlink "/$d")" "$stage/$d"; else mkdir -p "$stage/$d"; fi
done

# Builtin read, no fork: --file trees can hold thousands of files.
is_elf() { local m=""; LC_ALL=C IFS= read -r -n4 -d '' m < "$1" 2>/dev/null || true; [ "$m" = $'\x7fELF' ]; }
elfs=()  # host paths, so ldd resolves RUNPATH/$ORIGIN as on the host
# put HOST_FILE GUEST_PATH: copies the real file (through any alternatives symlinks).
put() {
  mkdir -p "$stage$(dirname "$2")"
  cp -L "$1" "$stage$2"
  chmod u+w "$stage$2"
  if is_elf "$1"; then elfs+=("$1"); fi
}

put /usr/sbin/ip /usr/sbin/ip
put /usr/sbin/tc /usr/sbin/tc
for p in candump cangen cansend canbusload; do
  src=$(command -v "$p") || { [ "$p" = canbusload ] && continue; die "$p not found (apt-get install can-utils)"; }
  put "$src" "/usr/bin/$p"
done
for b in ${bins[@]+"${bins[@]}"}; do
  [ -f "$b" ] || die "no --bin $b"
  put "$b" "/usr/bin/$(basename "$b")"
done
for f in ${files[@]+"${files[@]}"}; do
  src=${f%%:*} dest=${f#*:}
  [ "$src" != "$f" ] && [ "${dest#/}" != "$dest" ] || die "--file wants SRC:/ABS/DEST, got $f"
  if [ -d "$src" ]; then
    mkdir -p "$stage$dest"
    cp -rL "$src/." "$stage$dest/"
    while IFS= read -r -d '' g; do
      if is_elf "$g"; then elfs+=("$g"); fi
    done < <(find -L "$src" -type f -print0)
  else
    [ -f "$src" ] || die "no --file source $src"
    put "$src" "$dest"
  fi
done

# ldd lists the whole dependency tree, dynamic loader included; static files print none.
declare -A libs=()
for e in ${elfs[@]+"${elfs[@]}"}; do
  if ! lines=$(ldd "$e" 2>&1); then
    case $lines in
      *"not a dynamic executable"*|*"statically linked"*) ;;
      *) echo "build_initramfs: warning: ldd $e: $lines" >&2 ;;
    esac
    continue
  fi
  if grep -q 'not found' <<<"$lines"; then
    die "$e needs libraries the host lacks: $(grep 'not found' <<<"$lines" | tr -s ' \t\n' ' ')"
  fi
  while read -r lib; do libs[$lib]=1; done < <(grep -o '/[^ ]*' <<<"$lines" || true)
done
for lib in "${!libs[@]}" /lib64/ld-linux-x86-64.so.2; do
  [ -e "$stage$lib" ] || put "$lib" "$lib"
done
# A loader cache over the host's ld.so.conf plus every directory a library came from
# finds libraries outside the default dirs (ld.so.conf.d entries, $ORIGIN RUNPATHs).
cp -L /etc/ld.so.conf "$stage/etc/" 2>/dev/null || echo 'include /etc/ld.so.conf.d/*.conf' > "$stage/etc/ld.so.conf"
mkdir -p "$stage/etc/ld.so.conf.d"
if [ -d /etc/ld.so.conf.d ]; then cp -rL /etc/ld.so.conf.d/. "$stage/etc/ld.so.conf.d/"; fi
for lib in "${!libs[@]}"; do dirname "$lib"; done | sort -u > "$stage/etc/ld.so.conf.d/zz-hil.conf"
ldconfig -r "$stage" 2>/dev/null || echo "build_initramfs: warning: ldconfig -r failed" >&2

# The applet links are made at boot (busybox --install -s never replaces a real
# program such as iproute2's ip); only /init's interpreter must exist beforehand.
cp "$busybox" "$stage/usr/bin/busybox"
[ -e "$stage/bin/sh" ] || ln -s /usr/bin/busybox "$stage/bin/sh"

for m in "${modules[@]}"; do cp "$kcache/modules/$m.ko" "$stage/hil/modules/"; done
echo "${modules[*]}" > "$stage/hil/modules/order"
echo "$bitrate" > "$stage/hil/can-bitrate"
cp "$guest" "$stage/guest.sh"
cp "$(dirname "$0")/bus_rate.sh" "$stage/hil/bus-rate.sh"
# The link key the guest's firmware and simulation share (authenticated frames): drawn fresh for
# each image, readable by root alone, never printed.
( umask 077; od -An -tx1 -N16 /dev/urandom | tr -d ' \n' > "$stage/hil/link.key" )

cat > "$stage/init" <<'EOF'
#!/bin/sh
export PATH=/usr/bin:/usr/sbin:/bin:/sbin HOME=/tmp
/usr/bin/busybox --install -s
# The initramfs holds no device nodes: take the console from devtmpfs.
mount -t devtmpfs devtmpfs /dev
exec </dev/console >/dev/console 2>&1
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t tmpfs tmpfs /tmp
fail() { echo "HIL-VM-ERROR: $*"; poweroff -f; }
for m in $(cat /hil/modules/order); do
  insmod /hil/modules/$m.ko || fail "insmod $m.ko"
done
# busybox sh runs its own applets before PATH: name iproute2's ip by its path.
ip=/usr/sbin/ip
$ip link set up lo
{ $ip link add dev vcan0 type vcan && $ip link set up vcan0; } || fail "cannot create vcan0"
echo "HIL-VM: vcan0 up"
bitrate=$(cat /hil/can-bitrate)
if [ -n "$bitrate" ]; then
  # The emulated SJA1000 boards (kvaser_pci): every can<N> the drivers made, at the bit rate asked.
  n=0
  for dev in /sys/class/net/can*; do
    [ -e "$dev" ] || continue
    name=${dev##*/}
    { $ip link set "$name" type can bitrate "$bitrate" && $ip link set up "$name"; } || fail "cannot bring up $name at $bitrate bit/s"
    n=$((n + 1))
  done
  [ $n -gt 0 ] || fail "no CAN controller (can0 ...) after loading the SJA1000 drivers"
  echo "HIL-VM: $n CAN controllers up at $bitrate bit/s"
fi
cd /tmp
sh /guest.sh </dev/null
echo "HIL-VM-EXIT $?"
poweroff -f
EOF
chmod 755 "$stage/init" "$stage/guest.sh" "$stage/hil/bus-rate.sh"

mkdir -p "$(dirname "$out")"
(cd "$stage" && find . -print0 | LC_ALL=C sort -z | cpio --null -o -H newc -R 0:0 --quiet) | "${compress[@]}" > "$out.tmp"
mv "$out.tmp" "$out"
echo "build_initramfs: $out ($(du -h "$out" | cut -f1))" >&2
