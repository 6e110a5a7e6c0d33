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
exec "$ROOT/.venv/bin/python" -m pytest -q "$@"
