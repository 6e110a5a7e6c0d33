"""The marker's centre along the motion in flickering light: a fit of the smear's two ramps.

The half-contrast crossings of a smeared dot's middle rows sit at the same quantile of the
light the exposure collected, not at its start and end: under a lamp that flickers at
100 or 120 Hz by 50-90 % the light's median time moves away from mid-exposure, and the
crossings' midpoint with it (by up to 9 px at 80 px of smear on the outside renderer's
``harsh`` frames). The geometric centre at mid-exposure is the middle of the smear's
*support*: where its ramps start and end, which only a model of the ramps can place
under the lens blur and the noise.

In linear light, along a band of the dot's middle rows (where the dot's chord is its
diameter 2R), the ink coverage is

    c(x) = [P(x + R − x0) − P(x − R − x0)] ⊗ G_σ,        x0 = pc − L/2,

with P the cumulative light along the smear: P rises from 0 at 0 to 1 at L with slope
w(ξ)/L, and w is the light's weighting over the exposure, a sinusoid of ``n`` periods
(mains flicker; n = flicker frequency × exposure, about 1.5-2.2 for 50 or 60 Hz mains
and a 1/60 s exposure, fitted):

    w(ξ) = 1 + a·(cos θ − sinc n) + b·sin θ,        θ = 2πn(ξ/L − ½),

the same kernel as ``blur-length``'s (``estimators/_smear_fit.py``), here in space along one
band rather than in Fourier space over the whole dot, so that the finder needs no
estimator. The profile is ``B0 + B1·x − A·c(x)`` (paper level with a slope, ink contrast):
linear in (B0, B1, A, A·a, A·b), solved in closed form for each (pc, L, R, σ, n), which a
damped Gauss–Newton fits.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["smear_centre_x", "srgb_to_linear"]

#: Bounds of the nonlinear parameters (pc and R are bounded by the band's extent).
_N_RANGE = (0.8, 3.0)
_N_STARTS = (1.8,)
#: Shortest smear (px) whose centre is fitted: shorter ones move the midpoint by < 0.5 px.
_MIN_LENGTH_PX = 8.0
#: Spread of the ramps' 25/50/75 % midpoints (px) above which the light is taken as uneven.
_ASYMMETRY_PX = 0.4
#: Relative decrease of the residual below which the fit has converged (1e-6 cost 20 % more
#: time and changed no length of the strong-flicker test frames by 0.01 px).
_TOLERANCE = 1e-4
#: Paper kept beyond each foot of the smear (the level's slope is fitted there).
_PAPER_PX = 8


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve inverted (v on 0..1)."""
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _cumulative(xi: np.ndarray, L, n):
    """P's three parts (1, a, b) at positions ``xi`` from the smear's start (clipped to [0, L]).

    ``L`` and ``n`` are scalars or columns (one smear per row of ``xi``: the fit's trial
    parameters evaluated in one pass)."""
    t = np.minimum(np.maximum(xi, 0.0), L) / L    # np.clip's floats, without its dispatch
    # The flicker's parts of P vanish before the ramp (t = 0) and after it (t = 1: the weight's
    # mean-free parts integrate to 0 over the whole smear), so the sines are taken on the ramp
    # alone, about a third of the band's pixels (the fit evaluates this a few hundred times).
    ramp = (t > 0.0) & (t < 1.0)
    n_r = np.broadcast_to(n, t.shape)[ramp]
    t_r = t[ramp]
    theta = 2.0 * math.pi * n_r * (t_r - 0.5)
    two_pi_n = 2.0 * math.pi * n_r
    sin_n = np.sin(math.pi * n_r)
    pa = np.zeros_like(t)
    pb = np.zeros_like(t)
    pa[ramp] = (np.sin(theta) + sin_n) / two_pi_n - sin_n / (math.pi * n_r) * t_r
    pb[ramp] = (np.cos(math.pi * n_r) - np.cos(theta)) / two_pi_n
    return t, pa, pb


@functools.lru_cache(maxsize=64)
def _half_pixel_gaussian(sigma: float) -> np.ndarray:
    """The lens blur's kernel (σ px) on the half-pixel grid, normalised, as a 1 × n row (the
    fit asks for a few σ per band, many times each)."""
    half = int(math.ceil(6.0 * sigma))
    g = np.exp(-0.5 * (np.arange(-half, half + 1) * 0.5 / sigma) ** 2)
    return (g / g.sum())[None, :]


