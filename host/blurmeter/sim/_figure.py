"""Private: the trajectory figure (paper Figure 1 (a)-(e) and a scanline), drawn with matplotlib.

matplotlib (Agg backend, no display) is the project's figure library. The
figure is returned as an RGB array of an exact pixel size, so callers write it
with the project's image writer and tests can look at each panel: panel
``(r, c)`` covers rows ``band + r*ph ... band + (r+1)*ph`` and columns
``c*pw ... (c+1)*pw``.
"""

from __future__ import annotations

import numpy as np

#: Figure resolution; the figure's size in inches is its pixel size / DPI.
DPI = 100


def _limits(v: np.ndarray, pad: float = 0.05) -> tuple[float, float]:
    lo, hi = float(np.min(v)), float(np.max(v))
    if hi <= lo:
        half = abs(lo) * 0.1 or 1.0
        return lo - half, hi + half
    span = hi - lo
    return lo - pad * span, hi + pad * span


def _time_coloured(ax, x, y, t):
    """A line whose colour runs with time (viridis), as in the paper's Figure 1."""
    from matplotlib.collections import LineCollection

    segments = np.stack([np.column_stack([x[:-1], y[:-1]]), np.column_stack([x[1:], y[1:]])], axis=1)
    lines = LineCollection(segments, cmap="viridis", linewidths=1.2)
    lines.set_array(t[:-1])
    ax.add_collection(lines)
    return lines


def trajectory_figure(pts: np.ndarray, image: np.ndarray, title, panel_px) -> np.ndarray:
    """3 × 2 panels: (a) 3-D view, (b) x-y, (c) x-t, (d) y-t, (e) the accumulated image, (f) a scanline.

    Returns an ``(2*ph + band, 3*pw, 3)`` uint8 RGB array (``band`` = 40 px with a title, else 0).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    pw, ph = (int(v) for v in panel_px)
    band = 40 if title else 0
    width, height = 3 * pw, 2 * ph + band
    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI, facecolor="white")
    canvas = FigureCanvasAgg(fig)
    if title:
        fig.text(0.5, 1.0 - (band / 2) / height, title, ha="center", va="center", fontsize=12)

    def rect(row: int, col: int, *, left=58, right=18, top=34, bottom=44):
        """Axes rectangle (figure fractions) inside panel (row, col), with margins in px."""
        x0 = col * pw + left
        y0 = height - (band + (row + 1) * ph) + bottom
        return [x0 / width, y0 / height, (pw - left - right) / width, (ph - top - bottom) / height]

    x, y, t = pts[:, 0], pts[:, 1], pts[:, 2]

    ax = fig.add_axes(rect(0, 0, left=20, right=20), projection="3d")
    ax.scatter(x, y, t, c=t, cmap="viridis", s=2, depthshade=False)
    ax.plot(x, y, t, color="0.6", linewidth=0.4)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("t")
    ax.set_title("(a) trajectory X(t) = (x, y, t)", fontsize=10)

    box = rect(0, 1)
    ax = fig.add_axes(box)
    _time_coloured(ax, x, y, t)
    # Equal scales on x and y so the top-down view keeps its shape.
    (x0, x1), (y0, y1) = _limits(x), _limits(y)
    per_px_x, per_px_y = (x1 - x0) / (box[2] * width), (y1 - y0) / (box[3] * height)
    if per_px_x > per_px_y:
        c, half = (y0 + y1) / 2, per_px_x * box[3] * height / 2
        y0, y1 = c - half, c + half
    else:
        c, half = (x0 + x1) / 2, per_px_y * box[2] * width / 2
        x0, x1 = c - half, c + half
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)  # y grows downwards, as image rows
    ax.set_xlabel("x")
    ax.set_ylabel("y (down, as image rows)")
    ax.set_title("(b) top-down projection x-y", fontsize=10)

    for (row, col), values, name, label in (((0, 2), x, "x", "(c) x - t"), ((1, 0), y, "y", "(d) y - t")):
        ax = fig.add_axes(rect(row, col))
        ax.plot(t, values, color="#1f5ab4", linewidth=1.0)
        ax.set_xlabel("t")
        ax.set_ylabel(name)
        ax.set_title(label, fontsize=10)
        ax.grid(True, color="0.9")

    ax = fig.add_axes(rect(1, 1))
    peak = float(image.max()) if image.size and image.max() > 0 else 1.0
    ax.imshow(1.0 - image / peak, cmap="gray", vmin=0.0, vmax=1.0, interpolation="antialiased")
    ax.set_title("(e) kernel accumulation (inverted)", fontsize=10)
    ax.set_xlabel(f"{image.shape[1]} x {image.shape[0]} px, peak {peak:.3g}")
    ax.set_xticks([])
    ax.set_yticks([])

    ax = fig.add_axes(rect(1, 2))
    row = int(np.argmax(image.sum(axis=1))) if image.size else 0
    profile = image[row] if image.size else np.zeros(1)
    ax.plot(np.arange(profile.size), profile, color="#1f5ab4", linewidth=1.0)
    ax.set_xlabel("column (px)")
    ax.set_ylabel("intensity")
    ax.set_title(f"(f) scanline of (e), row {row}", fontsize=10)
    ax.grid(True, color="0.9")

    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[:height, :width, :3])
