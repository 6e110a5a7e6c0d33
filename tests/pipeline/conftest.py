"""Fixtures shared by the pipeline tests."""

import os

import pytest

from blurmeter.pipeline import _compiled


def kernels_required() -> bool:
    """``scripts/test.sh`` sets this: its bootstrap installs a compiler, so a missing build is a bug."""
    return os.environ.get("BLURMETER_REQUIRE_KERNELS", "") not in ("", "0")


@pytest.fixture(params=["compiled", "numpy"])
def row_backend(request):
    """Run the test once on each implementation of the row stages."""
    if request.param == "compiled" and _compiled.kernels_error() is not None:
        if kernels_required():
            pytest.fail(_compiled.kernels_error())
        pytest.skip(_compiled.kernels_error())
    previous = _compiled.set_backend(request.param)
    try:
        yield request.param
    finally:
        _compiled.set_backend(previous)
