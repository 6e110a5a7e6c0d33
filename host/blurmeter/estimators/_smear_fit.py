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

__all__ = ["shape_factor", "fit_smear", "StretchedMarginal", "u_influence"]


def _sinc(x: np.ndarray) -> np.ndarray:
    """sin(πx)/(πx), 1 at 0 (numpy's sinc, without its overhead on these short arrays).

    The division skips the zeros (``where``) instead of silencing their warning: entering
    ``np.errstate`` costs more than the arithmetic on ~150 frequencies, and the fits call this
    a few hundred times per frame."""
    y = np.pi * x
    return np.divide(np.sin(y), y, out=np.ones_like(y), where=y != 0)


def _dsinc(x: np.ndarray, sinc_x: np.ndarray | None = None) -> np.ndarray:
    """d sinc(x)/dx = (cos(πx) − sinc(x))/x, 0 at 0 (``sinc_x``: sinc(x) where already known)."""
    if sinc_x is None:
        sinc_x = _sinc(x)
    return np.divide(np.cos(np.pi * x) - sinc_x, x, out=np.zeros_like(x), where=x != 0)


def shape_factor(k: np.ndarray, u: float) -> np.ndarray:
    """sinc(k·√u) for u >= 0, and its continuation sinh(πk√-u)/(πk√-u) for u < 0."""
    if u >= 0:
        return _sinc(k * math.sqrt(u))
    a = math.pi * k * math.sqrt(-u)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sinh(a) / a
    return np.where(a > 0, out, 1.0)


def _flicker_basis(k: np.ndarray, u: float, cycles: float):
    """sinc(kL) and the transforms of box·(cos − sinc n) and, times −i, of box·sin, for a box of
    length L = √u; and the sincs' arguments and values, stacked (kL, kL − n, kL + n: one call
    for the three, whose derivatives the Jacobian takes in one call too)."""
    kl = k * math.sqrt(u)
    x = np.concatenate([kl, kl - cycles, kl + cycles])
    sincs = _sinc(x)
    s0, lo, hi = sincs.reshape(3, -1)
    ca = 0.5 * (lo + hi) - math.sin(math.pi * cycles) / (math.pi * cycles) * s0
    return s0, ca, 0.5 * (lo - hi), (x, sincs)


#: Below this u (px²) the u-derivative is taken by differences: the analytic one has a 1/√u.
_ANALYTIC_MIN_U = 4.0


class StretchedMarginal:
    """A marginal's transform at stretched frequencies, ``V(s·k)``, about its centroid.

    The marginal of an ellipse along any axis is the same half-disc profile at
    another width, so the dot's row marginal is its column marginal stretched by
    the ratio of its widths (1 for a round dot; 0.98-1.02 for a 1 % elliptic
    print or a card tilted by 8°). Its transform at the fitted grid ``k`` (equally
    spaced) is a chirp z-transform (Bluestein: three FFTs), exact for the sampled
    profile, so the stretch is fitted like the length, at a few FFTs per step.

    Parameters
    ----------
    profile : numpy.ndarray
        The column marginal V(y) (real).
    k : numpy.ndarray
        The fitted frequencies, equally spaced (cycles/px).
    """

    def __init__(self, profile: np.ndarray, k: np.ndarray):
        x = np.asarray(profile, dtype=float)
        self.k = np.asarray(k, dtype=float)
        n_in, n_out = x.size, self.k.size
        y = np.arange(n_in, dtype=float)
        self.centre = float((x * y).sum() / x.sum())
        self._y = y
        self._x = np.stack([x, x * (y - self.centre)])
        self._dk = float(self.k[1] - self.k[0]) if n_out > 1 else 1.0
        self._nfft = 1 << int(math.ceil(math.log2(n_in + n_out - 1)))
        m = np.arange(-(n_in - 1), n_out, dtype=float)
        self._m, self._mi = m * m, np.mod(m.astype(int), self._nfft)
        self._j = np.arange(n_out, dtype=float)
        # The chirps' s-free factors (the fit asks for a new s at every step).
        self._y_rel, self._y_sq = y - self.centre, y * y
        self._j_out = 2.0 * self._j * self.centre - self._j * self._j
        self._cache = (None, None)

    def at(self, s: float):
        """``(V(s·k), ∂V(s·k)/∂s)``, both about the centroid (complex arrays on ``k``)."""
        if self._cache[0] == s:
            return self._cache[1]
        beta = s * self._dk
        j = self._j
        a = self._x * np.exp(-2j * math.pi * s * self.k[0] * self._y_rel - 1j * math.pi * beta * self._y_sq)
        c = np.zeros(self._nfft, dtype=complex)
        c[self._mi] = np.exp(1j * math.pi * beta * self._m)
        conv = np.fft.ifft(np.fft.fft(a, self._nfft, axis=1) * np.fft.fft(c), axis=1)[:, :j.size]
        out = conv * np.exp(1j * math.pi * beta * self._j_out)
        value, dvalue = out[0], -2j * math.pi * self.k * out[1]
        self._cache = (s, (value, dvalue))
        return value, dvalue


