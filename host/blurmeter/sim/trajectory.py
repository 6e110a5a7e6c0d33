"""The paper's illustrative trajectory model (§2.1, Appendices B–D).

A point rotating with amplitude ``A`` and angular frequency ``ω`` while it
drifts horizontally at velocity ``v`` follows

    X(t) = (A cos ωt − v t,  A sin ωt,  t),

a helix in (x, y, t) space; its complex form is ``A e^{iωt} − v t``. Several
components superpose as ``Σ_j A_j e^{i(ω_j t + φ_j)} − v t`` (Appendix D).
Sampling ``t_n = n s`` and depositing a Gaussian kernel at every projected
sample (Appendix C) gives the blur footprint of one exposure.

This is illustration only, as in the paper: the measurement pipeline never uses
it. Units are free; with ``scale=1`` in :func:`accumulate_image`, x and y are
pixels and ``v`` is pixels per unit of t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from . import _figure


@dataclass(frozen=True)
class Component:
    """One rotating component ``A e^{i(ω t + φ)}``.

    Attributes
    ----------
    amplitude : float
        Radius ``A`` (length units, px in the renderings).
    omega : float
        Angular frequency ``ω`` (rad per unit of t).
    phase : float
        Phase offset ``φ`` (rad).
    """

    amplitude: float
    omega: float
    phase: float = 0.0


def _times(t) -> np.ndarray:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"t must be a 1-D array of sample times, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("t must contain finite sample times")
    return arr


def sample_times(n_samples: int, step: float) -> np.ndarray:
    """Sample times ``t_n = n * step`` for ``n = 0 … n_samples - 1`` (§2.1).

    Parameters
    ----------
    n_samples : int
        Number of samples N (>= 1).
    step : float
        Sampling step s (> 0).

    Returns
    -------
    ndarray, shape (N,)
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ValueError(f"n_samples must be an integer >= 1, got {n_samples!r}")
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step must be > 0, got {step!r}")
    return np.arange(int(n_samples), dtype=np.float64) * float(step)


def helix(t, amplitude: float, omega: float, velocity: float) -> np.ndarray:
    """Single-component trajectory ``X(t) = (A cos ωt − v t, A sin ωt, t)``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times.
    amplitude : float
        A, the rotation radius.
    omega : float
        ω, angular frequency (rad per unit of t).
    velocity : float
        v, the horizontal drift; v > 0 moves the point towards −x (leftwards).

    Returns
    -------
    ndarray, shape (N, 3)
        Columns x, y, t.
    """
    return superpose([Component(amplitude, omega, 0.0)], t, velocity)


def superpose(components: Iterable, t, velocity: float = 0.0) -> np.ndarray:
    """Multi-component trajectory ``Σ_j A_j e^{i(ω_j t + φ_j)} − v t`` embedded as (x, y, t).

    Parameters
    ----------
    components : iterable of Component or (A, ω[, φ]) tuples
        The rotating components (Appendix D).
    t : array_like, shape (N,)
        Sample times.
    velocity : float
        Shared horizontal drift v (subtracted from x).

    Returns
    -------
    ndarray, shape (N, 3)
        Columns x = Σ A_j cos(ω_j t + φ_j) − v t, y = Σ A_j sin(ω_j t + φ_j), t.
    """
    tt = _times(t)
    comps = [c if isinstance(c, Component) else Component(*c) for c in components]
    if not comps:
        raise ValueError("superpose needs at least one component")
    if not math.isfinite(velocity):
        raise ValueError(f"velocity must be finite, got {velocity!r}")
    z = np.zeros(tt.shape, dtype=np.complex128)
    for c in comps:
        z += c.amplitude * np.exp(1j * (c.omega * tt + c.phase))
    z -= velocity * tt
    return np.column_stack([z.real, z.imag, tt])


