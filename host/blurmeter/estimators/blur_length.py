"""``blur-length``: the physical smear length along the motion, in px, from the marker's marginals.

Why it works. In linear light, after flat-fielding by the paper, the image of
the moving dot is ``c = disc ⊗ box_L ⊗ psf`` (ink coverage): the dot's disc,
smeared by a box of length ``L`` along the motion (x) and blurred by the lens.
Summing the image over one axis turns a 2-D convolution into a 1-D one:

* the row marginal (sum over rows) is ``H = chord ⊗ box_L ⊗ psf_x``;
* the column marginal (sum over columns) is ``V = chord ⊗ psf_y``, because a
  shift along x does not change a row's sum;

where ``chord`` is the disc's marginal, the same function in x and y. For a
round marker and an isotropic lens, therefore, ``H = V ⊗ box_L`` exactly:
the marker's own size and the focus cancel, and what remains is the motion
kernel. In Fourier space ``H(k) = V(k) · sinc(kL) · exp(-2πikd)``, and a
two-parameter least-squares fit gives ``L`` (and the offset ``d``). Nothing
depends on where the marker sits in the crop or on the direction of motion,
the value is linear in the speed over the whole range (no saturation: every
row of the marker contributes, however long the smear), and it uses every
marker pixel, so the noise averages out.

Camera effects it undoes:

* the tone curve (sRGB by default, ``tone_curve``) is inverted first;
* uneven light, vignetting, the exposure level and flicker bands are divided
  out by a smooth (quadratic) fit of the paper around the marker;
* a rolling shutter shears the smear (each row read a little later); the shear
  is measured from the row centroids and removed in the row spectra before
  summing, so ``H`` is that of an unsheared marker;
* light that flickers during the exposure (mains lamps: twice the mains
  frequency) weights the smear unevenly, so the kernel is not a box: it is a
  box times ``1 + a·cos + b·sin`` of ``n = flicker_hz × exposure_s`` periods
  over its length, a and b fitted with the length (``_smear_fit``). With the
  pure box, 10 % flicker at 100 Hz in a 1/60 s exposure costs 0.5-0.6 px RMS
  at 70 px; with this kernel 0.08 px. ``flicker_hz=0`` fits the pure box.
  Several candidate frequencies (default 100 and 120 Hz: lamps on 50 or 60
  Hz mains) are each fitted to a smear long enough to show the pattern, and
  the better fit is kept.

The fit is made in ``u = L²``, allowed to go slightly negative (``sinc``
continued as ``sinh``) so that it is smooth through rest. The value reported
is the length under the constraint L >= 0: ``√u``, and 0 where the fitted u
is negative (``details["signed_length_px"]`` keeps the signed ``sign(u)·√|u|``).
Where u lies within two of its own standard deviations of 0 the frame cannot
tell the smear from rest, and the value is 0, below the detection limit
(revision 8; ``details["detection_limit_px"]``): the deviation is the frame's
noise, measured at JPEG's block scale in the paper around the dot, carried
through the flat field and the fit (``_smear_fit.u_influence``,
``_marker_ink.coverage_noise``). See docs/estimators.md.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..pipeline._smear_centre import smear_centre_x
from ..pipeline._numeric import percentile
from ._marker_ink import coverage_noise, dot_coverage, find_dot
from ._smear_fit import StretchedMarginal, fit_smear, u_influence
from .base import Estimator

__all__ = ["BlurLength", "linear_table"]

_TONE_CURVES = ("srgb", "gamma", "linear")
_TIME_SCALES = ("exposure", "flicker")
#: Shortest smear (px) on which the flicker candidates are told apart: its pattern period is then
#: at most 6 px, well inside the fitted band; shorter smears take the first candidate.
_SELECT_MIN_PX = 10.0
#: Weakest flicker (fitted depth) at which the candidates are told apart: below it the patterns
#: differ by less than the fit's residue from the rest of the frame, and picking by the objective
#: flips between them (0.5 px at 70 px on a frame with 2 % flicker and the card's edges added).
_SELECT_MIN_DEPTH = 0.05
#: Fitted flicker depth from which the periods per exposure are read off the smear's ramps
#: rather than taken from ``flicker_hz × exposure_s``: the ramps of the dot's middle rows show
#: the light's pattern plainly there (the period within 0.06-0.08 RMS on the outside renderer's
#: 50-90 % frames, 0.24 below 20 %, where the candidates' product is the better guess).
_READ_CYCLES_DEPTH = 0.25
#: Half-heights of the band of the dot's middle rows whose ramps are fitted, as fractions of the
#: dot's height, tried in turn until one fits (0.1 alone before revision 6; 0.15 with the rows
#: unsheared: length RMS 0.89 -> 0.84 px on the outside renderer's harsh design frames; 0.25 is
#: worse, 1.26, as the chords shorten). The thinner band takes the frames whose wide band does
#: not fit (a 1/66 s harsh frame of the project's simulator at 0.4 m/s: +1.75 px without it).
_RAMP_BANDS = (0.15, 0.1)
#: Weight of the ramps' length against the Fourier fit's (at the periods the ramps read) where the
#: ramps are read. Design frames, RMS over the frames read: outside renderer harsh seed 1 0.84 /
#: 0.86 / 1.27 px (ramps alone / this / Fourier alone), seed 7 0.70 / 0.67 / 0.92; the project's
#: varied simulator seed 7 0.73 / 0.70 / 0.65. Their errors correlate (r = 0.65), so the mean of
#: the two gains little; the ramps' length is the better one where the paper's texture, a soft
#: lens and noise blur the Fourier fit's low frequencies.
_RAMP_WEIGHT = 0.75
#: Largest grid step (periods per exposure) of the flicker's periods fitted within the plausible
#: exposures where the ramps' reading lies beyond them (1.33-2.4 for 100 and 120 Hz at 1/60 s and
#: exposure_tolerance 0.2: 12 fits). The fit's objective is smooth and single-troughed at that
#: scale (its length moves by ~0.6 px per 0.1 period at 25 px); a parabola through the best three
#: points refines it.
_CYCLES_STEP = 0.1
#: Standard deviations of the fitted L² (the frame's own, measured) within which it is not told
#: from 0: the usual two (a resting dot read as moving in ~2 % of frames, if its noise is Gaussian).
_DETECTION_Z = 2.0


def linear_table(tone_curve: str = "srgb", gamma: float = 2.2) -> np.ndarray:
    """256-entry table from 8-bit code values to linear light (0..1)."""
    v = np.arange(256) / 255.0
    if tone_curve == "srgb":
        lin = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
    elif tone_curve == "gamma":
        lin = v ** gamma
    else:
        lin = v
    return lin.astype(np.float64)


class BlurLength(Estimator):
    """Physical smear length of the marker along the motion (px).

    Parameters
    ----------
    options : PipelineOptions, optional
        Only the crop settings are used (same crop as the MAQ pipeline).
    tone_curve : {"srgb", "gamma", "linear"}
        The camera's transfer curve, inverted before measuring.
    gamma : float
        Exponent of the "gamma" curve.
    margin_px : int
        Paper kept around the marker's dark core in the measuring window (it
        holds the lens blur's and the smear's tails).
    max_frequency : float
        Highest spatial frequency used in the fit (cycles/px); above it the
        marker's spectrum is below the noise.
    max_residual : float
        Largest relative fit residual accepted; above it the smear is not a
        round marker moving along the rows (wrong direction, two markers, a
        non-round target) and the image is not measurable.
    max_negative_px : float
        At rest, noise scatters the signed length a little below 0 (reported
        as 0); a signed length below ``-max_negative_px`` means the marker is
        wider across the rows than along them (motion along the columns, an
        oval target): not measurable.
    flicker_hz : float or sequence of float
        Flicker frequency of the room light (Hz): twice the mains frequency
        for mains lamps (100 Hz on 50 Hz mains, 120 Hz on 60 Hz); 0 for steady
        light (the pure box kernel). Several candidates: smears of at least
        10 px are fitted with each and the lowest objective wins (shorter
        ones take the first; they cannot tell, and it matters little there).
        Default (100, 120): either mains. The lab's one frequency is best.
    exposure_s : float
        The camera's exposure time (s); default 1/60 s, the paper's. Only the
        product ``flicker_hz × exposure_s`` (flicker periods per exposure) is
        used: a wrong product fits the wrong pattern (120 Hz light read with
        ``flicker_hz=100`` alone errs 0.7 px at 70 px, more than the pure
        box's 0.3 px), so set it to the lab's.
    flicker_prior : float
        Prior width of the flicker weights a and b (the light's modulation
        depth as the exposure saw it); 0.1 = 10 %. It holds them near 0 where
        the smear is too short to show the pattern; long smears are fitted
        freely (30 % flicker is read as 27-30 % at 70 px).
    stretch_prior : float
        Prior width of the dot's stretch s - 1 (its width along the motion over its height,
        minus 1; 1 % ellipticity or an 8° tilt make |s - 1| <= 0.02); 0.05 holds it in frames
        too noisy to read it. 0 assumes a round dot (revision 2's fit: then 1 % ellipticity
        along the motion costs ~1.5 px).
    exposure_tolerance : float or None
        Where strong flicker's periods per exposure are read off the smear, the reading is
        limited to an exposure within ``exposure_s × (1 ± exposure_tolerance)`` for one of the
        ``flicker_hz`` candidates; default 0.2 (a phone's "1/60 s" is 1/66-1/55 s). Beyond it
        (a misfit of the ramps) the periods are the Fourier fit's own within that range
        (revisions 5-6 clamped the reading to its nearest end). None: any reading is used as it
        is (revision 4).
    time_scale : {"exposure", "flicker"}
        What times the smear. "exposure" (default): the camera's own exposure; the value is the
        smear's length, and a camera whose exposure varies from frame to frame (a phone's "1/60 s"
        is 1/66-1/55 s) spreads it by as much at one speed. "flicker": where the light flickers
        strongly enough for its periods to be read off the smear's ramps, the lamp is the clock:
        the value is the length the smear would have over exactly ``exposure_s``,
        ``length × flicker_hz × exposure_s / periods read`` (its period in px times
        ``flicker_hz × exposure_s``), whatever the camera exposed for; ``blur_length_px`` in the
        details keeps the length itself. Elsewhere (steady or weak flicker, short smears, a
        reading outside ``exposure_tolerance``) it is the length. Needs the lab's one flicker
        frequency (``flicker_hz=100`` on 50 Hz mains, 120 on 60 Hz): between 100 and 120 Hz the
        period cannot tell the mains from the exposure.
    """

    name = "blur-length"
    unit = "px"
    increases_with_blur = True
    summary = "physical smear length along the motion from the marker's row/column marginals (px)"
    revision = 8
    revision_note = ("revision 8 reads 0 where the fitted L² lies within 2 standard deviations of 0 (the frame's own "
                     "noise carried through the flat field and the fit; details give the detection limit); "
                     "revision 7 reads no slant between the paper bands without an edge in them and takes only "
                     "the light's smooth course from bands of paper alone, and where the ramps misread the flicker's "
                     "periods fits them within the plausible exposures instead of clamping them; revision 6 takes strong flicker's length from the ramps of the dot's middle rows (unsheared), "
                     "and the flat field follows the card's slanted edges; revision 5 limits that reading to exposures within exposure_tolerance of exposure_s; "
                     "revision 4 reads strong flicker's periods per exposure off the smear's ramps (the "
                     "camera's own exposure, either mains); revision 3 found the dot alone (the card's edges "
                     "and shadow divide out) and fitted the "
                     "dot's stretch (an elliptic print, a tilted card)")

    def __init__(self, options=None, *, tone_curve: str = "srgb", gamma: float = 2.2, margin_px: int = 16,
                 max_frequency: float = 0.3, max_residual: float = 0.08, max_negative_px: float = 4.0,
                 flicker_hz=(100.0, 120.0), exposure_s: float = 1.0 / 60.0, flicker_prior: float = 0.1,
                 stretch_prior: float = 0.05, exposure_tolerance: float | None = 0.2,
                 time_scale: str = "exposure"):
        super().__init__(options)
        candidates = tuple(flicker_hz) if isinstance(flicker_hz, (list, tuple)) else (flicker_hz,)
        for name, value in ([("flicker_hz", f) for f in candidates]
                            + [("exposure_s", exposure_s), ("flicker_prior", flicker_prior),
                               ("stretch_prior", stretch_prior)]):
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")
        if not candidates:
            raise ValueError("flicker_hz needs at least one frequency (0 for steady light)")
        if len(candidates) > 1 and 0 in candidates:
            raise ValueError("flicker_hz: 0 (steady light) cannot be one of several candidates; steady light "
                             "is any flicker kernel with a = b = 0")
        if candidates[0] > 0 and not (exposure_s > 0 and flicker_prior > 0):
            raise ValueError("a flicker model (flicker_hz > 0) needs exposure_s > 0 and flicker_prior > 0; "
                             "set flicker_hz=0 for steady light")
        if exposure_tolerance is not None and (
                isinstance(exposure_tolerance, bool) or not isinstance(exposure_tolerance, (int, float))
                or not (0 <= exposure_tolerance < 1)):
            raise ValueError(f"exposure_tolerance must be a number in [0, 1) or none, got {exposure_tolerance!r}")
        if time_scale not in _TIME_SCALES:
            raise ValueError(f"time_scale must be one of {_TIME_SCALES}, got {time_scale!r}")
        if time_scale == "flicker" and (len(candidates) != 1 or not candidates[0] > 0):
            raise ValueError("time_scale='flicker' needs the lab's one flicker frequency (flicker_hz=100 on 50 Hz "
                             "mains, 120 on 60 Hz): the smear's period cannot tell 100 Hz light at a long exposure "
                             f"from 120 Hz at a short one (got flicker_hz={flicker_hz!r})")
        if tone_curve not in _TONE_CURVES:
            raise ValueError(f"tone_curve must be one of {_TONE_CURVES}, got {tone_curve!r}")
        if not (0 < max_frequency <= 0.5):
            raise ValueError(f"max_frequency must be in (0, 0.5] cycles/px, got {max_frequency!r}")
        if int(margin_px) < 2:
            raise ValueError(f"margin_px must be >= 2, got {margin_px!r}")
        self.tone_curve, self.gamma = tone_curve, float(gamma)
        self.margin_px, self.max_frequency, self.max_residual = int(margin_px), float(max_frequency), float(max_residual)
        self.max_negative_px = float(max_negative_px)
        self.flicker_hz = tuple(float(f) for f in candidates)
        self.exposure_s, self.flicker_prior = float(exposure_s), float(flicker_prior)
        self.stretch_prior = float(stretch_prior)
        self.exposure_tolerance = None if exposure_tolerance is None else float(exposure_tolerance)
        self.time_scale = time_scale
        # float32: the whole crop is looked up, and half the memory traffic is a tenth of the cost.
        self._table = linear_table(tone_curve, self.gamma).astype(np.float32)

    def params(self) -> dict:
        return {"tone_curve": self.tone_curve, "gamma": self.gamma, "margin_px": self.margin_px,
                "max_frequency": self.max_frequency, "max_residual": self.max_residual,
                "max_negative_px": self.max_negative_px,
                "flicker_hz": self.flicker_hz[0] if len(self.flicker_hz) == 1 else list(self.flicker_hz),
                "exposure_s": self.exposure_s, "flicker_prior": self.flicker_prior,
                "stretch_prior": self.stretch_prior, "exposure_tolerance": self.exposure_tolerance,
                "time_scale": self.time_scale}

    def _plausible_spans(self) -> list:
        """The periods per exposure of the plausible exposures (``exposure_tolerance``) of every
        candidate, overlapping ranges merged: ``[[lo, hi], ...]`` in order (None: no limit)."""
        if self.exposure_tolerance is None:
            return [[-math.inf, math.inf]]
        lo, hi = self.exposure_s * (1 - self.exposure_tolerance), self.exposure_s * (1 + self.exposure_tolerance)
        spans = []
        for a, b in sorted((f * lo, f * hi) for f in self.flicker_hz):
            if spans and a <= spans[-1][1]:
                spans[-1][1] = max(spans[-1][1], b)
            else:
                spans.append([a, b])
        return spans

    def _fit_plausible_cycles(self, ku, Hu, Vu, fit, ridge: float, stretch_ridge: float):
        """``(fit, periods)``: the Fourier fit whose flicker periods per exposure minimise its objective
        over the plausible exposures of every candidate (``exposure_tolerance``).

        A grid of steps of at most ``_CYCLES_STEP`` periods, then the vertex of the parabola through
        the best point and its neighbours (the objective is smooth in the periods at that scale).
        """
        grid = np.concatenate([np.linspace(lo, hi, max(2, int(math.ceil((hi - lo) / _CYCLES_STEP)) + 1))
                               for lo, hi in self._plausible_spans()])

        def at(n):
            return fit_smear(ku, Hu, Vu, fit[0], fit[1], cycles=float(n), ridge=ridge, stretch=fit[5],
                             stretch_ridge=stretch_ridge)

        fits = [at(n) for n in grid]
        obj = np.array([f[4] for f in fits])
        i = int(np.argmin(obj))
        best, n_best = fits[i], float(grid[i])
        if 0 < i < grid.size - 1:
            (x0, x1, x2), (y0, y1, y2) = grid[i - 1:i + 2], obj[i - 1:i + 2]
            den = (x0 - x1) * (x0 - x2) * (x1 - x2)
            a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
            b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
            if a > 0:
                n_vertex = float(np.clip(-b / (2 * a), x0, x2))
                vertex = at(n_vertex)
                if vertex[4] < best[4]:
                    best, n_best = vertex, n_vertex
        return best, n_best

    @property
    def flicker_cycles(self) -> tuple:
        """Periods of the light's flicker in one exposure, n = flicker_hz × exposure_s, per candidate
        (0: steady light)."""
        return tuple(f * self.exposure_s for f in self.flicker_hz)

    # -- stages ---------------------------------------------------------------------------------------
    def _linear(self, grey: np.ndarray) -> np.ndarray:
        if grey.dtype == np.uint8:
            # OpenCV's table lookup (the table's float32 out): the same values as indexing the
            # table, at a tenth of the time on a 400 × 400 crop.
            return cv2.LUT(np.ascontiguousarray(grey), self._table)
        v = np.clip(grey, 0, 255) / 255.0
        if self.tone_curve == "srgb":
            return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
        return v ** self.gamma if self.tone_curve == "gamma" else v

    def _measure(self, grey: np.ndarray):
        lin = self._linear(grey)
        core, reason = find_dot(lin, self.margin_px)
        if reason is not None:
            return self.fail(reason)
        info = {}
        c, win, reason = dot_coverage(lin, core, self.margin_px, info=info)
        if reason is not None:
            return self.fail(reason)
        return self._from_coverage(c, win, core, info)

    def _from_coverage(self, c: np.ndarray, win, core, info=None):
        """The length from the dot's ink coverage ``c`` over ``win`` (``dot_coverage``)."""
        y0, y1, x0, x1 = win
        contrast = percentile(c, 99.5)
        if contrast < 0.2:
            return self.fail(f"the marker's contrast is too low ({contrast:.0%} of the paper's level)")
        nr, nc = c.shape
        mass = c.sum(axis=1)
        xs = np.arange(nc, dtype=float)
        yy = np.arange(nr, dtype=float)
        # Rolling-shutter shear: row centroids drift linearly with the row (rows of strong ink only).
        strong = mass > 0.6 * mass.max()
        shear = 0.0
        if strong.sum() >= 5:
            cx = (c[strong] * xs).sum(axis=1) / mass[strong]
            ys_ = yy[strong] - yy[strong].mean()
            shear = float((ys_ * (cx - cx.mean())).sum() / (ys_ * ys_).sum())
        n = 1 << int(math.ceil(math.log2(2 * max(nr, nc) + 8)))
        spec = np.fft.rfft(c, n=n, axis=1)
        k = np.arange(spec.shape[1]) / n
        use = (k > 0) & (k <= self.max_frequency)
        ku = k[use]
        y_mid = float((mass * yy).sum() / mass.sum())
        # Shift row y by -shear*(y - y_mid): a phase ramp per row, exact for band-limited rows.
        Hu = spec[:, use]
        if shear != 0.0:
            Hu = Hu * _phase_ramp((2.0 * math.pi * shear) * (yy - y_mid), ku)
        Hu = Hu.sum(axis=0)
        v_real = c.sum(axis=1)
        # Start: offset from the centroids, L² from the second moments (var H - var V = L²/12,
        # the shear's share removed by the conditional variance of x given y).
        mx, vx = _moments(c.sum(axis=0))
        my, vy = _moments(v_real)
        vx -= shear * shear * vy
        u = float(np.clip(12.0 * (vx - vy), -25.0, float(nc * nc)))
        if self.stretch_prior > 0:
            # V about its centroid, stretched: H's offset is then H's own position.
            Vu, d = StretchedMarginal(v_real, ku), mx
        else:
            Vu, d = np.fft.rfft(v_real, n=n)[use], mx - my
        cycles, *others = self.flicker_cycles
        # The priors' weights: the noise per stacked residual (real or imaginary part of one
        # bin), half the pixel variance of the paper rows above and below the smear times the
        # window's pixel count, over the prior's variance. JPEG correlates the noise (2-3x more
        # per bin at quality 75), which loosens the priors as much; refitting with the noise
        # read from the fit's own residual was tried and changed no sweep's RMSE.
        edge = max(self.margin_px // 2, 2)
        sigma = float(np.concatenate([c[:edge], c[-edge:]]).std())
        noise_var = 0.5 * nr * nc * sigma * sigma
        ridge = noise_var / self.flicker_prior ** 2 if cycles > 0 else 0.0
        stretch_ridge = noise_var / self.stretch_prior ** 2 if self.stretch_prior > 0 else 0.0
        fit = fit_smear(ku, Hu, Vu, u, d, cycles=cycles, ridge=ridge, stretch_ridge=stretch_ridge)
        hz, fit_cycles = self.flicker_hz[0], cycles
        if others and fit[0] >= _SELECT_MIN_PX ** 2 and math.hypot(*fit[2]) >= _SELECT_MIN_DEPTH:
            for f, n_alt in zip(self.flicker_hz[1:], others):
                alt = fit_smear(ku, Hu, Vu, fit[0], fit[1], cycles=n_alt, ridge=ridge, stretch=fit[5],
                                stretch_ridge=stretch_ridge)
                if alt[4] < fit[4]:
                    fit, hz, fit_cycles = alt, f, n_alt
        read_cycles = unbounded = ramp_reading = ramp_length = None
        if cycles > 0 and fit[0] >= _SELECT_MIN_PX ** 2 and math.hypot(*fit[2]) >= _READ_CYCLES_DEPTH:
            # Strong flicker: the smear's ramps in the dot's middle rows show the light's pattern
            # and the smear's ends plainly, and their fit gives both the periods per exposure and
            # the length. The length is taken from there (revision 6): the Fourier fit's length
            # follows the periods it is given (a product 5 % off moves it by ~3 px at 70 px), the
            # ramps' reading of them scatters by 3.5-4 % (the exposure's own scatter on a phone),
            # and the ramps' length by 0.84 px RMS where the Fourier fit's erred 1.27 px (outside
            # renderer, harsh design frames). Where the reading lies beyond exposure_tolerance (a
            # misfit of the ramps), the Fourier fit stands, at periods of its own within it.
            # One start, the candidate the Fourier fit chose (not one per candidate): half the
            # ramp fit's cost; on the design sets the same RMS (harsh seed 1 1.424 -> 1.420 px).
            ramp = _ramp_fit(c, y_mid, (core[0] - y0, core[1] - y0), (hz * self.exposure_s,), shear=shear)
            reading, ramp_length = (None, None) if ramp is None else ramp
            ramp_reading = reading
            if reading is not None and any(lo <= reading <= hi for lo, hi in self._plausible_spans()):
                # flicker_hz: the candidate (the mains) whose product the reading is nearest.
                hz = min(self.flicker_hz, key=lambda f: abs(f * self.exposure_s - reading))
                read_cycles, reading = reading, None
                fit = fit_smear(ku, Hu, Vu, fit[0], fit[1], cycles=read_cycles, ridge=ridge, stretch=fit[5],
                                stretch_ridge=stretch_ridge)
                fit_cycles = read_cycles
            if reading is not None:
                # A reading beyond every plausible exposure is a misfit of the ramps (noise on a short
                # smear): the periods are then the Fourier fit's own, within the plausible exposures
                # (revision 7). Revisions 5-6 clamped them to the range's nearest end and fitted the
                # length there; but the kernel's length follows the periods it is given: on the
                # project's harsh simulator frames at 1/66 s, 100 Hz (1.52 periods; 48 frames at
                # 0.3-0.6 m/s with the reading forced to a misfit, 1.18) the clamp's 1.33 erred
                # 1.79 px RMS, the periods fitted within 1/75-1/50 s 0.84 px (fitted 1.33-1.60). The
                # candidates' own products erred +0.8 to +1.9 px (revision 5's frames).
                unbounded, ramp_length = reading, None
                fit, read_cycles = self._fit_plausible_cycles(ku, Hu, Vu, fit, ridge, stretch_ridge)
                hz, fit_cycles = read_cycles / self.exposure_s, read_cycles
        sigma_u = math.nan
        if info:
            influence = u_influence(ku, Hu, Vu, fit, c.shape, cycles=fit_cycles, ridge=ridge,
                                    stretch_ridge=stretch_ridge, n_fft=n)
            sigma_u = coverage_noise(influence, c, info["noise"], info)
        u, d, (fa, fb), resid, _, stretch = fit
        signed = math.copysign(math.sqrt(abs(u)), u)
        details = {"signed_length_px": signed, "shear_px_per_row": shear, "offset_px": d, "fit_residual": resid,
                   "marker_stretch": stretch, "l2_px2": u, "l2_sigma_px2": sigma_u,
                   "window_px": [int(x0), int(y0), int(x1 - x0), int(y1 - y0)], "contrast": contrast}
        if ramp_length is not None:
            details.update(length_from="ramps", ramp_length_px=float(ramp_length), fourier_length_px=signed)
        if cycles > 0:
            details.update(flicker_hz=hz, flicker_weights=[float(fa), float(fb)],
                           flicker_depth=float(math.hypot(fa, fb)),
                           flicker_cycles=float(read_cycles if read_cycles is not None else hz * self.exposure_s),
                           flicker_cycles_read=read_cycles is not None)
            if unbounded is not None:
                details["flicker_cycles_unbounded"] = float(unbounded)
            if ramp_reading is not None:
                details["flicker_cycles_ramp"] = float(ramp_reading)
        if not math.isfinite(resid) or resid > self.max_residual:
            return self.fail(f"the smear is not a round marker moving along the rows "
                             f"(fit residual {resid:.0%} > {self.max_residual:.0%})", **details)
        if signed < -self.max_negative_px:
            return self.fail(f"the marker is {-signed:.1f} px wider across the rows than along them: it is not "
                             f"moving along the rows, or it is not round", **details)
        if signed > nc:
            return self.fail(f"fitted smear {signed:.1f} px is longer than its window ({nc} px)", **details)
        if ramp_length is not None:
            ramp_length = _RAMP_WEIGHT * ramp_length + (1.0 - _RAMP_WEIGHT) * signed
        # A length is >= 0: the best length under that constraint is 0 where the fit's L² is below 0.
        length = max(signed if ramp_length is None else ramp_length, 0.0)
        if math.isfinite(sigma_u) and sigma_u > 0:
            # The detection limit (revision 8): where the fitted L² lies within _DETECTION_Z of its own
            # standard deviation of 0, the frame cannot tell the smear from a resting dot, and the
            # value is 0, not the square root of that noise (revision 7's sqrt(max(L², 0)) gave 1-3 px
            # at rest on the outside renderer). The deviation is the frame's own noise carried through
            # the flat field and the fit (_marker_ink.coverage_noise).
            limit = math.sqrt(_DETECTION_Z * sigma_u)
            below = u < _DETECTION_Z * sigma_u
            details.update(detection_limit_px=limit, below_detection_limit=bool(below))
            if below:
                length = 0.0
            elif length > 0:
                details["length_sigma_px"] = sigma_u / (2.0 * length)
        if self.time_scale == "flicker":
            details.update(blur_length_px=length, time_scale_used="exposure")
            if ramp_length is not None:
                # The ramps' period (length / periods read) is v / flicker_hz: the camera's exposure
                # drops out.
                length *= self.flicker_hz[0] * self.exposure_s / read_cycles
                details.update(time_scale_used="flicker", exposure_s_read=read_cycles / self.flicker_hz[0])
        return self.result(length, **details)


def _ramp_fit(c: np.ndarray, y_mid: float, core_rows, starts, shear: float = 0.0):
    """``(periods per exposure, length px)`` read off the ramps of the dot's middle rows
    (``pipeline._smear_centre``), or None where they cannot be read (steady or symmetric light).

    The rows are unsheared first (``shear`` px per row, the rolling shutter's), so that their
    mean has the ramps of one row: a band of 15 % of the dot's height each side of its middle (10 %
    where that does not fit), as wide as the chord's curvature allows (it shortens by 1.1 % of the
    radius at the 15 % band's edge).
    """
    for band_frac in _RAMP_BANDS:
        fit = _band_fit(c, y_mid, core_rows, starts, shear, band_frac)
        if fit is not None:
            return fit
    return None


def _band_fit(c, y_mid, core_rows, starts, shear, band_frac):
    height = core_rows[1] - core_rows[0] + 1
    band = max(2, int(round(height * band_frac)))
    r = int(round(y_mid))
    lo = max(0, r - band)
    rows = c[lo:r + band + 1]
    if rows.shape[0] < 3:
        return None
    offsets = np.arange(lo, lo + rows.shape[0]) - y_mid
    if shear != 0.0:
        n = 1 << int(math.ceil(math.log2(2 * c.shape[1])))
        spec = np.fft.rfft(rows, n=n, axis=1)
        k = np.arange(spec.shape[1]) / n
        rows = np.fft.irfft(spec * np.exp((2j * math.pi * shear) * np.outer(offsets, k)), n=n, axis=1)[:, :c.shape[1]]
    profile = 1.0 - rows.mean(axis=0)
    inside = np.flatnonzero(profile < 0.5)
    if inside.size == 0:
        return None
    fit = smear_centre_x(profile, 0.5 * (inside[0] + inside[-1]), blur=True, starts=starts, only_uneven=False)
    return None if fit is None else (float(fit[1]["cycles"]), float(fit[1]["length"]))


#: Frequencies per fine block of :func:`_phase_ramp`.
_RAMP_BLOCK = 16


def _phase_ramp(a: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``exp(i·a_y·k_j)`` for every row ``y`` and equally spaced frequencies ``k`` (the window's
    rows × the fitted bins, ~25 000 of them).

    As the product of a coarse ramp (steps of ``_RAMP_BLOCK`` bins) and a fine one (within a
    block): a sixth of the exponentials, the same values to a few units in the last place (with
    the grid's 1/2^m steps the frequencies themselves are exact)."""
    m = k.size
    if m == 0:
        return np.ones((a.size, 0), dtype=complex)
    dk = float(k[1] - k[0]) if m > 1 else 0.0
    blocks = -(-m // _RAMP_BLOCK)
    fine = np.exp(1j * np.outer(a, k[0] + dk * np.arange(_RAMP_BLOCK)))
    coarse = np.exp(1j * np.outer(a, (dk * _RAMP_BLOCK) * np.arange(blocks)))
    return (coarse[:, :, None] * fine[:, None, :]).reshape(a.size, -1)[:, :m]


def _moments(profile: np.ndarray) -> tuple[float, float]:
    x = np.arange(profile.size, dtype=float)
    w = profile.sum()
    mean = float((profile * x).sum() / w)
    return mean, float((profile * (x - mean) ** 2).sum() / w)