class _Model:
    """The stacked real residual of one image's marginals for parameters p = (u, d, s, a, b).

    ``V`` is either the column marginal's transform on ``k`` (the stretch s is then held at 1)
    or a :class:`StretchedMarginal`.
    """

    def __init__(self, k, H, V, cycles: float, ridge: float, stretch_ridge: float = 0.0):
        self.k, self.H = k, H
        self.stretch = isinstance(V, StretchedMarginal)
        self.V = V
        self.cycles, self.root_ridge = float(cycles), math.sqrt(max(ridge, 0.0))
        self.root_stretch = math.sqrt(max(stretch_ridge, 0.0))
        self.flicker = self.cycles > 0
        self.free = [0, 1] + ([2] if self.stretch else []) + ([3, 4] if self.flicker else [])
        # The last point evaluated and its parts: Gauss-Newton takes the Jacobian where it has
        # just evaluated (and accepted) the residual, so the exponentials, sincs and the
        # stretched marginal's FFTs at that point are computed once, not twice.
        self._at = (None, None)

    def marginal(self, s: float):
        if self.stretch:
            return self.V.at(s)
        return self.V, None

    def parts(self, u: float, d: float, s: float = 1.0):
        """V(s·k)·e^{-2πikd}, its s-derivative, the TLS weight, the kernel's pieces at (u, d, s)
        and the flicker's sincs, arguments and values stacked (None without flicker)."""
        key = (u, d, s)
        if self._at[0] == key:
            return self._at[1]
        out = self._parts(u, d, s)
        self._at = (key, out)
        return out

    def _parts(self, u: float, d: float, s: float):
        shift = np.exp(-2j * math.pi * self.k * d)
        vs, dvs = self.marginal(s)
        g = vs * shift
        dg = dvs * shift if dvs is not None else None
        if not self.flicker or u <= 0:
            # No smear, no pattern to weight: a and b drop out (the prior alone holds them at 0).
            s0 = shape_factor(self.k, u)
            zero = np.zeros_like(s0)
            return g, dg, np.sqrt(1.0 + s0 * s0), s0, zero, zero, None
        # sinc(kL) as shape_factor gives it for u > 0, with the flicker's two shifted sincs.
        s0, ca, cb, stacked = _flicker_basis(self.k, u, self.cycles)
        return g, dg, np.sqrt(1.0 + s0 * s0), s0, ca, cb, stacked

    def _priors(self, p) -> list:
        out = []
        if self.stretch:
            out.append(self.root_stretch * np.array([p[2] - 1.0]))
        if self.flicker:
            out.append(self.root_ridge * np.array([p[3], p[4]]))
        return out

    def residual(self, p) -> np.ndarray:
        u, d, s, a, b = p
        g, _, w, s0, ca, cb, _ = self.parts(u, d, s)
        r = (self.H - g * (s0 + a * ca - 1j * b * cb)) / w
        return np.concatenate([r.real, r.imag] + self._priors(p))

    def flicker_columns(self, p) -> np.ndarray:
        """The Jacobian's columns of (a, b) alone (the closed-form start of the weights)."""
        g, _, w, s0, ca, cb, _ = self.parts(*p[:3])
        n_prior = (1 if self.stretch else 0) + 2
        J = np.zeros((2 * self.k.size + n_prior, 2))
        for j, c in enumerate((-g * ca / w, 1j * g * cb / w)):
            J[:, j] = np.concatenate([c.real, c.imag, np.zeros(n_prior)])
            J[2 * self.k.size + n_prior - 2 + j, j] = self.root_ridge
        return J

    def jacobian(self, p) -> np.ndarray:
        """∂r/∂p for the free parameters, analytically (u by central differences near rest,
        where ∂/∂u of sinc(k√u) is singular)."""
        u, d, s, a, b = p
        g, dg, w, s0, ca, cb, shifted = self.parts(u, d, s)
        h = s0 + a * ca - 1j * b * cb
        n_prior = (1 if self.stretch else 0) + (2 if self.flicker else 0)
        if u > _ANALYTIC_MIN_U:
            L = math.sqrt(u)
            kl, dl = self.k * L, self.k / (2.0 * L)                    # d(kL)/du
            if self.flicker:
                # The three sincs' derivatives in one call: their arguments (kL, kL ∓ n) and
                # values come stacked from parts.
                ds0, dlo, dhi = _dsinc(*shifted).reshape(3, -1) * dl
                sinc_n = math.sin(math.pi * self.cycles) / (math.pi * self.cycles)
                dh = ds0 + a * (0.5 * (dlo + dhi) - sinc_n * ds0) - 1j * b * 0.5 * (dlo - dhi)
            else:
                ds0 = _dsinc(kl, s0) * dl                    # s0 = sinc(kL) here (u > 0)
                dh = ds0
            # r = (H − g·h)/w with w = √(1 + s0²): the weight moves with u too.
            r = (self.H - g * h) / w
            du_c = (-g * dh - r * (s0 * ds0 / w)) / w
            dr_du = None
        else:
            du = max(0.5, 1e-3 * abs(u))
            up, dn = np.array(p, dtype=float), np.array(p, dtype=float)
            up[0] += du
            dn[0] -= du
            dr_du = (self.residual(up) - self.residual(dn)) / (2 * du)
        cols = [2j * math.pi * self.k * g * h / w]
        if self.stretch:
            cols.append(-dg * h / w)
        if self.flicker:
            cols += [-g * ca / w, 1j * g * cb / w]
        # Filled in place (the real parts, the imaginary parts, the priors' rows), not stacked
        # from concatenated columns: the fit takes this a few dozen times per frame.
        nk = self.k.size
        J = np.zeros((2 * nk + n_prior, 1 + len(cols)))
        if dr_du is None:
            J[:nk, 0], J[nk:2 * nk, 0] = du_c.real, du_c.imag
        else:
            J[:, 0] = dr_du
        for i, c in enumerate(cols, start=1):
            J[:nk, i], J[nk:2 * nk, i] = c.real, c.imag
        row = 2 * nk
        if self.stretch:
            J[row, 2] = self.root_stretch
            row += 1
        if self.flicker:
            J[row, -2] = self.root_ridge
            J[row + 1, -1] = self.root_ridge
        return J


