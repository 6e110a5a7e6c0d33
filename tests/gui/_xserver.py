"""A private X server (Xvfb) for the tests that need Qt's real xcb platform."""

from __future__ import annotations

import os
import shutil
import subprocess
from contextlib import contextmanager

import pytest


def tools_missing(tools=("Xvfb", "xdotool")):
    missing = [t for t in tools if shutil.which(t) is None]
    return f"{' and '.join(missing)} not installed (bash scripts/bootstrap.sh as root)" if missing else None


def require(tools=("Xvfb", "xdotool")) -> None:
    """Skip when a tool is missing, outside CI; ``BM_REQUIRE_X=1`` (scripts/test.sh) or ``CI``
    makes it a failure."""
    missing = tools_missing(tools)
    if missing:
        if os.environ.get("BM_REQUIRE_X") == "1" or os.environ.get("CI"):
            pytest.fail(f"BM_REQUIRE_X=1 (or CI) but {missing}")
        pytest.skip(missing)


@contextmanager
def xvfb(screen: str = "1280x800x24"):
    """Start Xvfb on a free display with one screen of ``screen`` (WxHxDEPTH); yields ``":N"``."""
    r, w = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", screen, "-nolisten", "tcp"],
                            pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    number = b""
    with os.fdopen(r, "rb") as f:  # Xvfb writes its display number when it accepts clients
        while not number.endswith(b"\n"):
            chunk = f.read(1)
            if not chunk:
                break
            number += chunk
    try:
        if not number.strip():
            pytest.fail("Xvfb did not start")
        yield f":{number.decode().strip()}"
    finally:
        proc.terminate()
        proc.wait(10)
