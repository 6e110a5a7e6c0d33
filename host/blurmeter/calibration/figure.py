"""The calibration figure (``calibration.png``): what a reader would rather look at than read.

Top: per-image MAQ against velocity, the level means ± sd, and the fitted
inverse curves of both ranges (drawn as MAQ against the velocity they give).
Bottom: the level-mean residuals of each fit (true - fitted velocity, m/s).
Images left out of the fit (not measurable) are drawn as red crosses.
matplotlib runs on its Agg backend: no display is needed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .report import CalibrationReport

__all__ = ["plot_calibration", "save_calibration_figure"]

#: Colours of the two ranges (restricted, full), shared by curves and residuals.
COLOURS = {"restricted": "#1f5ab4", "full": "#d9730d"}


def _label(key: str, fit) -> str:
    return f"v <= {fit.max_velocity:g} m/s fit" if key == "restricted" else "full-range fit"


def plot_calibration(report: CalibrationReport, velocity, maq, *, excluded=None, title: str | None = None):
    """Draw a calibration report.

    Parameters
    ----------
    report : CalibrationReport
    velocity, maq : array_like
        Per-image velocity (m/s) and MAQ (px) of the images that entered the fit.
    excluded : (array_like, array_like), optional
        Velocity and MAQ of the images left out (not measurable).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Two axes: ``axes[0]`` the calibration, ``axes[1]`` the residuals. Every
        artist carries a label (``"images"``, ``"level means ± sd"``, the fit names).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 7.0), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
    v = np.asarray(velocity, dtype=float)
    q = np.asarray(maq, dtype=float)
    keep = np.isfinite(v) & np.isfinite(q)
    top.plot(v[keep], q[keep], "o", color="0.55", markersize=3.5, alpha=0.7, label="images")
    if excluded is not None:
        ev, eq = (np.asarray(a, dtype=float) for a in excluded)
        ok = np.isfinite(ev) & np.isfinite(eq)
        if ok.any():
            top.plot(ev[ok], eq[ok], "x", color="#c0392b", markersize=6,
                     label="not measurable (left out)")
    levels = [lv for lv in report.levels if lv.n > 0]
    lv_v = np.array([lv.velocity for lv in levels])
    lv_q = np.array([lv.maq_mean for lv in levels])
    lv_sd = np.array([lv.maq_sd if math.isfinite(lv.maq_sd) else 0.0 for lv in levels])
    top.errorbar(lv_v, lv_q, yerr=lv_sd, fmt="s", color="black", markersize=5, capsize=3,
                 label="level means ± sd")
    fits = [(key, fit) for key, fit in (("restricted", report.restricted), ("full", report.full))
            if fit is not None]
    for key, fit in fits:
        lo, hi = fit.maq_range
        grid = np.linspace(lo, hi, 200)
        top.plot(fit.predict(grid), grid, "-", color=COLOURS[key], linewidth=1.8,
                 label=f"{_label(key, fit)} (R² {fit.r2:.4f})")
        used = [lv for lv in fit.levels if lv.n > 0]
        x = np.array([lv.velocity for lv in used])
        residual = x - fit.predict(np.array([lv.maq_mean for lv in used]))
        bottom.plot(x, residual, "o-", color=COLOURS[key], markersize=4, linewidth=1.0,
                    label=_label(key, fit))
    top.set_ylabel("MAQ [px]")
    top.set_title(title or "MAQ against velocity, and the fitted calibration v = f(MAQ)", fontsize=11)
    top.grid(True, color="0.9")
    top.legend(loc="upper left", fontsize=8)
    bottom.axhline(0.0, color="0.4", linewidth=0.8)
    bottom.set_xlabel("velocity [m/s]")
    bottom.set_ylabel("residual [m/s]\n(true - fitted)")
    bottom.grid(True, color="0.9")
    if fits:
        bottom.legend(loc="upper right", fontsize=8)
    # Fixed margins: tight_layout would draw the figure twice (a third of the cost).
    fig.subplots_adjust(left=0.13, right=0.97, top=0.94, bottom=0.08, hspace=0.08)
    return fig


def save_calibration_figure(report: CalibrationReport, velocity, maq, path, **kwargs) -> Path:
    """Draw with :func:`plot_calibration` and write a PNG (to a temporary file, then renamed)."""
    import os

    path = Path(path)
    fig = plot_calibration(report, velocity, maq, **kwargs)
    tmp = path.with_name(path.name + ".tmp.png")
    # Light compression: the figure is mostly flat colour, and zlib level 1 is several times faster.
    fig.savefig(tmp, format="png", pil_kwargs={"compress_level": 1})
    os.replace(tmp, path)
    return path