def fit_smear(k, H, V, u, d, *, cycles: float = 0.0, ridge: float = 0.0, stretch: float = 1.0,
              stretch_ridge: float = 0.0, iterations: int = 30):
    """Fit (u = L², d), the stretch s with a :class:`StretchedMarginal` ``V``, and, with
    ``cycles`` > 0, the flicker weights (a, b).

    Minimises Σ |H − V(s·k)·h·e^{-2πikd}|² / (1 + sinc²(k√u)) + ridge·(a² + b²)
    + stretch_ridge·(s − 1)² by Levenberg-damped Gauss–Newton. H and V carry
    the same noise per frequency bin (both sum every window pixel once), so the
    residual's variance is (1 + |h|²) times it: dividing by that is the
    maximum-likelihood (total least squares) fit. Without it a longer smear
    that damps V's noise looks better, and the estimate is biased upwards in
    noisy frames. ``ridge`` and ``stretch_ridge`` are the noise variance per
    stacked residual over the prior variances of a, b and of s − 1. a and b
    start from their closed-form (linear) solution at the start (u, d, s).

    Returns
    -------
    u, d, (a, b), relative residual, objective, s
        The objective is the minimised sum (residual plus priors), which
        compares fits of one image with different ``cycles``.
    """
    model = _Model(k, H, V, cycles, ridge, stretch_ridge)
    p = np.array([u, d, stretch if model.stretch else 1.0, 0.0, 0.0])
    free = np.array(model.free)
    if model.flicker and u > 0:
        J = model.flicker_columns(p)
        r = model.residual(p)
        p[3:] = np.linalg.solve(J.T @ J + 1e-12 * np.eye(2), -J.T @ r)
    npar = free.size
    r = model.residual(p)
    sse = float(r @ r)
    lam = 1e-3
    tiny = 1e-12 * np.eye(npar)
    for _ in range(iterations):
        J = model.jacobian(p)
        A = J.T @ J
        g = J.T @ r
        improved = done = False
        for _ in range(8):
            step = np.linalg.solve(A + lam * np.diag(np.diag(A)) + tiny, -g)
            p_new = p.copy()
            p_new[free] += step
            r_new = model.residual(p_new)
            sse_new = float(r_new @ r_new)
            if sse_new <= sse:
                # 1e-6, not 1e-8: 11 % fewer steps on strongly flickering frames, lengths within 0.02 px.
                done = sse - sse_new <= 1e-6 * sse
                p, r, sse, lam, improved = p_new, r_new, sse_new, max(lam / 3, 1e-7), True
                break
            lam *= 10
        if not improved or done:
            break
    n = 2 * k.size
    fit_sse = float(r[:n] @ r[:n])
    scale = float(np.vdot(H, H).real) / 2.0
    return (float(p[0]), float(p[1]), (float(p[3]), float(p[4])),
            (math.sqrt(fit_sse / scale) if scale > 0 else math.inf), sse, float(p[2]))


