"""Rig backends for the tests: ``sim://`` always, ``simavr://`` when the AVR toolchain is there.

``BM_REQUIRE_SIM=1`` (scripts/test.sh sets it) turns a missing toolchain into a failure instead
of a skip, so CI cannot pass without running the real firmware.
"""

from __future__ import annotations

import os
import re

import pytest

from blurmeter.rig.sim._core import firmware_root

from blurmeter.rig.simavr import build_virtual_rig, toolchain_missing

_built: list[str] = []


def simavr_available() -> None:
    """Skip (or fail under BM_REQUIRE_SIM) without the toolchain; build the virtual rig once."""
    missing = toolchain_missing()
    if missing is not None:
        if os.environ.get("BM_REQUIRE_SIM") == "1":
            pytest.fail(f"BM_REQUIRE_SIM=1 but {missing}")
        pytest.skip(missing)
    if not _built:
        build_virtual_rig()
        _built.append("ok")


# Both backends get the same URL query meaning: a bare name, plus options they share.
BACKENDS = ["sim", "simavr"]


def backend_url(backend: str, **options) -> str:
    """``sim://?speedup=max&...`` or ``simavr://?...`` with the given shared options."""
    if backend == "simavr":
        simavr_available()
        query = "&".join(k if v is True else f"{k}={v}" for k, v in options.items())
        return "simavr://" + (f"?{query}" if query else "")
    opts = {"speedup": "max", "seed": 1, **options}
    return "sim://?" + "&".join(k if v is True else f"{k}={v}" for k, v in opts.items())


def firmware_protocol() -> int:
    """BM_PROTO_VERSION of the firmware in this checkout (what sim:// and simavr:// announce)."""
    text = (firmware_root() / "include" / "config.h").read_text()
    return int(re.search(r"#define\s+BM_PROTO_VERSION\s+(\d+)", text).group(1))