class _Ramps:
    """The band's model on its pixels: columns (1, x, −c₁, −c_a, −c_b) for the nonlinear q =
    (pc, L, R, n) or, with the lens blur, (pc, L, R, n, σ)."""

    def __init__(self, x: np.ndarray, profile: np.ndarray, blur: bool = False):
        self.x, self.y, self.blur = x, profile, blur
        self.xn = (x - x.mean()) / max(1.0, float(np.ptp(x)))
        self.ones = np.ones_like(x)
        # With the blur: the model on a half-pixel grid, blurred, then binned to the pixels.
        self.fine = (x[:, None] + np.array([-0.25, 0.25])[None, :]).ravel() if blur else x
        # Both ramps' positions at once: fine + R and fine − R, as fine ± 1·R.
        self._fine2 = np.concatenate([self.fine, self.fine])[None, :]
        self._sign = np.repeat([1.0, -1.0], self.fine.size)[None, :]

    def basis(self, q) -> np.ndarray:
        return self.bases(np.asarray(q, dtype=float)[None, :])[0]

    def bases(self, Q: np.ndarray) -> np.ndarray:
        """The basis (pixels × 5) for each row of parameters ``Q`` (one stacked array).

        The fit's finite-difference Jacobian needs one basis per parameter: evaluated together
        they cost one pass of numpy calls instead of five (on a band of a few hundred pixels the
        calls' overhead, not their arithmetic, is the time)."""
        pc, L, R, n = (Q[:, i:i + 1] for i in range(4))
        x0 = pc - 0.5 * L
        m = self.fine.size
        # Both ramps in one evaluation (fine + R − x0, then fine − R − x0: the floats of two).
        both = np.stack(_cumulative(self._fine2 + self._sign * R - x0, L, n), axis=1)
        parts = both[:, :, m:] - both[:, :, :m]                                  # (trials, 3, fine)
        if self.blur:
            import cv2

            sigmas = Q[:, 4]
            if (sigmas == sigmas[0]).all():
                groups = [(slice(None), float(sigmas[0]))]
            else:
                # One filtering call per distinct blur (every trial's three parts that share it).
                groups = [(np.flatnonzero(sigmas == sg), float(sg)) for sg in np.unique(sigmas)]
            out = np.empty((Q.shape[0], 3, self.x.size))
            for rows, sigma in groups:
                chunk = parts[rows]
                blurred = cv2.filter2D(chunk.reshape(-1, m), -1, _half_pixel_gaussian(sigma),
                                       borderType=cv2.BORDER_REPLICATE)    # edge values repeated
                pairs = blurred.reshape(chunk.shape[0], 3, -1, 2)
                out[rows] = (pairs[..., 0] + pairs[..., 1]) * 0.5    # the half-pixels' mean
            parts = out
        X = np.empty((Q.shape[0], self.x.size, 5))
        X[:, :, 0] = 1.0
        X[:, :, 1] = self.xn
        X[:, :, 2:] = parts.transpose(0, 2, 1)
        return X

    def solve(self, q):
        r, coef = self.solve_many(np.asarray(q, dtype=float)[None, :])
        return r[0], coef[0]

    def solve_many(self, Q: np.ndarray):
        """Residuals (trials × pixels) and linear coefficients for each row of ``Q``."""
        X = self.bases(Q)
        Xt = X.transpose(0, 2, 1)
        coef = np.linalg.solve(Xt @ X + _RIDGE, (Xt @ self.y)[:, :, None])[:, :, 0]
        r = self.y - (X @ coef[:, :, None])[:, :, 0]
        return r, coef


#: The normal equations' ridge (keeps a degenerate basis solvable).
_RIDGE = 1e-12 * np.eye(5)


def _clip(q, lo, hi):
    return np.minimum(np.maximum(q, lo), hi)


def _window(y: np.ndarray, cx: float):
    """The smear and a little paper on each side: (start, stop) in ``y``, paper and ink levels.

    From the midpoint outwards, each side's paper is the brightest level within reach (the
    card's paper; a card edge or the wall beyond it lies farther out and is not taken in), and
    the smear's foot the first point from the dot outwards within 3 % of the contrast of it.
    """
    s = np.convolve(np.pad(y, 2, mode="edge"), np.full(5, 0.2), mode="valid")
    c = int(round(min(max(cx, 0), y.size - 1)))
    ink = float(s[max(0, c - 3):c + 4].min())
    ends = []
    for side in (s[c::-1], s[c:]):
        top = int(np.argmax(side))
        paper = float(side[top])
        if not paper > ink or top < 3:
            return None
        near = np.flatnonzero(side[:top + 1] >= paper - 0.03 * (paper - ink))
        ends.append((int(near[0]), paper))
    (left, pl), (right, pr) = ends
    start, stop = c - left - _PAPER_PX, c + right + _PAPER_PX + 1
    if start < 0 or stop > y.size:
        return None
    # The paper's level, a straight line between the two feet (vignetting, a light gradient).
    paper = np.interp(np.arange(start, stop), [c - left, c + right], [pl, pr])
    return start, stop, paper, ink


def _extent(cov: np.ndarray, level: float):
    above = np.flatnonzero(cov > level)
    if above.size == 0:
        return None
    return float(above[0]), float(above[-1])


