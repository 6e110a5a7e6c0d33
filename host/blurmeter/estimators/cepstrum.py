"""``cepstrum``: the classic cepstral estimate of a linear motion-blur length along the rows."""

from __future__ import annotations

import numpy as np

from .base import Estimator

__all__ = ["CepstrumLength"]


class CepstrumLength(Estimator):
    """Blur length from the first negative peak of the row power cepstrum (px).

    A box blur of length L multiplies each row's spectrum by sinc(kL), whose
    zeros at k = n/L make ``log|F|²`` periodic in k; the cepstrum (inverse FFT
    of the log power spectrum) then has a negative peak at lag L (Rom 1975,
    Cannon 1976). The log spectra of the rows that cross the marker are
    averaged (rows without ink only carry noise) before the inverse transform.

    Failure modes: the cepstral peak needs several sinc zeros below the noise
    floor's frequency, so short blurs (a few px, comparable to the lens blur)
    give no peak and the image is reported not measurable; a round marker's
    own width leaves a dip of its own, so lags are searched only up to 80 % of
    the marker's dark core (a smear longer than that is not found); integer lags only.
    """

    name = "cepstrum"
    unit = "px"
    increases_with_blur = True
    summary = "negative peak of the row power cepstrum (Rom/Cannon), integer px"

    def __init__(self, options=None, *, min_length_px: int = 3, min_depth: float = 2.5):
        super().__init__(options)
        self.min_length_px, self.min_depth = int(min_length_px), float(min_depth)

    def params(self) -> dict:
        return {"min_length_px": self.min_length_px, "min_depth": self.min_depth}

    def _measure(self, grey: np.ndarray):
        g = np.asarray(grey, dtype=np.float64)
        paper = float(np.median(g))
        ink = (paper - g) > 0.5 * (paper - float(g.min()))
        rows = np.flatnonzero(ink.sum(axis=1) >= 3)
        if rows.size < 3 or paper - float(g.min()) < 10:
            return self.fail("no dark marker in the crop")
        # Row derivatives: a smeared edge becomes a box of length L, and the rows' mean level
        # and the paper's slow shading drop out.
        block = np.diff(g[rows], axis=1)
        n = block.shape[1]
        window = np.hanning(n)
        power = np.abs(np.fft.rfft(block * window, axis=1)) ** 2
        # Mean of the log spectra: the sinc zeros at k = j/L are common to every row, while the
        # ripple of each row's own chord width differs from row to row and averages out.
        logp = np.log(power + 1e-9 * power.max()).mean(axis=0)
        ceps = np.fft.irfft(logp - logp.mean(), n=n)
        # Lags up to 80 % of the marker's dark core: the core's own width leaves a dip at ~D.
        core = int(ink[rows].sum(axis=1).max())
        lo, hi = self.min_length_px, max(self.min_length_px + 2, min(n // 3, int(0.8 * core)))
        segment = ceps[lo:hi]
        lag = int(np.argmin(segment)) + lo
        spread = float(np.median(np.abs(segment - np.median(segment)))) * 1.4826
        depth = -float(ceps[lag] - np.median(segment)) / spread if spread > 0 else 0.0
        if depth < self.min_depth:
            return self.fail(f"no cepstral peak stands out (depth {depth:.1f} < {self.min_depth:g} noise std): "
                             f"blur too short or too noisy to measure", depth=depth)
        return self.result(float(lag), depth=depth)