def default_components(n: int, amplitude: float = 40.0, omega_range: tuple[float, float] = (1.0, 6.0),
                       *, seed: int | None = None) -> list[Component]:
    """``n`` components laid out as in the paper's illustrative renders (Appendix D).

    The total radius ``amplitude`` is split into radial partitions (component
    ``j`` gets a share proportional to ``n − j``, so the slowest one is the
    largest), the frequencies are spaced logarithmically over ``omega_range``
    and the phases are spread evenly over the circle, ``φ_j = 2π j / n``. With
    a ``seed``, each phase is moved by a uniform offset within ±π/n.

    Parameters
    ----------
    n : int
        Number of components (>= 1).
    amplitude : float
        Sum of the component radii.
    omega_range : (float, float)
        Lowest and highest angular frequency (> 0).
    seed : int, optional
        Seed of the phase offsets.

    Returns
    -------
    list of Component
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"number of components must be an integer >= 1, got {n!r}")
    lo, hi = (float(w) for w in omega_range)
    if not (lo > 0 and hi >= lo):
        raise ValueError(f"omega_range must be 0 < low <= high, got {omega_range!r}")
    shares = np.arange(n, 0, -1, dtype=np.float64)
    amps = amplitude * shares / shares.sum()
    omegas = np.geomspace(lo, hi, n) if n > 1 else np.array([lo])
    phases = 2 * np.pi * np.arange(n) / n
    if seed is not None:
        phases = phases + np.random.default_rng(seed).uniform(-np.pi / n, np.pi / n, n)
    return [Component(float(a), float(w), float(p)) for a, w, p in zip(amps, omegas, phases)]


def parse_components(spec: str) -> list[Component]:
    """Parse ``"A:omega[:phase],A:omega[:phase],..."`` into components.

    Raises
    ------
    ValueError
        On a malformed entry.
    """
    comps = []
    for item in spec.split(","):
        parts = item.strip().split(":")
        if len(parts) not in (2, 3):
            raise ValueError(f"bad component {item.strip()!r}: use amplitude:omega[:phase]")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise ValueError(f"bad component {item.strip()!r}: not numbers") from None
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"bad component {item.strip()!r}: values must be finite")
        comps.append(Component(*values))
    return comps


def project_to_pixels(points, *, scale: float = 1.0, origin: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
    """Project (x, y[, t]) samples onto the image plane: ``(col, row) = origin + scale * (x, y)``.

    This drops t (the orthographic projection of Appendix C). The paper's
    ``(2N + 1)``-square window with ``x' = x + N + 1`` is ``origin = (N + 1, N + 1)``.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise ValueError(f"points must have shape (N, 2) or (N, 3), got {pts.shape}")
    return np.column_stack([origin[0] + scale * pts[:, 0], origin[1] + scale * pts[:, 1]])


