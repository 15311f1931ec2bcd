#!/usr/bin/env bash
# Installs the Debian packages the build and the tests need, only those missing.
# Uses sudo when not root. Safe to run again: it does nothing when all are there.
set -euo pipefail
PACKAGES=(
  gcc-avr avr-libc arduino-core-avr arduino-mk avrdude   # firmware build and flash
  simavr libsimavr-dev libelf-dev pkg-config              # the simulated Nano of the HIL rig
  g++ make cmake libgtest-dev nlohmann-json3-dev          # host tests of C code
  clang libclang-rt-14-dev                                # libFuzzer
  python3 python3-venv                                    # the .venv
  libegl1 libegl-mesa0 libgl1-mesa-dri                    # headless OpenGL (EGL) for the rig's renderer
  chromium                                                # the real browser of the dashboard tests (Playwright)
)
# `ensure-apt.sh ground-station`: only what a field laptop that flies (and does not develop) needs:
# Python and its venv. `--list` prints the packages instead of installing them.
GROUND_STATION_PACKAGES=(python3 python3-venv)
LIST=0
if [ "${1:-}" = "--list" ]; then LIST=1; shift; fi
if [ "${1:-}" = "ground-station" ]; then PACKAGES=("${GROUND_STATION_PACKAGES[@]}"); fi
if [ "$LIST" -eq 1 ]; then printf '%s\n' "${PACKAGES[@]}"; exit 0; fi
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "Installing Debian packages: ${missing[*]}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
