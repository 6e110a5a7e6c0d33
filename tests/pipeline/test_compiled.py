"""The compiled row kernels: same results as the numpy path, safe to call wrong, chosen explicitly."""

import importlib
import importlib.util
import os
import subprocess
import sys
import sysconfig
import types
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from blurmeter.pipeline import _compiled, analyze, analyze_rows, resolve_options

from ._frames import disc_image, rig_frame
from .conftest import kernels_required

FIELDS = ("p", "p_bar", "j_hat", "j_hat_raw", "v_hat", "q", "sigma", "sigma_filled", "trend_slow",
          "trend_fast")
SOURCE = Path(_compiled.__file__).with_name("_ckernels.c")

needs_kernels = pytest.mark.skipif(_compiled.kernels_error() is not None and not kernels_required(),
                                   reason=str(_compiled.kernels_error()))


def rows_on(backend, grey, opts):
    previous = _compiled.set_backend(backend)
    try:
        return analyze_rows(grey, opts)
    finally:
        _compiled.set_backend(previous)


def assert_same(a, b, context=""):
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        bad = np.flatnonzero(~((x == y) | (np.isnan(x) & np.isnan(y))))
        assert bad.size == 0, f"{context}: {name} differs on rows {bad[:8].tolist()}: {x[bad[:3]]} vs {y[bad[:3]]}"
    assert np.array_equal(a.rejected_by, b.rejected_by), context
    assert np.allclose(a.rho, b.rho, rtol=1e-12, atol=0, equal_nan=True), context


def test_required_kernels_are_built():
    if not kernels_required():
        pytest.skip("BLURMETER_REQUIRE_KERNELS is not set (scripts/test.sh sets it)")
    assert _compiled.kernels_error() is None
    assert _compiled.backend() == "compiled"


@needs_kernels
def test_rounding_is_numpy_rint_bit_for_bit():
    rng = np.random.default_rng(0)
    halves = np.arange(-40, 41) / 2.0
    values = np.concatenate([
        halves, halves + 2.0 ** 40, -halves - 2.0 ** 40,
        rng.normal(0, 1e10, 5000), rng.normal(0, 3, 5000),
        [2.0 ** 52 - 0.5, 2.0 ** 52, 2.0 ** 52 + 1, 2.0 ** 53 + 2, 1e300, -1e300, -0.3, -0.0, 0.0,
         np.inf, -np.inf, 5e-324],
    ])
    got = values.copy()
    _compiled._k.rint_array(got)
    assert np.array_equal(got.view(np.int64), np.rint(values).view(np.int64))
    nan = np.array([np.nan])
    _compiled._k.rint_array(nan)
    assert np.isnan(nan[0])


def _cases():
    rng = np.random.default_rng(42)
    cases = []
    for m, n in [(1, 3), (2, 4), (7, 5), (8, 6), (9, 7), (17, 8), (16, 9), (33, 17), (68, 23),
                 (135, 40), (67, 64)]:
        cases.append((f"noise {m}x{n}", rng.integers(0, 256, (m, n)).astype(np.uint8)))
        cases.append((f"levels 0..2 {m}x{n}", rng.integers(0, 3, (m, n)).astype(np.uint8)))
    flat = rng.integers(0, 256, (20, 31)).astype(np.uint8)
    flat[[0, 5, 19]] = 77
    cases.append(("flat rows", flat))
    cases.append(("float rows", rng.normal(120, 40, (25, 37))))
    cases.append(("float with flat row", np.vstack([np.full((1, 37), 3.25), rng.normal(0, 1, (9, 37))])))
    cases.append(("noiseless disc", disc_image(10, 0, size=61, diameter=30, noise=0.0)))
    for blur, seed in [(1, 1), (12, 2), (30, 3)]:
        cases.append((f"disc blur {blur}", disc_image(blur, seed, size=121, diameter=50, offset=seed * 4)))
    frame = rig_frame(25, 5)
    cases.append(("rig crop", frame[519:920, 249:650, 0].copy()))
    return cases


CASES = _cases()


@needs_kernels
@pytest.mark.parametrize("name, grey", CASES, ids=[c[0] for c in CASES])
def test_compiled_equals_numpy(name, grey):
    opts = resolve_options()
    assert_same(rows_on("compiled", grey, opts), rows_on("numpy", grey, opts), name)


