"""Private rasterisation helpers of the rig renderer (exact area/time integrals, caches).

The moving marker is integrated analytically. For one horizontal sub-row of the
image, the dot covers a chord ``[c - h, c + h]``; while the shutter is open its
centre ``c`` sweeps ``[x_lo, x_hi]`` at constant speed. The fraction of a pixel
``[j - 1/2, j + 1/2]`` covered by ink, averaged over the sweep, is the
convolution of three boxes (pixel, chord, sweep) evaluated at the pixel, which
has the closed form used by :func:`moving_chord_coverage`. The vertical extent
of a pixel is handled by averaging ``subrows`` sub-rows, and the arc's tiny
curvature by splitting the exposure into straight pieces.
"""

from __future__ import annotations

import functools
import math
import threading

import cv2
import numpy as np

from .scene import SceneConfig

# Sweeps shorter than this (px) are treated as a static chord; the moving
# formula divides by the sweep length and would lose precision.
_STATIC_SWEEP_PX = 1e-6


def _pixel_ramp2(u: np.ndarray) -> np.ndarray:
    """max(u, 0)^2 - max(u - 1, 0)^2: the pixel-box term of the three-box convolution."""
    # Piecewise: 0 (u <= 0), u^2 (0 < u < 1), 2u - 1 (u >= 1).
    a = np.clip(u, 0.0, 1.0)
    return a * (2.0 * np.maximum(u, 0.0) - a)


def moving_chord_coverage(cols: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray,
                          half_width: np.ndarray) -> np.ndarray:
    """Time-averaged covered fraction of pixels by a chord sweeping horizontally.

    Parameters
    ----------
    cols : ndarray, shape (J,)
        Pixel-centre x coordinates (px); pixel ``j`` spans ``[j - 0.5, j + 0.5]``.
    x_lo, x_hi : ndarray
        Chord centre at the two ends of the sweep (px), ``x_lo <= x_hi``;
        any shape broadcastable against ``cols`` (typically ``(..., 1)``).
    half_width : ndarray
        Chord half-width ``h >= 0`` (px), broadcastable like ``x_lo``.

    Returns
    -------
    ndarray
        Covered fraction in [0, 1], broadcast shape of the inputs.
    """
    h = np.asarray(half_width, dtype=np.float64)
    x_lo = np.asarray(x_lo, dtype=np.float64)
    x_hi = np.asarray(x_hi, dtype=np.float64)
    ell = x_hi - x_lo
    two_h = 2.0 * h
    d = x_hi + h - cols + 0.5
    moving = ell >= _STATIC_SWEEP_PX
    cov_moving = cov_static = None
    if np.any(moving):
        safe_ell = np.where(moving, ell, 1.0)
        cov_moving = (_pixel_ramp2(d) - _pixel_ramp2(d - two_h) - _pixel_ramp2(d - ell)
                      + _pixel_ramp2(d - two_h - ell)) / (2.0 * safe_ell)
        if np.all(moving):
            return cov_moving
    # Static chord centred on the sweep: plain overlap of two intervals.
    d_static = d - 0.5 * ell
    cov_static = np.clip(d_static, 0.0, 1.0) - np.clip(d_static - two_h, 0.0, 1.0)
    if cov_moving is None:
        return cov_static
    return np.where(moving, cov_moving, cov_static)


def arc_pieces_needed(scene: SceneConfig, blur_px: float) -> int:
    """Straight pieces needed so the polyline stays within ``arc_tolerance_px`` of the arc.

    A chord of length ``L`` on a circle of radius ``R`` departs from the arc by
    the sagitta ``L^2 / (8 R)``; splitting it into ``n`` pieces divides that by
    ``n^2``. Capped at ``scene.arc_segments``.
    """
    sagitta = blur_px * blur_px / (8.0 * scene.rod_radius_px)
    n = int(math.ceil(math.sqrt(sagitta / scene.arc_tolerance_px))) if sagitta > 0 else 1
    return max(1, min(n, scene.arc_segments))


