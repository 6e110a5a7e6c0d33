"""The compiled row kernels (``_ckernels.c``) and when the pipeline uses them.

Two implementations of the row stages give the same per-row outputs: the
numpy path (``mape``, ``rope``, ``maq``, vectorised across rows) and the
compiled kernels here, which read each row once and produce all of its
MAPE or ROPE results in one pass (about twice as fast on a 401×401 ROI; see
``bench/pipeline.py``). Both are held to the direct oracle by the tests.

The kernels are an optional build product: without a C compiler the package
still installs and the numpy path runs. ``BLURMETER_BACKEND=numpy`` in the
environment, or :func:`set_backend`, forces the numpy path (for comparisons
and for debugging); :func:`backend` tells which one is active.
"""

from __future__ import annotations

import importlib
import os
import threading
import warnings

import numpy as np

from . import mape
from .normalize import center_rows

__all__ = ["backend", "set_backend", "kernels_error", "describe", "grey_rgb", "mape_rows", "rope_rows"]

#: The kernel interface this wrapper speaks (``BM_KERNELS_VERSION`` in the C file).
KERNELS_VERSION = 6

try:
    _k = importlib.import_module(f"{__package__}._ckernels")
except ModuleNotFoundError:  # not built: there was no C compiler when the package was installed
    _k = None
    _error = ("the compiled kernels are not built: install a C compiler and the Python headers "
              "(Debian: apt install gcc python3-dev), then reinstall the package")
except ImportError as exc:  # built, but cannot load (another Python, a missing symbol)
    _k = None
    _error = f"the compiled kernels do not load: {exc}"
else:
    if getattr(_k, "VERSION", None) != KERNELS_VERSION:
        _error = (f"the compiled kernels are stale (version {getattr(_k, 'VERSION', '?')}, "
                  f"need {KERNELS_VERSION}); reinstall the package to rebuild them")
        _k = None
    else:
        _error = None

_BACKENDS = ("auto", "compiled", "numpy")
_choice = os.environ.get("BLURMETER_BACKEND", "auto").strip().lower() or "auto"
if _choice not in _BACKENDS:
    # A typo in the environment must not stop a lab session: say so and go on.
    warnings.warn(f"BLURMETER_BACKEND={_choice!r} is not one of {', '.join(_BACKENDS)}; using 'auto'",
                  RuntimeWarning, stacklevel=2)
    _choice = "auto"


def kernels_error() -> str | None:
    """Why the compiled kernels cannot be used (``None`` when they can)."""
    return _error


def set_backend(name: str) -> str:
    """Choose the row-stage implementation; returns the previous choice.

    Parameters
    ----------
    name : {"auto", "compiled", "numpy"}
        ``"auto"``: the kernels when built, else numpy. ``"compiled"``: the
        kernels, and an error if they are not built.

    Raises
    ------
    ValueError
        Unknown name.
    RuntimeError
        ``"compiled"`` requested but the kernels are unavailable.
    """
    global _choice
    if name not in _BACKENDS:
        raise ValueError(f"unknown backend {name!r}: use one of {', '.join(_BACKENDS)}")
    if name == "compiled" and _k is None:
        raise RuntimeError(_error)
    previous, _choice = _choice, name
    return previous


def describe() -> str:
    """One line for humans: which implementation runs the row stages, and why."""
    if _k is not None and _choice != "numpy":
        return "row stages: compiled kernels"
    if _k is not None:
        return "row stages: numpy, chosen over the available compiled kernels"
    return f"row stages: numpy; {_error}"


def backend() -> str:
    """The row-stage implementation in use: ``"compiled"`` or ``"numpy"``."""
    if _choice == "compiled" and _k is None:
        raise RuntimeError(_error)
    return "compiled" if _k is not None and _choice != "numpy" else "numpy"


def _rows(x: np.ndarray) -> tuple[np.ndarray, bool]:
    """``x`` as a C-contiguous uint8 or float64 array, and whether it is uint8."""
    if x.dtype == np.uint8:
        return np.ascontiguousarray(x), True
    return np.ascontiguousarray(x, dtype=np.float64), False


_scratch = threading.local()


def _peak_scratch(n: int) -> np.ndarray:
    buf = getattr(_scratch, "peaks", None)
    if buf is None or buf.shape[0] < n:
        buf = _scratch.peaks = np.empty(n, dtype=np.intp)
    return buf


