#!/usr/bin/env bash
# Installs every Debian 12 package handeye needs to build, test and run its simulated cell.
# Idempotent: packages already present are left alone. Needs root (or sudo).
set -euo pipefail

packages=(
  build-essential cmake pkg-config git
  libeigen3-dev nlohmann-json3-dev libcli11-dev libtomlplusplus-dev libspdlog-dev libfmt-dev
  libyaml-cpp-dev libtinyxml2-dev
  libboost-dev libboost-system-dev
  libmodbus-dev
  libopencv-dev
  libaravis-dev libusb-1.0-0-dev aravis-tools
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  mbpoll can-utils iproute2
  chromium
  stress-ng  # scripts/test.sh --under-load
  ccache  # every build compiles through it (CMakeLists.txt, HANDEYE_CCACHE)
  lld  # every build links with it (CMakeLists.txt, HANDEYE_LLD)
  clang  # the libFuzzer targets (scripts/fuzz.sh)
  systemd libsystemd-dev
  python3
)

missing=()
for p in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  if [ "$status" != "install ok installed" ]; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
