"""The smear kernel and its fit for ``blur-length``: H(k) = V(k) · h(k; L) · e^{-2πikd}.

``h`` is the Fourier transform of the motion kernel, normalised to h(0) = 1
(H and V hold the same ink). In steady light it is a box of length L,
``h = sinc(kL)``. In light that flickers at ``f`` Hz during an exposure of
``T`` s, the smear collects ``n = f·T`` periods of the light's modulation, so
the kernel is a box weighted by a sinusoid whose period, ``L/n`` px, is tied
to the length itself:

    h(x) = box_L(x) · (1 + a·(cos(2πnx/L) − sinc n) + b·sin(2πnx/L)),   |x| <= L/2,

(the ``− sinc n`` keeps the weight's mean at 1, so h stays normalised for
every a, b). Its transform is

    h(k) = sinc(kL) + a·(½[sinc(kL−n) + sinc(kL+n)] − sinc n · sinc(kL))
                    − i·b·½[sinc(kL−n) − sinc(kL+n)].

``a`` and ``b`` (the flicker's phase and depth as seen by this exposure) enter
linearly, so for each (L, d) they are solved in closed form (variable
projection), under a Gaussian prior of width ``prior`` toward 0: where the
smear is short the pattern lies at frequencies the marker barely holds, a and
b are not identifiable, and the prior keeps them (and their cost) near 0.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["shape_factor", "fit_smear"]


def _sinc(x: np.ndarray) -> np.ndarray:
    """sin(πx)/(πx), 1 at 0 (numpy's sinc, without its overhead on these short arrays)."""
    y = np.pi * x
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sin(y) / y
    out[y == 0] = 1.0
    return out


def _dsinc(x: np.ndarray) -> np.ndarray:
    """d sinc(x)/dx = (cos(πx) − sinc(x))/x, 0 at 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (np.cos(np.pi * x) - _sinc(x)) / x
    out[x == 0] = 0.0
    return out


def shape_factor(k: np.ndarray, u: float) -> np.ndarray:
    """sinc(k·√u) for u >= 0, and its continuation sinh(πk√-u)/(πk√-u) for u < 0."""
    if u >= 0:
        return _sinc(k * math.sqrt(u))
    a = math.pi * k * math.sqrt(-u)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sinh(a) / a
    return np.where(a > 0, out, 1.0)


def _flicker_basis(k: np.ndarray, u: float, cycles: float, s0: np.ndarray):
    """Transforms of box·(cos − sinc n) and, times −i, of box·sin, for a box of length √u."""
    kl = k * math.sqrt(u)
    lo, hi = _sinc(kl - cycles), _sinc(kl + cycles)
    return 0.5 * (lo + hi) - math.sin(math.pi * cycles) / (math.pi * cycles) * s0, 0.5 * (lo - hi)


#: Below this u (px²) the u-derivative is taken by differences: the analytic one has a 1/√u.
_ANALYTIC_MIN_U = 4.0


class _Model:
    """The stacked real residual of one image's marginals for parameters p = (u, d, a, b)."""

    def __init__(self, k, H, V, cycles: float, ridge: float):
        self.k, self.H, self.V = k, H, V
        self.cycles, self.root_ridge = float(cycles), math.sqrt(max(ridge, 0.0))
        self.flicker = self.cycles > 0

    def parts(self, u: float, d: float):
        """V·e^{-2πikd}, the TLS weight and the kernel's pieces (box, cos part, sin part) at (u, d)."""
        g = self.V * np.exp(-2j * math.pi * self.k * d)
        s0 = shape_factor(self.k, u)
        w = np.sqrt(1.0 + s0 * s0)
        if not self.flicker or u <= 0:
            # No smear, no pattern to weight: a and b drop out (the prior alone holds them at 0).
            zero = np.zeros_like(s0)
            return g, w, s0, zero, zero
        ca, cb = _flicker_basis(self.k, u, self.cycles, s0)
        return g, w, s0, ca, cb

    def residual(self, p) -> np.ndarray:
        u, d, a, b = p
        g, w, s0, ca, cb = self.parts(u, d)
        r = (self.H - g * (s0 + a * ca - 1j * b * cb)) / w
        out = [r.real, r.imag]
        if self.flicker:
            out.append(self.root_ridge * np.array([a, b]))
        return np.concatenate(out)

    def jacobian(self, p) -> np.ndarray:
        """∂r/∂p analytically (u by central differences near rest, where ∂/∂u of sinc(k√u) is singular)."""
        u, d, a, b = p
        g, w, s0, ca, cb = self.parts(u, d)
        h = s0 + a * ca - 1j * b * cb
        if u > _ANALYTIC_MIN_U:
            L = math.sqrt(u)
            kl, dl = self.k * L, self.k / (2.0 * L)                    # d(kL)/du
            ds0 = _dsinc(kl) * dl
            dh = ds0
            if self.flicker:
                dlo, dhi = _dsinc(kl - self.cycles) * dl, _dsinc(kl + self.cycles) * dl
                sinc_n = math.sin(math.pi * self.cycles) / (math.pi * self.cycles)
                dh = ds0 + a * (0.5 * (dlo + dhi) - sinc_n * ds0) - 1j * b * 0.5 * (dlo - dhi)
            # r = (H − g·h)/w with w = √(1 + s0²): the weight moves with u too.
            r = (self.H - g * h) / w
            du_c = (-g * dh - r * (s0 * ds0 / w)) / w
            dr_du = np.concatenate([du_c.real, du_c.imag] + ([np.zeros(2)] if self.flicker else []))
        else:
            du = max(0.5, 1e-3 * abs(u))
            dr_du = (self.residual((u + du, d, a, b)) - self.residual((u - du, d, a, b))) / (2 * du)
        cols = [2j * math.pi * self.k * g * h / w]
        if self.flicker:
            cols += [-g * ca / w, 1j * g * cb / w]
        J = [dr_du]
        for c in cols:
            col = np.concatenate([c.real, c.imag])
            J.append(np.concatenate([col, np.zeros(2)]) if self.flicker else col)
        if self.flicker:
            J[2][-2] = self.root_ridge
            J[3][-1] = self.root_ridge
        return np.stack(J, axis=1)


def fit_smear(k, H, V, u, d, *, cycles: float = 0.0, ridge: float = 0.0, iterations: int = 30):
    """Fit (u = L², d) and, with ``cycles`` > 0, the flicker weights (a, b).

    Minimises Σ |H − V·h·e^{-2πikd}|² / (1 + sinc²(k√u)) + ridge·(a² + b²) by
    Levenberg-damped Gauss–Newton. H and V carry the same noise per frequency
    bin (both sum every window pixel once), so the residual's variance is
    (1 + |h|²) times it: dividing by that is the maximum-likelihood (total
    least squares) fit. Without it a longer smear that damps V's noise looks
    better, and the estimate is biased upwards in noisy frames. ``ridge`` is
    the noise variance per stacked residual over the prior variance of a and b.
    a and b start from their closed-form (linear) solution at the start (u, d).

    Returns
    -------
    u, d, (a, b), relative residual, objective
        The objective is the minimised sum (residual plus prior), which
        compares fits of one image with different ``cycles``.
    """
    model = _Model(k, H, V, cycles, ridge)
    p = np.array([u, d, 0.0, 0.0])
    if model.flicker and u > 0:
        J = model.jacobian(p)[:, 2:]
        r = model.residual(p)
        p[2:] = np.linalg.solve(J.T @ J + 1e-12 * np.eye(2), -J.T @ r)
    npar = 4 if model.flicker else 2
    r = model.residual(p)
    sse = float(r @ r)
    lam = 1e-3
    for _ in range(iterations):
        J = model.jacobian(p)
        A = J.T @ J
        g = J.T @ r
        improved = done = False
        for _ in range(8):
            step = np.linalg.solve(A + lam * np.diag(np.diag(A)) + 1e-12 * np.eye(npar), -g)
            p_new = p.copy()
            p_new[:npar] += step
            r_new = model.residual(p_new)
            sse_new = float(r_new @ r_new)
            if sse_new <= sse:
                done = sse - sse_new <= 1e-8 * sse
                p, r, sse, lam, improved = p_new, r_new, sse_new, max(lam / 3, 1e-7), True
                break
            lam *= 10
        if not improved or done:
            break
    n = 2 * k.size
    fit_sse = float(r[:n] @ r[:n])
    scale = float(np.vdot(H, H).real) / 2.0
    return (float(p[0]), float(p[1]), (float(p[2]), float(p[3])),
            (math.sqrt(fit_sse / scale) if scale > 0 else math.inf), sse)