@needs_kernels
@pytest.mark.parametrize("overrides", [
    {"prominence_mode": "fixed", "prominence_fixed": 0.05},
    {"zscore_ddof": 0, "prominence_ddof": 0},
    {"flat_rows": "zero"},
    {"compare_decimals": 12},
    {"compare_decimals": 3},
    {"ema_alpha": 1.0},
    {"ema_alpha": 0.5, "tie_rule": "first"},
    {"acf_normalization": "per-lag"},
    {"prominence_definition": "paper"},
])
def test_compiled_equals_numpy_under_options(overrides):
    opts = resolve_options(**overrides)
    for name, grey in CASES[::3]:
        assert_same(rows_on("compiled", grey, opts), rows_on("numpy", grey, opts), f"{name} {overrides}")


@needs_kernels
def test_options_outside_the_kernel_fall_back_for_mape_only(row_backend):
    if row_backend != "compiled":
        pytest.skip("about the compiled path")
    x = disc_image(8, 1, size=41, diameter=20)
    for overrides in ({"acf_normalization": "per-lag"}, {"prominence_definition": "paper"}):
        opts = resolve_options(**overrides)
        assert _compiled.mape_rows(x, opts) is None
        assert _compiled.rope_rows(x, opts, np.ones(41)) is not None
    assert _compiled.mape_rows(x, resolve_options()) is not None


@needs_kernels
def test_kernels_refuse_buffers_that_are_too_small():
    x = np.zeros((4, 10), dtype=np.uint8)
    with pytest.raises(ValueError, match="center_rows out"):
        _compiled._k.center_rows(x, 4, 10, 1, False, np.empty((3, 10)), 10, np.empty(4))
    with pytest.raises(ValueError, match="center_rows x"):
        _compiled._k.center_rows(x, 5, 10, 1, False, np.empty((5, 10)), 10, np.empty(5))
    # Sizes whose products overflow must raise, not wrap round to something small.
    with pytest.raises(ValueError, match="too large"):
        _compiled._k.rope_rows(np.zeros(8, np.uint8), 2 ** 61, 4, True, 0.15, 1e10, np.ones(1),
                               np.empty(1), np.empty(1), np.empty(1))
    with pytest.raises(ValueError, match="too large"):
        _compiled._k.center_rows(np.zeros(8, np.uint8), 2 ** 40, 2 ** 23, 1, False, np.empty(8),
                                 2 ** 23, np.empty(1))
    with pytest.raises(ValueError, match="rope_rows x"):
        _compiled._k.rope_rows(x, 5, 10, True, 0.15, 1e10, np.ones(5), np.empty(5), np.empty(5),
                               np.empty(5))
    with pytest.raises(ValueError, match="bad shape"):
        _compiled._k.rope_rows(x, 4, 1, True, 0.15, 1e10, np.ones(4), np.empty(4), np.empty(4),
                               np.empty(4))
    with pytest.raises(ValueError, match="rope_rows sigma"):
        _compiled._k.rope_rows(x, 4, 10, True, 0.15, 1e10, np.ones(4), np.empty(4), np.empty(4),
                               np.empty(3))
    with pytest.raises(TypeError):   # read-only output
        out = np.empty(4)
        out.flags.writeable = False
        _compiled._k.rope_rows(x, 4, 10, True, 0.15, 1e10, np.ones(4), out, np.empty(4), np.empty(4))


# Rows where the two paths once rounded differently (found in review): a fused
# multiply-add in BLAS axpy, summation order in the row std and in sigma, and a
# one-pass variance that cancels on constant slopes. The last flag: whether the
# oracle agrees too. In the first row one EMA slope lies within round-off of a
# half-way point of the 1e-10 grid, where the oracle's different (z-score-first)
# arithmetic may fall on the other side: no implementation can promise more there.
REVIEW_CASES = [
    ("axpy FMA", np.array([[255, 255, 0, 255, 255, 255, 0, 255, 255, 255, 255, 0, 255, 255, 255, 0,
                            255, 0, 255, 0, 255, 0, 0, 0, 0]], np.uint8), {}, False),
    ("row std order", np.array([[1, 1, 1, 0, 1, 0, 1, 0, 1]], np.uint8), {}, True),
    ("sigma halfway", np.array([[0, 0, 2, 3]], np.uint8), {"ema_alpha": 1.0}, True),
    ("sigma coarse grid", np.array([[2, 117, 132, 198, 142]], np.uint8), {"compare_decimals": 1}, True),
    ("constant slopes", np.array([[3, 2, 1, 0], [9, 6, 3, 0]], np.uint8), {"ema_alpha": 1.0}, True),
]


