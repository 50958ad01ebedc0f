#!/usr/bin/env bash
# Installs every Debian package the project needs. Idempotent: installs only what is missing.
# Needs root (or sudo). Safe without a terminal (CI).
set -euo pipefail

packages=(
  # build (ccache: a re-run compiles only what changed, CMakeLists.txt)
  build-essential cmake ninja-build pkg-config ccache
  # firmware core and tests
  libeigen3-dev libgtest-dev libgmock-dev libbenchmark-dev
  # model_export: JSON model files, command line, SHA-256 of the training data
  nlohmann-json3-dev libcli11-dev libssl-dev
  # hostsim: multibody dynamics, URDF, AprilTag detection, scenario files
  libsimbody-dev liburdfdom-dev libapriltag-dev libtomlplusplus-dev
  # ViSP 3.5: the peer controller and the cross-checks (hostsim/visp, tests/visp). The metapackage
  # brings the CMake package; its four modules alone pull in 307 of its 333 packages (OpenCV's).
  libvisp-dev
  # Python peers used through /usr/bin/python3: DBC reader (protocol cross-check),
  # scikit-learn (GMM cross-check, model import), numpy
  python3 python3-canmatrix python3-sklearn python3-numpy python3-matplotlib
  # cross-compiled firmware: aarch64 Linux under qemu-user, bare-metal Cortex-M7 under qemu-system-arm
  g++-aarch64-linux-gnu qemu-user googletest
  gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib qemu-system-arm
  # libFuzzer harnesses (the fuzz preset: clang 14 with its compiler-rt), and valgrind
  clang libclang-rt-14-dev valgrind
  # hardware-in-the-loop tests: a VM with Debian's kernel and vcan
  # (tests/hil/vm_kernel.sh fetches the kernel .deb itself; xz unpacks its payload)
  qemu-system-x86 busybox-static cpio can-utils iproute2 xz-utils
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