def exposure_pieces(scene: SceneConfig, n_flat: int | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the shutter's time profile into pieces of constant motion.

    ``n_flat`` pieces (default ``scene.arc_segments``) cover the fully open
    part of the shutter.

    Returns
    -------
    t0, t1, weight : ndarray
        Start and end time of each piece (s, relative to mid-exposure) and the
        fraction of the exposure collected in it (weights sum to 1). A box
        shutter gives ``n_flat`` equal pieces; a trapezoidal one adds four
        pieces per ramp, each weighted by the ramp's integral over it.
    """
    T = scene.exposure_s
    tau = scene.shutter_ramp_s
    n = scene.arc_segments if n_flat is None else int(n_flat)
    flat_half = 0.5 * (T - tau)
    edges = np.linspace(-flat_half, flat_half, n + 1)
    t0 = list(edges[:-1])
    t1 = list(edges[1:])
    w = [(b - a) / T for a, b in zip(t0, t1)]
    if tau > 0:
        n_ramp = 4
        # Rising ramp from -(T+tau)/2 to -(T-tau)/2, falling ramp mirrored.
        start = -0.5 * (T + tau)
        ramp_edges = np.linspace(start, start + tau, n_ramp + 1)
        for a, b in zip(ramp_edges[:-1], ramp_edges[1:]):
            weight = ((b - start) ** 2 - (a - start) ** 2) / (2.0 * tau * T)
            t0 += [a, -b]
            t1 += [b, -a]
            w += [weight, weight]
    t0 = np.asarray(t0)
    t1 = np.asarray(t1)
    w = np.asarray(w)
    return t0, t1, w / w.sum()


def disc_occupancy(rows: np.ndarray, cols: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray,
                   y_c: np.ndarray, weight: np.ndarray, radius_px: float, subrows: int,
                   row_effects=None) -> np.ndarray:
    """Exposure-averaged ink fraction of pixels for a disc sweeping along pieces.

    Parameters
    ----------
    rows, cols : ndarray of int
        Pixel rows and columns of the patch.
    x_lo, x_hi, y_c, weight : ndarray, shape (K,)
        Per exposure piece: the disc centre's x range (px, ``x_lo <= x_hi``),
        its mean y (px) and the piece's share of the exposure.
    radius_px : float
        Disc radius (px).
    subrows : int
        Sub-rows per pixel row (vertical supersampling).
    row_effects : callable, optional
        ``row_effects(sub_y) -> (shift, weights)``: per sub-row x shift of the
        disc (px, rolling shutter) and per (piece, sub-row) exposure weights of
        shape (K, len(sub_y)) (flicker); None for a global shutter in steady light.

    Returns
    -------
    ndarray, shape (len(rows), len(cols))
        Covered fraction in [0, 1].
    """
    offsets = (np.arange(subrows) + 0.5) / subrows - 0.5
    sub_y = (rows[:, None] + offsets[None, :]).reshape(-1)              # (R*S,)
    acc = np.zeros((sub_y.size, cols.size), dtype=np.float64)
    shift = row_w = None
    if row_effects is not None:
        shift, row_w = row_effects(sub_y)
    for i, (lo, hi, yc, w) in enumerate(zip(x_lo, x_hi, y_c, weight)):
        dy = sub_y - yc
        h = np.sqrt(np.maximum(radius_px * radius_px - dy * dy, 0.0))
        k = np.nonzero(h > 0)[0]
        if k.size == 0:
            continue
        k0, k1 = k[0], k[-1] + 1
        if shift is None:
            lo_k, hi_k, s_lo, s_hi, w_k = lo, hi, lo, hi, w
        else:
            lo_k, hi_k = lo + shift[k0:k1, None], hi + shift[k0:k1, None]
            s_lo, s_hi = lo + shift[k0:k1].min(), hi + shift[k0:k1].max()
            w_k = row_w[i, k0:k1, None]
        # Only the columns this piece can reach, and only the sub-rows it crosses.
        j0 = int(np.searchsorted(cols, s_lo - radius_px - 1.0))
        j1 = int(np.searchsorted(cols, s_hi + radius_px + 1.0, side="right"))
        if j1 <= j0:
            continue
        acc[k0:k1, j0:j1] += w_k * moving_chord_coverage(cols[None, j0:j1], lo_k, hi_k, h[k0:k1, None])
    return acc.reshape(len(rows), subrows, len(cols)).mean(axis=1)


def rod_occupancy(rows: np.ndarray, cols: np.ndarray, axle_xy: tuple[float, float],
                  phi_lo: np.ndarray, phi_hi: np.ndarray, weight: np.ndarray, sign: float,
                  half_width_px: float, end_y_px: float, subrows: int) -> np.ndarray:
    """Exposure-averaged rod fraction of pixels for a rod rotating about the axle.

    The rod points from the axle to the dot. In a row at height ``ay - y`` above
    the axle it crosses at ``x = ax + sign * (ay - y) * tan(phi)``, so each row
    sees a chord sweeping a length proportional to its distance from the axle.
    Rows above ``end_y_px`` (between the rod's end and the dot) are empty.
    """
    ax, ay = axle_xy
    offsets = (np.arange(subrows) + 0.5) / subrows - 0.5
    sub_y = (rows[:, None] + offsets[None, :]).reshape(-1)
    lever = np.maximum(ay - sub_y, 0.0)[None, :, None]                  # (1, R*S, 1)
    xa = ax + sign * lever * np.tan(phi_lo)[:, None, None]
    xb = ax + sign * lever * np.tan(phi_hi)[:, None, None]
    lo = np.minimum(xa, xb)
    hi = np.maximum(xa, xb)
    cov = moving_chord_coverage(cols[None, None, :], lo, hi, np.full_like(lo, half_width_px))
    present = (sub_y >= end_y_px) & (sub_y < ay)
    cov = cov * present[None, :, None]
    cov = np.tensordot(weight, cov, axes=(0, 0))
    return cov.reshape(len(rows), subrows, len(cols)).mean(axis=1)


# -- photometry ---------------------------------------------------------------------------------------

_INV_SQRT2 = float(1.0 / np.sqrt(2.0))
_SRGB_KNEE = 0.0031308


@functools.cache
def _half_table() -> np.ndarray:
    """256 equiprobable quantiles of N(0, 1) at unit variance, times 1/sqrt(2).

    Halved variance: the sum of two independent draws has unit variance. Built on
    first use because scipy.special costs ~0.2 s to import, at the start-up of
    every command, most of which never simulate.
    """
    from scipy.special import ndtri

    q = ndtri((np.arange(256) + 0.5) / 256.0)
    q = q / q.std()
    return (q.astype(np.float32) * _INV_SQRT2).astype(np.float32)

_workspace = threading.local()


def _buffers(shape2d: tuple[int, int]) -> dict:
    """Per-thread scratch arrays of one frame size.

    Fresh multi-megabyte arrays cost page faults on every frame (about as much
    as the arithmetic itself); reusing them keeps a frame at a few tens of ms.
    """
    caches = getattr(_workspace, "caches", None)
    if caches is None:
        caches = _workspace.caches = {}
    cache = caches.get(shape2d)
    if cache is None:
        if len(caches) > 8:
            caches.clear()
        cache = {"shape": shape2d}
        for name in ("a", "b", "z", "tmp", "noisy", "x", "p"):
            cache[name] = np.empty(shape2d, dtype=np.float32)
        cache["dark"] = np.empty(shape2d, dtype=np.uint8)
        caches[shape2d] = cache
    return cache


def _normal_into(rng: np.random.Generator, buf: dict) -> np.ndarray:
    shape2d = buf["shape"]
    n = shape2d[0] * shape2d[1]
    raw = np.frombuffer(rng.bytes(2 * n), dtype=np.uint8).reshape(2, *shape2d)
    table = _half_table()
    cv2.LUT(raw[0], table, dst=buf["a"])
    cv2.LUT(raw[1], table, dst=buf["b"])
    return cv2.add(buf["a"], buf["b"], dst=buf["z"])


def standard_normal_field(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Approximately N(0, 1) i.i.d. float32 samples drawn from ``rng`` (a new array).

    Each sample is ``(T[a] + T[b]) / sqrt(2)`` with ``a``, ``b`` independent
    uniform bytes and ``T`` the 256 equiprobable quantiles of N(0, 1): mean 0
    and variance exactly 1, a distribution indistinguishable from a Gaussian
    at sensor-noise levels (tails end at 3.8 sigma). A table look-up is about
    ten times faster than Gaussian sampling, and a frame needs 4.3 M samples.
    """
    n = int(np.prod(shape))
    raw = np.frombuffer(rng.bytes(2 * n), dtype=np.uint8).reshape(2, 1, n)
    table = _half_table()
    return (cv2.LUT(raw[0], table) + cv2.LUT(raw[1], table)).reshape(shape)


def encode_tone(linear: np.ndarray, scene: SceneConfig) -> np.ndarray:
    """The camera tone curve on linear values in [0, 1] (float, reference implementation)."""
    x = np.clip(linear, 0.0, 1.0)
    if scene.tone_curve == "srgb":
        return np.where(x <= _SRGB_KNEE, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    if scene.tone_curve == "gamma":
        return np.power(x, 1.0 / scene.gamma)
    return x


def _power(x: np.ndarray, exponent: float, dst: np.ndarray) -> np.ndarray:
    # exp(k log x): about twice as fast as cv2.pow and within 1e-7 of it on (0, 1];
    # zeros give a huge negative log and exp() of it is 0, as it should be.
    cv2.log(x, dst=dst)
    cv2.multiply(dst, exponent, dst=dst)
    return cv2.exp(dst, dst=dst)


def _tone_into(noisy: np.ndarray, scene: SceneConfig, buf: dict, out: np.ndarray) -> np.ndarray:
    x = cv2.min(noisy, 1.0, dst=buf["x"])
    cv2.max(x, 0.0, dst=x)
    if scene.tone_curve == "srgb":
        cv2.convertScaleAbs(_power(x, 1 / 2.4, buf["p"]), dst=out,
                            alpha=1.055 * 255.0, beta=-0.055 * 255.0)
        dark = cv2.compare(x, _SRGB_KNEE, cv2.CMP_LE, dst=buf["dark"])
        if cv2.countNonZero(dark):
            m = dark.astype(bool)
            out[m] = np.floor(x[m] * (12.92 * 255.0) + 0.5).astype(np.uint8)
    elif scene.tone_curve == "gamma":
        cv2.convertScaleAbs(_power(x, 1.0 / scene.gamma, buf["p"]), dst=out, alpha=255.0)
    else:
        cv2.convertScaleAbs(x, dst=out, alpha=255.0)
    return out


def apply_tone(linear: np.ndarray, scene: SceneConfig) -> np.ndarray:
    """Tone curve and 8-bit quantisation (round to nearest) of a linear float image.

    Values are clipped to [0, 1] first (sensor saturation). Same result as
    ``round(255 * encode_tone(x))`` up to float32 rounding, computed with
    OpenCV's vectorised kernels since it runs on every pixel of every frame.
    """
    shape = linear.shape
    flat = np.ascontiguousarray(linear, dtype=np.float32).reshape(shape[0], -1)
    buf = {"x": np.empty_like(flat), "p": np.empty_like(flat), "dark": np.empty(flat.shape, np.uint8)}
    out = np.empty(flat.shape, dtype=np.uint8)
    return _tone_into(flat, scene, buf, out).reshape(shape)


_BAND_ROWS = 64


def sensor_frame(scene: SceneConfig, rng: np.random.Generator, patches,
                 row_gain: np.ndarray | None = None) -> np.ndarray:
    """Expose the bare-paper frame with ``patches`` pasted in, add sensor noise, tone-map.

    Parameters
    ----------
    scene : SceneConfig
    rng : numpy.random.Generator
        Source of the noise (two random bytes per sample, drawn band by band
        from the top of the frame).
    patches : list of ((y0, y1, x0, x1), ndarray)
        Noise-free linear (h, w, 3) float32 signal replacing the background
        in each box, in order (later patches cover earlier ones).
    row_gain : ndarray, shape (H,), optional
        Relative light collected by each frame row (exposure level x flicker
        banding), applied to the background and the patches before the noise.
        The background's noise sigma is scaled by sqrt(gain): exact for the
        shot noise; the read noise is under 1 % of the paper's noise variance.

    Returns
    -------
    ndarray, (H, W, 3) uint8
        The camera frame.
    """
    H, W = scene.frame_height_px, scene.frame_width_px
    bg = background(scene)
    lin_all = bg["linear"].reshape(H, -1)
    sig_all = bg["sigma"].reshape(H, -1)
    out = np.empty((H, W * 3), dtype=np.uint8)
    # Row bands keep every intermediate in the CPU cache: the dozen passes over
    # a 17 MB float frame would otherwise be bound by memory bandwidth.
    for r0 in range(0, H, _BAND_ROWS):
        r1 = min(r0 + _BAND_ROWS, H)
        buf = _buffers((r1 - r0, W * 3))
        lin_band, sig_band = lin_all[r0:r1], sig_all[r0:r1]
        gain = None
        if row_gain is not None:
            gain = row_gain[r0:r1, None].astype(np.float32)
            lin_band = lin_band * gain
            sig_band = sig_band * np.sqrt(gain)
        if scene.sensor_noise:
            z = _normal_into(rng, buf)
            noisy = cv2.multiply(sig_band, z, dst=buf["tmp"])
            cv2.add(lin_band, noisy, dst=buf["noisy"])
        else:
            z = buf["z"]
            z.fill(0.0)
            buf["noisy"][...] = lin_band
        noisy3 = buf["noisy"].reshape(r1 - r0, W, 3)
        z3 = z.reshape(r1 - r0, W, 3)
        for (y0, y1, x0, x1), lin in patches:
            a, b = max(y0, r0), min(y1, r1)
            if a < b:
                part = lin[a - y0:b - y0]
                if gain is not None:
                    part = part * gain[a - r0:b - r0, :, None]
                noisy3[a - r0:b - r0, x0:x1] = part + noise_sigma(part, scene) * z3[a - r0:b - r0, x0:x1]
        _tone_into(buf["noisy"], scene, buf, out[r0:r1])
    return out.reshape(H, W, 3)


def noise_sigma(linear: np.ndarray, scene: SceneConfig) -> np.ndarray:
    """Per-pixel noise standard deviation in linear units: shot noise plus read noise.

    The photo-electron count ``N = linear * electrons_at_full_scale`` is
    Poisson; at these counts (hundreds to thousands) it is Gaussian with
    variance ``N``, to which the read noise adds ``read_noise_electrons ** 2``.
    Zero everywhere when ``scene.sensor_noise`` is off.
    """
    if not scene.sensor_noise:
        return np.zeros_like(linear)
    fs = scene.electrons_at_full_scale
    read = scene.read_noise_electrons
    electrons = np.maximum(linear, 0.0) * fs
    return (np.sqrt(electrons + read * read) / fs).astype(linear.dtype)


def channel_gain(scene: SceneConfig) -> np.ndarray:
    """Per-channel radiance scale so the paper at the frame centre reads ``white_level`` (green)."""
    g = np.asarray(scene.channel_gains_rgb, dtype=np.float64)
    return scene.white_level / (scene.paper_reflectance_rgb[1] * g[1]) * g


def illumination(scene: SceneConfig, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Relative irradiance x vignetting at pixel centres (1.0 at the frame centre)."""
    W, H = scene.frame_width_px, scene.frame_height_px
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    tx, ty = scene.illumination_tilt
    yy = ys[:, None].astype(np.float64)
    xx = xs[None, :].astype(np.float64)

    def light(x, y):
        hx, hy = scene.illumination_hotspot_px
        s = scene.illumination_hotspot_radius_px
        lobe = scene.illumination_hotspot * np.exp(-((x - hx) ** 2 + (y - hy) ** 2) / (2 * s * s))
        return (1.0 + tx * (x - cx) / W + ty * (y - cy) / H) * (1.0 + lobe)

    corner2 = cx * cx + cy * cy
    vign = 1.0 - scene.vignetting * ((xx - cx) ** 2 + (yy - cy) ** 2) / corner2
    return light(xx, yy) / light(cx, cy) * vign


@functools.lru_cache(maxsize=4)
def background(scene: SceneConfig) -> dict:
    """Noise-free frame of bare paper and its noise sigma map (cached per scene).

    Returns a dict with ``radiance`` (H, W, 3) float32, the linear signal per
    unit reflectance, ``linear`` (radiance x paper reflectance) and ``sigma``
    (its noise standard deviation). The arrays are shared: never modify them.
    """
    H, W = scene.frame_height_px, scene.frame_width_px
    light = illumination(scene, np.arange(H), np.arange(W))
    radiance = (light[:, :, None] * channel_gain(scene)[None, None, :]).astype(np.float32)
    linear = (radiance * np.asarray(scene.paper_reflectance_rgb, dtype=np.float32)).astype(np.float32)
    sigma = noise_sigma(linear, scene)
    for a in (radiance, linear, sigma):
        a.setflags(write=False)
    return {"radiance": radiance, "linear": linear, "sigma": sigma}


def psf_kernel(scene: SceneConfig, size_px: float | None = None) -> np.ndarray | None:
    """Normalised 2-D PSF kernel, or None when the PSF is off or negligible.

    ``size_px`` overrides the scene's PSF size (Gaussian sigma or disc radius),
    as the per-frame focus error does.
    """
    if scene.psf == "none":
        return None
    if size_px is None:
        size_px = scene.psf_sigma_px if scene.psf == "gaussian" else scene.psf_disc_radius_px
    return _psf_kernel(scene.psf, float(size_px))


@functools.lru_cache(maxsize=64)
def _psf_kernel(kind: str, size: float) -> np.ndarray | None:
    if kind == "gaussian":
        s = size
        if s < 0.05:
            return None
        r = max(1, int(math.ceil(3.5 * s)))
        k1 = cv2.getGaussianKernel(2 * r + 1, s).astype(np.float32)
        return k1 @ k1.T
    rad = size
    if rad < 0.05:
        return None
    # Pillbox with anti-aliased rim: area fraction of each kernel pixel inside the disc (8x8 samples).
    r = int(math.ceil(rad))
    sub = (np.arange(8) + 0.5) / 8 - 0.5
    grid = np.arange(-r, r + 1)
    fine = (grid[:, None] + sub[None, :]).reshape(-1)
    inside = (fine[:, None] ** 2 + fine[None, :] ** 2) <= rad * rad
    k = inside.reshape(2 * r + 1, 8, 2 * r + 1, 8).mean(axis=(1, 3)).astype(np.float32)
    return k / k.sum()


def psf_radius(scene: SceneConfig, size_px: float | None = None) -> int:
    """Half-size of the PSF kernel in px (0 without a PSF)."""
    k = psf_kernel(scene, size_px)
    return 0 if k is None else k.shape[0] // 2


def apply_psf(patch: np.ndarray, scene: SceneConfig, size_px: float | None = None) -> np.ndarray:
    """Convolve a linear (h, w, 3) float32 patch with the lens PSF (edges replicated)."""
    k = psf_kernel(scene, size_px)
    if k is None:
        return patch
    return cv2.filter2D(patch, -1, k, borderType=cv2.BORDER_REPLICATE)