def smear_centre_x(profile: np.ndarray, cx: float, iterations: int = 12, blur: bool = False,
                   starts=_N_STARTS, only_uneven: bool = True):
    """The smear's centre along the band ``profile`` (linear light), or None to keep ``cx``.

    Parameters
    ----------
    profile : numpy.ndarray
        Mean linear-light level of the dot's middle rows along the motion (1-D), with paper
        beyond both ends of the smear.
    cx : float
        The half-contrast midpoint (index into ``profile``).
    blur : bool
        Fit the lens blur of the ramps too (a Gaussian): the centre does not need it (both ends
        are blurred alike), the light's period does (a soft lens biases it by a few hundredths
        without it); it costs about three times as much.
    starts : sequence of float
        Periods per exposure the fit starts from (the best fit is kept): the default, one start
        between 100 and 120 Hz light at 1/60 s, places the centre; the period itself is read
        best from each candidate's own start.
    only_uneven : bool
        Fit only where the light was uneven about mid-exposure (the crossings' midpoints
        disagree): there is no centre to correct otherwise. False fits any smear long enough
        (to read the light's period, which light symmetric about mid-exposure shows too).

    Returns
    -------
    (pc, details) or None
        ``pc`` (index into ``profile``) and the fit's (length, radius, cycles, depth) when the
        light was uneven enough over the exposure to move the half-contrast midpoint, the smear
        is long enough to show it and the fit converged to a physical light (depth < 1.2);
        None otherwise (steady or nearly steady light, a short smear: the midpoint stands).
    """
    full = np.asarray(profile, dtype=float)
    win = _window(full, cx)
    if win is None:
        return None
    start, stop, paper, ink = win
    y = full[start:stop]
    cov = (paper - y) / (paper - ink)
    feet, tops = _extent(cov, 0.1), _extent(cov, 0.9)
    if feet is None or tops is None:
        return None
    # Between 10 % and 90 %: 2R + 0.8 L and 2R − 0.8 L for a smear shorter than the dot.
    L0 = ((feet[1] - feet[0]) - (tops[1] - tops[0])) / 1.6
    R0 = ((feet[1] - feet[0]) + (tops[1] - tops[0])) / 4.0
    if L0 < _MIN_LENGTH_PX or L0 >= 1.6 * R0:
        return None
    # Midpoints of the two ramps' crossings at several coverages: equal for any light symmetric
    # about mid-exposure (steady, or a flicker peak in the middle), whose midpoint is right.
    mids = []
    for q in (0.25, 0.5, 0.75):
        e = _crossing_pair(cov, q)
        if e is None:
            return None
        mids.append(0.5 * (e[0] + e[1]))
    if only_uneven and max(mids) - min(mids) < _ASYMMETRY_PX:
        return None
    x = np.arange(y.size, dtype=float)
    model = _Ramps(x, y, blur)
    lo = np.array([feet[0], 0.5 * L0, 0.7 * R0, _N_RANGE[0]] + ([0.3] if blur else []))
    hi = np.array([feet[1], min(2.0 * L0, 1.8 * R0), 1.3 * R0, _N_RANGE[1]] + ([6.0] if blur else []))
    npar = lo.size
    best = None
    # Two starts in n: 100 Hz and 120 Hz light at a 1/60 s exposure (either mains; the
    # objective has a minimum per flicker pattern).
    for n0 in starts:
        q = _clip(np.array([0.5 * (feet[0] + feet[1]), L0, R0, n0] + ([1.5] if blur else [])), lo, hi)
        r, coef = model.solve(q)
        sse, lam = float(r @ r), 1e-2
        for _ in range(iterations):
            h = np.array([0.05, 0.05, 0.05, 0.005, 0.02])[:npar]
            # Forward differences, every parameter's trial in one stacked evaluation.
            J = ((model.solve_many(q[None, :] + np.diag(h))[0] - r) / h[:, None]).T
            A, g = J.T @ J, J.T @ r
            improved = done = False
            for _ in range(5):
                step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -g)
                q_new = _clip(q + step, lo, hi)
                r_new, coef_new = model.solve(q_new)
                sse_new = float(r_new @ r_new)
                if sse_new < sse:
                    done = sse - sse_new <= _TOLERANCE * sse
                    q, r, coef, sse, lam, improved = q_new, r_new, coef_new, sse_new, max(lam / 3, 1e-6), True
                    break
                lam *= 10
            if not improved or done:
                break
        if best is None or sse < best[0]:
            best = (sse, q, coef)
    sse, q, coef = best
    pc, L, R, n = (float(v) for v in q[:4])
    contrast = float(coef[2])
    if not contrast > 0:
        return None
    depth = math.hypot(coef[3], coef[4]) / contrast
    if depth >= 1.2:
        return None
    return start + pc, {"length": L, "radius": R, "cycles": n, "depth": depth,
                "rms": math.sqrt(sse / y.size) / contrast}


def _crossing_pair(cov: np.ndarray, q: float):
    """Sub-pixel first rise above and last fall below coverage ``q``."""
    above = np.flatnonzero(cov > q)
    if above.size == 0 or above[0] == 0 or above[-1] == cov.size - 1:
        return None
    i, j = int(above[0]), int(above[-1])
    first = i - (cov[i] - q) / (cov[i] - cov[i - 1])
    last = j + (cov[j] - q) / (cov[j] - cov[j + 1])
    return float(first), float(last)
