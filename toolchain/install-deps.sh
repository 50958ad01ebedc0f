#!/usr/bin/env bash
# Installs every Debian package the project needs. Idempotent: installs only what is missing.
# Needs root (or sudo). Safe without a terminal (CI).
set -euo pipefail

packages=(
  # build
  build-essential cmake ninja-build pkg-config
  # firmware core and tests
  libeigen3-dev libgtest-dev libgmock-dev libbenchmark-dev
  # protocol cross-check against an independent DBC reader (used through /usr/bin/python3)
  python3 python3-canmatrix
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
