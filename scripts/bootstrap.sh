#!/usr/bin/env bash
# Make this checkout runnable on a fresh Debian 12 machine: system packages
# (when root, and only those missing) and a Python venv in ./.venv.
# Sourced by scripts/demo.sh and scripts/test.sh; safe to run repeatedly.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

# Host app (venv; a C compiler and Python headers for the pipeline's compiled
# kernels) + firmware toolchain (avr-gcc, Arduino core, simavr, GoogleTest).
APT_PACKAGES=(
  python3 python3-venv python3-pip python3-dev gcc
  make g++ cmake libgtest-dev
  gcc-avr avr-libc binutils-avr arduino-core-avr
  simavr libsimavr-dev libsimavrparts1 libelf-dev
  # Qt's offscreen platform (headless GUI tests, `blurmeter gui --screenshot`)
  libegl1 libgl1 libx11-6 libdbus-1-3 libfontconfig1 libfreetype6 libglib2.0-0 libxkbcommon0
  # headless browser: tests/evaluation/test_report_browser.py lays the HTML report out for real
  chromium
)

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  if [[ $(id -u) -eq 0 ]]; then
    echo "bootstrap: installing ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "bootstrap: missing system packages (run as root or install them): ${missing[*]}" >&2
  fi
fi

PY=${PYTHON:-python3}
if [[ ! -x .venv/bin/python ]]; then
  "$PY" -m venv .venv
fi
# Reinstall only when the dependency list or the compiled kernels changed since the
# last bootstrap (the editable install builds host/blurmeter/pipeline/_ckernels.c).
stamp=.venv/.blurmeter-deps
want="$(cat pyproject.toml setup.py host/blurmeter/pipeline/_ckernels.c | sha256sum | cut -d' ' -f1)"
if [[ ! -f $stamp || "$(cat "$stamp")" != "$want" ]]; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[test]"
  echo "$want" > "$stamp"
fi
