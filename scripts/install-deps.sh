#!/usr/bin/env bash
# Installs the system packages workcell needs, only when missing. Idempotent.
# Needs root (or sudo) only when something is missing.
set -euo pipefail
# python3-venv and curl: schemathesis (from PyPI, in a venv) against the live service in `make test`.
# libaravis-dev (+ libusb-1.0-0-dev, which its pkg-config file needs): the genicam camera source (GigE Vision / USB3 Vision through Aravis); aravis-tools:
# arv-fake-gv-camera-0.8, the simulated GigE Vision camera tests/service/plc.rs runs on loopback.
# chromium: tests/cli/ opens the batch HTML report headless and checks its plots are drawn.
# postgresql: Debian's PostgreSQL server, which tests/service/ (api, plc) starts in a temporary data
# directory on a loopback port for the plant journal (`serve --journal postgres://…`).
# fuzzylite: the `fuzzylite` command and its example controllers, the independent reference tests/domain/fuzzy.rs checks every format against.
PKGS=(libopencv-dev clang libclang-dev pkg-config python3-venv curl libaravis-dev libusb-1.0-0-dev aravis-tools chromium fuzzylite postgresql)
missing=()
for p in "${PKGS[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all system packages present (${PKGS[*]})"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
if [ "$(id -u)" -eq 0 ]; then
  SUDO=""
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  SUDO="sudo"
else
  echo "install-deps: missing packages: ${missing[*]}" >&2
  echo "install-deps: not root and no password-less sudo; run as root: apt-get install -y ${missing[*]}" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
if ! $SUDO apt-get install -y --no-install-recommends "${missing[@]}"; then
  $SUDO apt-get update
  $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
fi
