#!/usr/bin/env bash
# Installs the Debian 12 packages trunnion builds and tests with, only those missing.
# Run as root (or with sudo available). Safe to run again: it installs nothing when all are there.
# docs/dependencies.md says why each package is needed.
set -euo pipefail

packages=(
  # toolchain
  g++ cmake ninja-build pkg-config git ccache
  # libraries
  libeigen3-dev libyaml-cpp-dev libcli11-dev libfmt-dev nlohmann-json3-dev
  # links to the boards: the event loop (Boost.Asio), serial ports, GPIO lines
  libboost-dev libserialport-dev libgpiod-dev
  # line editing and history in `trunnion console`
  libedit-dev
  # tests, benchmarks, fuzzing
  libgtest-dev libgmock-dev libbenchmark-dev clang libclang-rt-14-dev
  # the report's SVG checked by a real XML parser (xmllint)
  libxml2-utils
  # a real host program on the daemon's virtual serial port (the printcore test)
  printrun
)

missing=()
for package in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q 'install ok installed'; then
    missing+=("$package")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages present"
  exit 0
fi

echo "setup: installing ${missing[*]}"
as_root=()
if [ "$(id -u)" -ne 0 ]; then
  as_root=(sudo)
fi
export DEBIAN_FRONTEND=noninteractive
"${as_root[@]}" apt-get update -qq
"${as_root[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