@needs_kernels
@pytest.mark.parametrize("name, grey, overrides, oracle_too", REVIEW_CASES,
                         ids=[c[0] for c in REVIEW_CASES])
def test_rounding_corner_cases_agree(name, grey, overrides, oracle_too):
    from blurmeter.pipeline import direct

    opts = resolve_options(**overrides)
    fast = rows_on("compiled", grey, opts)
    assert_same(fast, rows_on("numpy", grey, opts), name)
    if oracle_too:
        oracle = direct.analyze_rows(grey, opts)
        assert np.array_equal(fast.sigma, oracle.sigma, equal_nan=True)
        assert np.array_equal(fast.v_hat, oracle.v_hat, equal_nan=True)


def test_constant_slopes_have_zero_sigma():
    # A one-pass variance left ~1e-8 here, a hundred grid steps.
    opts = resolve_options(ema_alpha=1.0)
    assert np.array_equal(analyze_rows(np.array([[3, 2, 1, 0], [9, 6, 3, 0]], np.uint8), opts).sigma,
                          [0.0, 0.0])


@needs_kernels
def test_random_small_rows_agree_bit_for_bit():
    rng = np.random.default_rng(7)
    opts = [resolve_options(), resolve_options(ema_alpha=1.0), resolve_options(compare_decimals=2)]
    for i in range(300):
        m, n = int(rng.integers(1, 12)), int(rng.integers(3, 30))
        hi = int(rng.choice([2, 3, 16, 256]))
        grey = rng.integers(0, hi, (m, n)).astype(np.uint8)
        o = opts[i % 3]
        assert_same(rows_on("compiled", grey, o), rows_on("numpy", grey, o), f"case {i}")


@needs_kernels
def test_power_kernel_equals_opencv_mulspectrums():
    import cv2

    for rows, length in [(1, 2), (3, 4), (67, 800), (5, 802)]:
        spec = cv2.dft(np.random.default_rng(length).normal(size=(rows, length)), flags=cv2.DFT_ROWS)
        expect = cv2.mulSpectrums(spec, spec, cv2.DFT_ROWS, conjB=True)
        got = np.empty_like(spec)
        _compiled._k.power_ccs(spec, rows, length, got)
        assert np.array_equal(got, expect)
    with pytest.raises(ValueError, match="bad shape"):
        _compiled._k.power_ccs(spec, 5, 801, np.empty_like(spec))


@needs_kernels
def test_grey_kernel_equals_the_numpy_grey_for_every_colour():
    from blurmeter.pipeline import to_grey

    r, g, b = np.meshgrid(np.arange(256), np.arange(256), np.arange(0, 256, 3), indexing="ij")
    colours = np.stack([r, g, b], axis=-1).reshape(256 * 256, -1, 3).astype(np.uint8)
    frame = colours[::7, ::3]                # also a strided view, as a crop is
    fast = to_grey(colours), to_grey(frame)
    previous = _compiled.set_backend("numpy")
    try:
        slow = to_grey(colours), to_grey(frame)
    finally:
        _compiled.set_backend(previous)
    for a, c in zip(fast, slow):
        assert a.dtype == np.uint8 and np.array_equal(a, c)


@needs_kernels
def test_threads_get_the_same_results():
    frames = [disc_image(b, s, size=161, diameter=60, offset=s) for b, s in [(5, 1), (15, 2), (25, 3), (35, 4)]]
    opts = resolve_options(crop_size=161, crop_center=(80, 80))
    expect = [analyze(f, options=opts).rows.q for f in frames]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda f: analyze(f, options=opts).rows.q, frames * 4))
    for i, q in enumerate(got):
        assert np.array_equal(q, expect[i % 4], equal_nan=True)


