#!/usr/bin/env bash
# Every test: firmware host tests (GoogleTest) and simavr end-to-end tests,
# then the Python suite. Extra arguments go to pytest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
make -C "$ROOT" test-firmware
export QT_QPA_PLATFORM=offscreen
# bootstrap.sh installed a compiler, so the pipeline's compiled kernels must have built.
export BLURMETER_REQUIRE_KERNELS=1
# ... and the AVR toolchain and simavr, so the virtual-rig tests must not skip.
export BM_REQUIRE_SIM=1
# ... and Xvfb + xdotool, so the real-window test (tests/gui/test_xcb.py) must not skip.
export BM_REQUIRE_X=1
# A crash in C (a Qt fatal message, glibc's heap checks, libstdc++'s terminate) aborts the whole
# run; its message must reach this log, not pytest's per-test capture file, which dies with the
# process: capture at the sys level (Python's own output is still captured per test), and glibc
# writes its message to stderr rather than to a terminal CI does not have.
export LIBC_FATAL_STDERR_=1
exec "$ROOT/.venv/bin/python" -m pytest -q --capture=sys "$@"
