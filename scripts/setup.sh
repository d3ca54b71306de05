#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian machine: the AVR toolchain and emulator from apt, and the
# project's venv in .venv. Quick when everything is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

# arduino-core-avr: optiboot, the UNO's bootloader, for flashing the emulated board end to end
APT_PACKAGES=(gcc-avr avr-libc binutils-avr simavr libsimavr-dev avrdude arduino-core-avr clang libfuzzer-14-dev)
# chromium and its chromedriver: kappa dashboard's tests drive the page in headless Chromium
BROWSER_PACKAGES=(chromium chromium-driver)

missing=()
for pkg in "${APT_PACKAGES[@]}" "${BROWSER_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if ((${#missing[@]})); then
  if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
    echo "setup: installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "setup: missing Debian packages: ${missing[*]}" >&2
    echo "setup: run as root: apt-get install -y ${missing[*]}" >&2
    echo "setup: (continuing; tests that need them will say they are skipped and why:" >&2
    echo "setup:  without chromium and chromium-driver, tests/host/test_dashboard.py skips)" >&2
  fi
fi

PYTHON=${PYTHON:-python3}
if [[ ! -x .venv/bin/python ]]; then
  echo "setup: creating .venv"
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.kappa-installed
if [[ ! -f $stamp || pyproject.toml -nt $stamp ]]; then
  echo "setup: pip install -e .[dev]"
  .venv/bin/pip install -q --disable-pip-version-check -e '.[dev]'
  touch "$stamp"
fi
