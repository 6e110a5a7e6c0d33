"""``calibration.png`` of a batch, with matplotlib's import moved off the critical path.

Importing matplotlib costs about as much CPU as drawing the figure twice (~0.45 s against
~0.16 s). :func:`prefetch_matplotlib` starts that import in a thread while the worker
processes analyse, and a tiny warm-up drawing in the same thread loads the fonts and text
caches a first drawing pays for, so what is left after the analysis is this figure's drawing.
"""

from __future__ import annotations

import math
import sys
import threading
from pathlib import Path

from .records import ImageRecord

__all__ = ["prefetch_matplotlib", "wait_for_prefetch", "write_figure"]

_prefetch: threading.Thread | None = None


def prefetch_matplotlib() -> None:
    """Import matplotlib (Agg) in a thread while worker processes analyse; returns at once.

    Called once the first record is back, i.e. after the process pool has forked its
    workers: forking while another thread holds an import lock could hang a child. Without
    worker processes the analysis runs in this process, where the import's thread would
    only take the interpreter lock from it: the import is then left to the figure.
    """
    import multiprocessing

    global _prefetch
    if "matplotlib.backends.backend_agg" in sys.modules or (_prefetch is not None and _prefetch.is_alive()):
        return
    if not multiprocessing.active_children():
        return

    def load():
        try:
            import matplotlib

            matplotlib.use("Agg", force=False)
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            # A process's first drawing loads the fonts and fills the text-layout caches, half
            # of the figure's time after the analysis (0.31 s cold, 0.16-0.2 s warm on the
            # bench's machine): paid here, while the workers analyse.
            fig = Figure(figsize=(2, 2), dpi=30)
            ax = fig.subplots()
            ax.errorbar([0, 1], [0, 1], yerr=[0.1, 0.1], fmt="o", label="fit \u00b1 1")
            ax.set_title("warm-up")
            ax.legend()
            FigureCanvasAgg(fig).draw()
        except Exception:  # the figure step reports its own errors
            pass

    _prefetch = threading.Thread(target=load, name="matplotlib-prefetch", daemon=True)
    _prefetch.start()


def wait_for_prefetch() -> None:
    """Let a running prefetch finish, so that no import is half done when the caller forks
    its next pool or draws."""
    if _prefetch is not None:
        _prefetch.join()


def write_figure(report, records: list[ImageRecord], path: Path, *, title: str | None = None,
                 velocity_source: str = "nominal") -> Path:
    """``calibration.png`` of a report: the usable images, and the not-measurable ones as crosses
    (at their reference velocity when the fit is on the reference)."""
    from ..calibration import save_calibration_figure

    def v(r):
        return r.reference_velocity if velocity_source == "reference" else r.velocity

    used = [r for r in records if r.usable]
    left_out = [r for r in records if r.ok and math.isfinite(r.reading) and r.measurable is False]
    return save_calibration_figure(
        report, [v(r) for r in used], [r.reading for r in used], path, title=title,
        excluded=([v(r) for r in left_out], [r.reading for r in left_out]))