#: Oversampling of the grid on which :func:`u_influence` reads the rows' part.
_FINE = 8


def u_influence(k, H, V, fit, shape, *, cycles: float = 0.0, ridge: float = 0.0,
                stretch_ridge: float = 0.0, n_fft: int = 0) -> np.ndarray:
    """∂u/∂c: the fitted u = L²'s linear response to each pixel of the coverage ``c`` (``shape``)
    whose marginals gave ``H`` and ``V`` (:func:`fit_smear`'s return value ``fit`` on them).

    A pixel (x, y) adds ``e^{−2πikx}`` to H(k) and ``e^{−2πisk(y − centre)}`` to V(s·k), so the
    Gauss-Newton step ``−(JᵀJ)⁻¹Jᵀ Δr`` it causes is ``A(x) + B(y)``: two sums over the bins.
    The noise of u is then the noise of ``Σ ∂u/∂c · c`` (``_marker_ink.coverage_noise``), which
    counts what a per-bin error misses: the bins are zero-padded (neighbours share their noise),
    and the flat field's own noise reaches whole rows and columns. Not counted: the rolling
    shutter's unshearing (a phase per row; small at rest, where this matters) and V's centroid.
    ``n_fft``: the FFT length whose bins ``k`` are (then A(x) is one FFT).
    """
    model = _Model(k, H, V, cycles, ridge, stretch_ridge)
    u, d, (a, b), _, _, s = fit
    s = s if model.stretch else 1.0  # without the stretch prior the fit keeps s = 1
    p = np.array([u, d, s, a, b])
    J = model.jacobian(p)
    nk = k.size
    row = (np.linalg.pinv(J.T @ J) @ J.T)[0]
    q = row[:nk] - 1j * row[nk:2 * nk]
    _, _, w, s0, ca, cb, _ = model.parts(u, d, s)
    h = s0 + a * ca - 1j * b * cb
    nr, nc = shape
    centre = V.centre if model.stretch else 0.0

    def series(t, coef):
        """Re Σ_k coef_k e^{−2πikt} at each t."""
        phase = (2.0 * math.pi) * np.outer(t, k)
        return np.cos(phase) @ coef.real + np.sin(phase) @ coef.imag

    j = np.rint(k * n_fft).astype(int) if n_fft else None
    if j is not None and np.allclose(j, k * n_fft) and j.max() < n_fft and nc <= n_fft:
        # The bins are the FFT's own (k = j / n_fft): the columns' sum is one FFT.
        spectrum = np.zeros(n_fft, dtype=complex)
        spectrum[j] = q / w
        ax = -np.fft.fft(spectrum)[:nc].real
        # The rows' part at the stretched positions s·(y − centre): the same series on a grid 8×
        # finer (one FFT), read between its points (it holds at most max_frequency cycles/px,
        # 0.04 cycles a grid step: linear reading errs < 1 %).
        fine = _FINE * n_fft
        spectrum = np.zeros(fine, dtype=complex)
        spectrum[j] = q * np.exp(-2j * math.pi * k * d) * h / w
        grid = np.fft.fft(spectrum).real
        t = np.mod(s * (np.arange(nr) - centre) * _FINE, fine)
        by = np.interp(t, np.arange(fine + 1), np.append(grid, grid[0]))
    else:
        ax = -series(np.arange(nc, dtype=float), q / w)
        by = series(s * (np.arange(nr) - centre), q * np.exp(-2j * math.pi * k * d) * h / w)
    return ax[None, :] + by[:, None]