def grey_rgb(rgb: np.ndarray, tables: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray | None:
    """``grey.to_grey`` of an H×W×3 uint8 image by the kernel (``None``: use numpy).

    ``tables`` are grey.py's per-channel products ``w * 0..255``; the kernel sums
    them in the same order as the numpy path, so the grey levels are identical.
    """
    if _k is None or backend() != "compiled":
        return None
    h, w = rgb.shape[:2]
    rgb = np.ascontiguousarray(rgb)   # a crop of a frame is a strided view
    out = np.empty((h, w), dtype=np.uint8)
    _k.grey_rgb_u8(rgb, h * w, *tables, out)
    return out


def mape_rows(x: np.ndarray, options) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """MAPE's row outputs by the kernels: ``(p_first, rho, inv_std)``.

    Parameters
    ----------
    x : ndarray, shape (M, N)
        Inverted grey rows (uint8 or float), not yet normalised.
    options : PipelineOptions

    Returns
    -------
    tuple of ndarray, or None
        ``p_first`` (the "first" tie rule's signed lag), ``rho`` and the row
        ``1 / std`` (``normalize.center_rows``); ``None`` when these options need
        the numpy path (per-lag normalisation, the paper's prominence, N < 3).
        Rows the half-ACF search cannot take (NaN, lag-0 ties) get their
        ``rho`` and ``p`` from ``mape.prominence_threshold`` and
        ``mape.second_peak_full``, as on the numpy path.
    """
    m, n = x.shape
    if (_k is None or backend() != "compiled" or n < 3 or options.acf_normalization != "global"
            or options.prominence_definition != "matlab"):
        return None
    x, is_u8 = _rows(x)
    length = mape.acf_length(n)
    aliased = length == 2 * n - 2
    block = min(m, mape._ACF_BLOCK_ROWS)
    p, rho, inv_std = np.empty(m), np.empty(m), np.empty(m)
    if m == 0:
        return p, rho, inv_std
    bufs = mape._AcfBlocks.get(block, length, n)
    h = np.empty((block, n))
    done = np.empty(block, dtype=np.uint8)
    peaks = _peak_scratch(n)
    factor = float(10 ** options.compare_decimals)
    fixed_mode = options.prominence_mode == "fixed"

    def power(spec, out):
        _k.power_ccs(spec, spec.shape[0], length, out)

    for start in range(0, m, block):
        stop = min(start + block, m)
        b = stop - start
        if is_u8:
            _k.center_rows(x[start:stop], b, n, options.zscore_ddof, options.flat_rows == "zero",
                           bufs.padded, length, inv_std[start:stop])
        else:
            # Float rows have no exact moments: numpy centres them on both paths.
            centred, inv_std[start:stop] = center_rows(x[start:stop], options.zscore_ddof,
                                                       options.flat_rows)
            bufs.padded[:b, :n] = centred
        acf = bufs.transform(b, power)
        _k.mape_rows(acf, length, bufs.padded, length, b, n, aliased, length, factor, fixed_mode,
                     float(options.prominence_alpha), options.prominence_ddof,
                     float(options.prominence_fixed), h, rho[start:stop], p[start:stop], done, peaks)
        left = np.flatnonzero(done[:b] == 0)
        if left.size:
            rows = start + left
            rho[rows] = mape.prominence_threshold(h[left], options.prominence_mode,
                                                  options.prominence_alpha, options.prominence_ddof,
                                                  options.prominence_fixed)
            p[rows] = mape.second_peak_full(h[left], rho[rows], "matlab")
    return p, rho, inv_std


def rope_rows(x: np.ndarray, options, inv_std: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """ROPE's row outputs and the slope std by the kernels: ``(j_hat_raw, v_hat, sigma)``.

    Parameters
    ----------
    x : ndarray, shape (M, N)
        Inverted grey rows, as for :func:`mape_rows`.
    options : PipelineOptions
    inv_std : ndarray, shape (M,)
        Per-row scale (the z-score's ``1 / std``); NaN gives NaN outputs.

    Returns
    -------
    tuple of ndarray, or None
        As ``rope.steepest_step`` and ``maq.slope_sigma`` give them from
        ``rope.ema_slope``; ``None`` when the numpy path must run (N < 2).
    """
    m, n = x.shape
    if _k is None or backend() != "compiled" or n < 2:
        return None
    x, is_u8 = _rows(x)
    scale = np.ascontiguousarray(inv_std, dtype=np.float64)
    if scale.shape != (m,):
        raise ValueError(f"inv_std has shape {scale.shape}, expected ({m},)")
    j_hat, v_hat, sigma = np.empty(m), np.empty(m), np.empty(m)
    _k.rope_rows(x, m, n, is_u8, float(options.ema_alpha), float(10 ** options.compare_decimals),
                 scale, j_hat, v_hat, sigma)
    return j_hat, v_hat, sigma
