"""Private: minimal plotting with OpenCV (axes, ticks, labels, lines) for the trajectory figure.

No plotting library is a dependency of the project, so the figure is drawn
directly: an orthographic 3-D view with labelled axes, three 2-D line plots, the
accumulated image and one scanline of it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_INK = (30, 30, 30)
_GRID = (225, 225, 225)
_AXIS = (90, 90, 90)
_LINE = (31, 90, 180)
_SHIFT = 4  # fixed-point bits for sub-pixel line drawing


def nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """Round tick values (steps 1, 2, 2.5, 5 x 10^k) covering [lo, hi] with about ``n`` ticks."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return np.array([0.0])
    if hi <= lo:
        pad = abs(lo) * 0.1 or 1.0
        lo, hi = lo - pad, hi + pad
    raw = (hi - lo) / max(n, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = mag
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        step = m * mag
        if step >= raw:
            break
    first = math.ceil(lo / step - 1e-9) * step
    ticks = np.arange(first, hi + step * 1e-6, step)
    return np.round(ticks / step) * step


def fmt_tick(v: float) -> str:
    """Compact tick label."""
    if v == 0:
        return "0"
    if abs(v) >= 1e4 or abs(v) < 1e-2:
        return f"{v:.1e}"
    return f"{v:.6g}" if abs(v - round(v)) > 1e-9 else str(int(round(v)))


def _text(canvas, s, org, scale=0.45, color=_INK, thickness=1, anchor="left"):
    (tw, th), _ = cv2.getTextSize(s, _FONT, scale, thickness)
    x, y = org
    if anchor == "center":
        x -= tw // 2
    elif anchor == "right":
        x -= tw
    cv2.putText(canvas, s, (int(x), int(y)), _FONT, scale, color, thickness, cv2.LINE_AA)
    return tw, th


def _colours(n: int) -> np.ndarray:
    ramp = np.linspace(0, 255, n).astype(np.uint8).reshape(-1, 1)
    bgr = cv2.applyColorMap(ramp, cv2.COLORMAP_VIRIDIS).reshape(-1, 3)
    return bgr[:, ::-1]


def _polyline(canvas, xy: np.ndarray, color=None, thickness=1, by_order=False):
    """Draw a polyline at sub-pixel precision; ``by_order`` colours it from dark blue to yellow."""
    pts = np.round(xy * (1 << _SHIFT)).astype(np.int32)
    if not by_order:
        cv2.polylines(canvas, [pts], False, color or _LINE, thickness, cv2.LINE_AA, _SHIFT)
        return
    n_chunks = min(64, max(1, len(pts) - 1))
    bounds = np.linspace(0, len(pts) - 1, n_chunks + 1).astype(int)
    cols = _colours(n_chunks)
    for i in range(n_chunks):
        seg = pts[bounds[i]:bounds[i + 1] + 1]
        if len(seg) >= 2:
            cv2.polylines(canvas, [seg], False, tuple(int(c) for c in cols[i]), thickness, cv2.LINE_AA,
                          _SHIFT)


class Axes2D:
    """A rectangular plot area mapping data (x, y) to canvas pixels."""

    def __init__(self, canvas, rect, xlim, ylim, *, y_down=False):
        self.canvas = canvas
        self.x0, self.y0, self.w, self.h = rect
        self.xlim = xlim
        self.ylim = ylim
        self.y_down = y_down

    def to_px(self, x, y):
        (a, b), (c, d) = self.xlim, self.ylim
        px = self.x0 + (np.asarray(x) - a) / (b - a) * self.w
        fy = (np.asarray(y) - c) / (d - c)
        py = self.y0 + (fy if self.y_down else 1 - fy) * self.h
        return px, py

    def draw_frame(self, xlabel, ylabel, title):
        cv = self.canvas
        for t in nice_ticks(*self.xlim):
            px, _ = self.to_px(t, self.ylim[0])
            if self.x0 - 0.5 <= px <= self.x0 + self.w + 0.5:
                cv2.line(cv, (int(round(px)), self.y0), (int(round(px)), self.y0 + self.h), _GRID, 1)
                cv2.line(cv, (int(round(px)), self.y0 + self.h), (int(round(px)), self.y0 + self.h + 4), _AXIS, 1)
                _text(cv, fmt_tick(t), (px, self.y0 + self.h + 18), 0.4, anchor="center")
        for t in nice_ticks(*self.ylim):
            _, py = self.to_px(self.xlim[0], t)
            if self.y0 - 0.5 <= py <= self.y0 + self.h + 0.5:
                cv2.line(cv, (self.x0, int(round(py))), (self.x0 + self.w, int(round(py))), _GRID, 1)
                cv2.line(cv, (self.x0 - 4, int(round(py))), (self.x0, int(round(py))), _AXIS, 1)
                _text(cv, fmt_tick(t), (self.x0 - 7, py + 4), 0.4, anchor="right")
        cv2.rectangle(cv, (self.x0, self.y0), (self.x0 + self.w, self.y0 + self.h), _AXIS, 1)
        _text(cv, xlabel, (self.x0 + self.w / 2, self.y0 + self.h + 38), 0.5, anchor="center")
        _text(cv, ylabel, (self.x0 - 8, self.y0 - 8), 0.5, anchor="left")
        _text(cv, title, (self.x0 + self.w / 2, self.y0 - 26), 0.55, anchor="center", thickness=1)

    def plot(self, x, y, **kw):
        px, py = self.to_px(x, y)
        _polyline(self.canvas, np.column_stack([px, py]), **kw)


def _limits(v: np.ndarray, pad=0.05):
    lo, hi = float(np.min(v)), float(np.max(v))
    if hi - lo < 1e-12:
        lo, hi = lo - 1, hi + 1
    d = (hi - lo) * pad
    return lo - d, hi + d


def _plot_rect(origin, panel_px):
    ox, oy = origin
    pw, ph = panel_px
    left, right, top, bottom = 70, 25, 60, 55
    return (ox + left, oy + top, pw - left - right, ph - top - bottom)


def _panel_3d(canvas, origin, panel_px, pts):
    ox, oy = origin
    pw, ph = panel_px
    _text(canvas, "(a) 3-D trajectory (x, y, t)", (ox + pw / 2, oy + 34), 0.55, anchor="center")
    lims = [_limits(pts[:, i], 0.0) for i in range(3)]
    norm = np.column_stack([2 * (pts[:, i] - lims[i][0]) / (lims[i][1] - lims[i][0]) - 1 for i in range(3)])
    az, el = math.radians(50.0), math.radians(20.0)

    def proj(p):
        # world axes: x -> X (right), t -> Y (depth), y -> Z (up)
        X, Z, Y = p[..., 0], p[..., 1], p[..., 2]
        u = X * math.cos(az) + Y * math.sin(az)
        d = -X * math.sin(az) + Y * math.cos(az)
        v = Z * math.cos(el) + d * math.sin(el)
        return np.stack([u, v], axis=-1)

    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    c2 = proj(corners)
    span = c2.max(axis=0) - c2.min(axis=0)
    s = min((pw - 120) / span[0], (ph - 140) / span[1])
    mid = (c2.max(axis=0) + c2.min(axis=0)) / 2
    cx, cy = ox + pw / 2, oy + ph / 2 + 15

    def to_px(p):
        q = proj(np.asarray(p, dtype=float))
        return np.stack([cx + s * (q[..., 0] - mid[0]), cy - s * (q[..., 1] - mid[1])], axis=-1)

    # Back box edges for depth, then the three labelled axes from the (-1, -1, -1) corner.
    for a in corners:
        for b in corners:
            if np.sum(a != b) == 1 and tuple(a) < tuple(b):
                pa, pb = to_px(a), to_px(b)
                cv2.line(canvas, tuple(int(round(v)) for v in pa), tuple(int(round(v)) for v in pb), _GRID, 1,
                         cv2.LINE_AA)
    names = ("x", "y", "t")
    for axis in range(3):
        start = np.array([-1.0, -1.0, -1.0])
        end = start.copy()
        end[axis] = 1.0
        pa, pb = to_px(start), to_px(end)
        cv2.line(canvas, tuple(int(round(v)) for v in pa), tuple(int(round(v)) for v in pb), _AXIS, 1,
                 cv2.LINE_AA)
        lo, hi = lims[axis]
        ticks = [t for t in nice_ticks(lo, hi, 4) if lo - 1e-9 <= t <= hi + 1e-9]
        if axis == 2:
            # The x and y labels already crowd the shared corner.
            ticks = [t for t in ticks if t > lo + 0.1 * (hi - lo)]
        for t in ticks:
            p = start.copy()
            p[axis] = 2 * (t - lo) / (hi - lo) - 1
            q = to_px(p)
            cv2.circle(canvas, (int(round(q[0])), int(round(q[1]))), 2, _AXIS, -1, cv2.LINE_AA)
            off = {0: (0, 18), 1: (-8, 4), 2: (6, 16)}[axis]
            _text(canvas, fmt_tick(t), (q[0] + off[0], q[1] + off[1]), 0.38,
                  anchor="right" if axis == 1 else "center")
        lab = to_px(end) + np.array({0: (14, 8), 1: (-4, -10), 2: (16, 2)}[axis])
        _text(canvas, names[axis], (lab[0], lab[1]), 0.6, anchor="center")
    _polyline(canvas, to_px(norm), by_order=True)


def _panel_image(canvas, origin, panel_px, image):
    ox, oy = origin
    x0, y0, w, h = _plot_rect(origin, panel_px)
    _text(canvas, "(e) kernel accumulation (inverted)", (ox + panel_px[0] / 2, oy + 34), 0.55, anchor="center")
    img = np.asarray(image, dtype=np.float64)
    peak = img.max() if img.size and img.max() > 0 else 1.0
    disp = np.clip(255.0 * (1.0 - img / peak), 0, 255).astype(np.uint8)
    ih, iw = disp.shape
    s = min(w / iw, h / ih)
    dw, dh = max(1, int(iw * s)), max(1, int(ih * s))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_NEAREST
    small = cv2.resize(disp, (dw, dh), interpolation=interp)
    px, py = x0 + (w - dw) // 2, y0 + (h - dh) // 2
    canvas[py:py + dh, px:px + dw] = small[:, :, None]
    cv2.rectangle(canvas, (px - 1, py - 1), (px + dw, py + dh), _AXIS, 1)
    _text(canvas, f"{iw} x {ih} px, peak {peak:.3g}", (ox + panel_px[0] / 2, py + dh + 22), 0.42, anchor="center")


def trajectory_figure(pts: np.ndarray, image: np.ndarray, title, panel_px) -> np.ndarray:
    pw, ph = (int(v) for v in panel_px)
    band = 40 if title else 0
    canvas = np.full((2 * ph + band, 3 * pw, 3), 255, dtype=np.uint8)
    if title:
        _text(canvas, title, (3 * pw / 2, 28), 0.7, anchor="center")
    x, y, t = pts[:, 0], pts[:, 1], pts[:, 2]

    _panel_3d(canvas, (0, band), (pw, ph), pts)

    xl, yl = _limits(x), _limits(y)
    # Equal scales on x and y so the top-down view keeps its shape.
    rect = _plot_rect((pw, band), (pw, ph))
    sx = (xl[1] - xl[0]) / rect[2]
    sy = (yl[1] - yl[0]) / rect[3]
    if sx > sy:
        c, half = (yl[0] + yl[1]) / 2, sx * rect[3] / 2
        yl = (c - half, c + half)
    else:
        c, half = (xl[0] + xl[1]) / 2, sy * rect[2] / 2
        xl = (c - half, c + half)
    ax = Axes2D(canvas, rect, xl, yl, y_down=True)
    ax.draw_frame("x", "y (down, as image rows)", "(b) top-down projection x-y")
    ax.plot(x, y, by_order=True)

    ax = Axes2D(canvas, _plot_rect((2 * pw, band), (pw, ph)), _limits(t, 0.0), _limits(x))
    ax.draw_frame("t", "x", "(c) x - t")
    ax.plot(t, x)

    ax = Axes2D(canvas, _plot_rect((0, band + ph), (pw, ph)), _limits(t, 0.0), _limits(y))
    ax.draw_frame("t", "y", "(d) y - t")
    ax.plot(t, y)

    _panel_image(canvas, (pw, band + ph), (pw, ph), image)

    row = int(np.argmax(image.sum(axis=1))) if image.size else 0
    prof = image[row] if image.size else np.zeros(1)
    cols = np.arange(prof.size)
    ax = Axes2D(canvas, _plot_rect((2 * pw, band + ph), (pw, ph)), _limits(cols, 0.0), _limits(prof))
    ax.draw_frame("column (px)", "intensity", f"(f) scanline of (e), row {row}")
    ax.plot(cols, prof)
    return canvas