def accumulate_image(points, shape: tuple[int, int], sigma_px: float, *, scale: float = 1.0,
                     origin: Sequence[float] | None = None, truncate: float = 3.0,
                     normalize: bool = False) -> np.ndarray:
    """Render the trajectory by Gaussian-kernel accumulation (Appendix C).

    Every sample deposits ``K(Δx, Δy) = exp(−(Δx² + Δy²) / (2σ²))`` on the
    pixels within ``truncate * sigma_px`` of its rounded position, where
    ``(Δx, Δy)`` is the offset of the pixel centre from the sub-pixel sample.

    Parameters
    ----------
    points : array_like, shape (N, 2) or (N, 3)
        Trajectory samples (x, y[, t]).
    shape : (int, int)
        Output (height, width) in px.
    sigma_px : float
        Kernel spread σ in px (> 0).
    scale : float
        px per trajectory unit.
    origin : (float, float), optional
        Pixel (col, row) of the trajectory origin; default the image centre.
    truncate : float
        Kernel half-width in units of σ (the finite neighbourhood of width K).
    normalize : bool
        Divide each sample's kernel by its discrete sum, so every sample adds
        exactly 1 (minus what falls outside the image). The paper's kernel is
        unnormalised (peak 1, mass ≈ 2πσ²).

    Returns
    -------
    ndarray, shape ``shape``, float64
        The accumulated intensity I[row, col].
    """
    h, w = (int(v) for v in shape)
    if h < 1 or w < 1:
        raise ValueError(f"shape must be positive, got {shape!r}")
    if not (math.isfinite(sigma_px) and sigma_px > 0):
        raise ValueError(f"sigma_px must be > 0, got {sigma_px!r}")
    if origin is None:
        origin = ((w - 1) / 2.0, (h - 1) / 2.0)
    pix = project_to_pixels(points, scale=scale, origin=origin)
    pix = pix[np.all(np.isfinite(pix), axis=1)]
    r = max(1, int(math.ceil(truncate * sigma_px)))
    offs = np.arange(-r, r + 1)
    image = np.zeros(h * w, dtype=np.float64)
    # Chunks bound the (chunk, 2r+1, 2r+1) temporaries for long trajectories.
    chunk = max(1, 200_000 // ((2 * r + 1) ** 2))
    for start in range(0, len(pix), chunk):
        p = pix[start:start + chunk]
        cx = np.rint(p[:, 0]).astype(np.int64)
        cy = np.rint(p[:, 1]).astype(np.int64)
        cols = cx[:, None, None] + offs[None, None, :]
        rows = cy[:, None, None] + offs[None, :, None]
        dx = cols - p[:, 0, None, None]
        dy = rows - p[:, 1, None, None]
        k = np.exp(-(dx * dx + dy * dy) / (2.0 * sigma_px * sigma_px))
        if normalize:
            k /= k.sum(axis=(1, 2), keepdims=True)
        inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
        idx = (rows * w + cols)[inside]
        image += np.bincount(idx, weights=k[inside], minlength=h * w)
    return image.reshape(h, w)


def auto_canvas(points, *, margin_px: int = 12, scale: float = 1.0) -> tuple[tuple[int, int], tuple[float, float]]:
    """Image shape and origin that fit all projected samples with a margin.

    Returns
    -------
    shape : (int, int)
        (height, width) in px.
    origin : (float, float)
        (col, row) of the trajectory origin.
    """
    pts = np.asarray(points, dtype=np.float64)
    x = scale * pts[:, 0]
    y = scale * pts[:, 1]
    w = int(math.ceil(x.max() - x.min())) + 2 * margin_px + 1
    h = int(math.ceil(y.max() - y.min())) + 2 * margin_px + 1
    return (h, w), (margin_px - x.min(), margin_px - y.min())


def projection_figure(points, *, image: np.ndarray | None = None, title: str | None = None,
                      panel_px: tuple[int, int] = (520, 440)) -> np.ndarray:
    """Figure of a trajectory: 3-D view, top-down x–y, x–t and y–t plots, and the rendering.

    Drawn with OpenCV only (lines, ticks and labels with ``cv2.putText``), like
    the paper's Figure 1 (a)–(e).

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Trajectory samples (x, y, t).
    image : ndarray, optional
        Accumulated image to show in panel (e) (any float/int 2-D array; shown
        inverted, dark where samples accumulate). Computed with
        :func:`accumulate_image` (σ = 1.5 px) when omitted.
    title : str, optional
        Figure title.
    panel_px : (int, int)
        (width, height) of one panel in px.

    Returns
    -------
    ndarray, (H, W, 3) uint8 RGB
        A 3 x 2 panel figure: H = 2 * panel height + title band, W = 3 * panel width.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise ValueError(f"points must have shape (N, 3) with N >= 2, got {pts.shape}")
    if image is None:
        shape, origin = auto_canvas(pts)
        image = accumulate_image(pts, shape, 1.5, origin=origin)
    return _figure.trajectory_figure(pts, np.asarray(image, dtype=np.float64), title, panel_px)


__all__ = ["Component", "accumulate_image", "auto_canvas", "default_components", "helix",
           "parse_components", "project_to_pixels", "projection_figure", "sample_times", "superpose"]