def _build_scalar(tmp_path):
    """The kernels compiled with -DBM_NO_SIMD (the plain C every non-x86 target gets)."""
    from setuptools import Distribution, Extension

    args = ["-ffp-contract=off"] if os.name == "posix" else []
    ext = Extension("_ckernels", [str(SOURCE)], define_macros=[("BM_NO_SIMD", "1")],
                    extra_compile_args=args)
    dist = Distribution({"name": "scalar-kernels", "ext_modules": [ext]})
    cmd = dist.get_command_obj("build_ext")
    cmd.build_lib = str(tmp_path / "lib")
    cmd.build_temp = str(tmp_path / "tmp")
    cmd.ensure_finalized()
    cmd.run()
    path = tmp_path / "lib" / f"_ckernels{sysconfig.get_config_var('EXT_SUFFIX')}"
    spec = importlib.util.spec_from_file_location("_ckernels", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@needs_kernels
def test_plain_c_build_equals_the_simd_build(tmp_path, monkeypatch):
    if not _compiled._k.SIMD:
        pytest.skip("this build is already the plain C one")
    scalar = _build_scalar(tmp_path)
    assert scalar.SIMD == 0 and scalar.VERSION == _compiled._k.VERSION
    opts = resolve_options()
    simd_rows = [rows_on("compiled", grey, opts) for _, grey in CASES]
    monkeypatch.setattr(_compiled, "_k", scalar)
    for (name, grey), expect in zip(CASES, simd_rows):
        assert_same(rows_on("compiled", grey, opts), expect, name)


def test_backend_choice_is_checked(monkeypatch):
    with pytest.raises(ValueError, match="unknown backend"):
        _compiled.set_backend("fast")
    monkeypatch.setattr(_compiled, "_k", None)
    monkeypatch.setattr(_compiled, "_error", "the compiled kernels are not built (test)")
    with pytest.raises(RuntimeError, match="not built"):
        _compiled.set_backend("compiled")
    previous = _compiled.set_backend("auto")
    try:
        assert _compiled.backend() == "numpy"
        assert "numpy" in _compiled.describe() and "not built" in _compiled.describe()
        grey = disc_image(8, 1, size=41, diameter=20)
        assert _compiled.mape_rows(grey, resolve_options()) is None   # numpy path taken
    finally:
        _compiled.set_backend(previous)


@needs_kernels
def test_numpy_choice_bypasses_the_kernels():
    previous = _compiled.set_backend("numpy")
    try:
        assert _compiled.backend() == "numpy"
        assert _compiled.mape_rows(disc_image(8, 1, size=41, diameter=20), resolve_options()) is None
        assert "chosen" in _compiled.describe()
    finally:
        _compiled.set_backend(previous)
    assert _compiled.backend() == ("compiled" if previous != "numpy" else "numpy")


def test_a_stale_build_is_refused(monkeypatch):
    fake = types.ModuleType("blurmeter.pipeline._ckernels")
    fake.VERSION = -1
    import blurmeter.pipeline as package

    monkeypatch.setitem(sys.modules, "blurmeter.pipeline._ckernels", fake)
    monkeypatch.setattr(package, "_ckernels", fake, raising=False)
    try:
        importlib.reload(_compiled)
        assert "stale" in _compiled.kernels_error()
        assert _compiled.backend() == "numpy"
    finally:
        monkeypatch.undo()
        importlib.reload(_compiled)
    assert _compiled.kernels_error() is None or "not built" in _compiled.kernels_error()


def test_a_typo_in_the_environment_warns_and_goes_on():
    env = dict(os.environ, BLURMETER_BACKEND="fastest")
    out = subprocess.run([sys.executable, "-c", "import blurmeter.pipeline as p; print(p.backend())"],
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert "BLURMETER_BACKEND='fastest'" in out.stderr
    assert out.stdout.strip() in ("compiled", "numpy")
    env["BLURMETER_BACKEND"] = "numpy"
    out = subprocess.run([sys.executable, "-c", "import blurmeter.pipeline as p; print(p.backend())"],
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "numpy"
