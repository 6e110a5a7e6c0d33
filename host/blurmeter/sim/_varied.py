"""Private rasterisation of the varied rig (``varied.py``): the moving layer, lens, sensor, ISP.

The card, its dot, the rod and their shadow form one rigid *layer* that turns
about the axle. Its look at the pose of mid-exposure is evaluated analytically
(signed distances, so edges are antialiased) through the tilted card's
homography, as four channels: premultiplied reflectance (1: card, ink and rod are
neutral) and the transmission of the background behind it (1), which carries the shadow. The
exposure is the sum of that texture rotated to the pose of each time piece,
each weighted per row by the light the row collects in the piece (rolling
shutter and flicker), so every effect falls out of one integral:

    image(row) = sum_k w[k, row] * (C_k + T_k * background).

Pieces are at most ``substep_px`` of marker travel long; with bilinear
resampling, a 1 px step sums to a smooth ramp (the shifted hat functions add
up to a linear interpolation), so no ripple is left on the smear.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ._lcd import _BACKLIGHT, _BEZEL_REFLECTANCE, _PCB_M, _PCB_REFLECTANCE, _PIXEL_ON, _WINDOW_M


def coverage(signed_distance_px: np.ndarray) -> np.ndarray:
    """Area fraction of a pixel inside a shape from the signed distance of its centre (px, < 0 inside)."""
    return np.clip(0.5 - signed_distance_px, 0.0, 1.0)


def rounded_rect_sd(u: np.ndarray, v: np.ndarray, half_w: float, half_h: float, radius: float) -> np.ndarray:
    """Signed distance to a rounded rectangle centred at the origin (units of the inputs)."""
    qx = np.abs(u) - (half_w - radius)
    qy = np.abs(v) - (half_h - radius)
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    inside = np.minimum(np.maximum(qx, qy), 0.0)
    return outside + inside - radius


def tilt_rotation(tilt_rad: float, axis_rad: float) -> np.ndarray:
    """Rotation (Rodrigues) by ``tilt_rad`` about the in-plane axis at ``axis_rad`` from the image x axis."""
    k = np.array([math.cos(axis_rad), math.sin(axis_rad), 0.0])
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(tilt_rad) * kx + (1.0 - math.cos(tilt_rad)) * (kx @ kx)


def card_plane_coords(dx_px: np.ndarray, dy_px: np.ndarray, rot: np.ndarray, focal_px: float,
                      distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Card-plane coordinates (m, x right, y down) seen at image offsets from the dot centre.

    The pinhole looks along +z; the card plane passes through the dot centre at
    ``(0, 0, distance_m)`` with normal ``rot @ z``. Each pixel's ray is
    intersected with that plane and the hit point expressed in the card's own
    axes (``rot.T``): the exact inverse of the card's homography.
    """
    n = rot[:, 2]
    rx, ry = dx_px / focal_px, dy_px / focal_px
    t = distance_m * n[2] / (n[0] * rx + n[1] * ry + n[2])
    px, py, pz = t * rx, t * ry, t - distance_m
    u = rot[0, 0] * px + rot[1, 0] * py + rot[2, 0] * pz
    v = rot[0, 1] * px + rot[1, 1] * py + rot[2, 1] * pz
    return u, v


def layer_texture(xs: np.ndarray, ys: np.ndarray, geo: dict) -> np.ndarray:
    """The layer at mid-exposure pose on the pixel grid ``ys x xs`` (canvas px): (h, w, 2) float32.

    ``geo`` holds the drawn geometry in px and m (see ``varied._geometry``).
    Channel 0: reflectance x coverage of card, dot and rod (all neutral grey,
    so one channel carries them); channel 1: the fraction of the background's
    light that passes, (1 - coverage) x (1 - shadow).
    """
    mx, my = geo["marker_xy"]
    ppm = geo["px_per_m"]
    sdx, sdy = geo["shadow_offset_px"]
    # The silhouette is evaluated on a grid padded by the shadow's offset, then shifted.
    pad = int(math.ceil(max(abs(sdx), abs(sdy)))) + 1
    gx = (np.arange(xs[0] - pad, xs[-1] + pad + 1, dtype=np.float32) - np.float32(mx))[None, :]
    gy = (np.arange(ys[0] - pad, ys[-1] + pad + 1, dtype=np.float32) - np.float32(my))[:, None]
    u, v = card_plane_coords(gx, gy, geo["tilt_rot"], geo["focal_px"], geo["distance_m"])
    # The card, turned and shifted on the rod, in its own plane.
    cu, cv_ = u - np.float32(geo["card_center_m"][0]), v - np.float32(geo["card_center_m"][1])
    c, s = np.float32(math.cos(geo["card_rot_rad"])), np.float32(math.sin(geo["card_rot_rad"]))
    card = coverage(rounded_rect_sd(c * cu + s * cv_, c * cv_ - s * cu, geo["card_half_m"][0],
                                    geo["card_half_m"][1], geo["card_corner_m"]) * np.float32(ppm))
    # The printed dot: an ellipse of the drawn diameter and stretch at the drawn angle.
    ce, se = np.float32(math.cos(geo["ellipse_rad"])), np.float32(math.sin(geo["ellipse_rad"]))
    a, b = geo["dot_axes_m"]
    rho = np.sqrt(((ce * u + se * v) / np.float32(a)) ** 2 + ((ce * v - se * u) / np.float32(b)) ** 2)
    dot = coverage((rho - 1.0) * np.float32(math.sqrt(a * b) * ppm)) * card
    # The rod lies in the rotation plane (not tilted), behind the card, down to the axle.
    w = geo["rod_half_px"]
    rod = coverage(np.maximum(np.abs(gx) - np.float32(w), -gy)) * (1.0 - card)
    # A metal rod: darker at its edges, a highlight a third of the way across.
    across = np.clip(gx / np.float32(max(w, 1e-6)), -1.0, 1.0)
    shade = 0.75 + 0.25 * np.cos(np.float32(0.5 * math.pi) * across) + 0.35 * np.exp(-((across + 0.35) / 0.18) ** 2)
    sil = (card + rod).astype(np.float32)
    m = np.float32([[1, 0, -sdx], [0, 1, -sdy]])
    shadow = cv2.warpAffine(sil, m, (sil.shape[1], sil.shape[0]), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    shadow = cv2.GaussianBlur(shadow, (0, 0), geo["shadow_sigma_px"], borderType=cv2.BORDER_CONSTANT)
    inner = (slice(pad, sil.shape[0] - pad), slice(pad, sil.shape[1] - pad))
    out = np.empty((len(ys), len(xs), 2), dtype=np.float32)
    paper, ink, rod_grey = geo["paper_rgb"][1], geo["ink_rgb"][1], geo["rod_rgb"][1]
    out[:, :, 0] = (card * paper + dot * (ink - paper) + rod * shade * rod_grey)[inner]
    out[:, :, 1] = ((1.0 - sil) * (1.0 - geo["shadow_strength"] * shadow))[inner]
    return out


def light_integral(a, b, depth: float, hz: float, phase: float):
    """Integral of L(t) = 1 + m sin(2 pi f t + phase) over [a, b] (s; arrays broadcast)."""
    if depth <= 0:
        return b - a
    w = 2.0 * math.pi * hz
    return (b - a) + depth * (np.cos(w * a + phase) - np.cos(w * b + phase)) / w


def row_windows(rows_canvas: np.ndarray, geo: dict) -> np.ndarray:
    """Mid-exposure time of each canvas row (s, 0 at the marker's row): the rolling shutter."""
    return (rows_canvas - geo["marker_xy"][1]) * geo["line_s"]


def accumulate(tex: np.ndarray, tex_origin: tuple[int, int], box: tuple[int, int, int, int], geo: dict,
               substep_px: float) -> np.ndarray:
    """Exposure integral of the moving layer over ``box`` (y0, y1, x0, x1, canvas px): (h, w, 2).

    Weights are normalised to the light of steady illumination over one
    exposure, so a static white card in steady light gives its reflectance.
    """
    y0, y1, x0, x1 = box
    rows = np.arange(y0, y1, dtype=np.float64)
    T = geo["exposure_s"]
    tr = row_windows(rows, geo)
    t_lo, t_hi = tr.min() - T / 2, tr.max() + T / 2
    speed = geo["speed_px_s"]
    n = max(1, int(math.ceil((t_hi - t_lo) * speed / substep_px))) if speed > 0 else 1
    edges = np.linspace(t_lo, t_hi, n + 1)
    a = np.maximum(edges[:-1, None], tr[None, :] - T / 2)
    b = np.minimum(edges[1:, None], tr[None, :] + T / 2)
    w = np.where(b > a, light_integral(a, b, geo["flicker_depth"], geo["flicker_hz"], geo["flicker_phase"]), 0.0) / T
    alphas = geo["sign"] * geo["omega_rad_s"] * 0.5 * (edges[:-1] + edges[1:])
    acc = np.zeros((y1 - y0, x1 - x0, 2), dtype=np.float32)
    total = w.sum(axis=0).astype(np.float32)
    w32 = w.astype(np.float32)
    live = w > 0
    # Summed-area table of "differs from a neighbour": a region is uniform when its sum is 0.
    step = np.zeros(tex.shape[:2], dtype=np.int32)
    step[:, :-1] |= np.any(tex[:, 1:] != tex[:, :-1], axis=2)
    step[:-1, :] |= np.any(tex[1:, :] != tex[:-1, :], axis=2)
    sat = np.zeros((tex.shape[0] + 1, tex.shape[1] + 1), dtype=np.int64)
    sat[1:, 1:] = step.cumsum(axis=0).cumsum(axis=1)
    # Tiles whose source region is uniform (card interior, bare background) need no warps.
    for r0 in range(0, y1 - y0, _TILE):
        r1 = min(r0 + _TILE, y1 - y0)
        for c0 in range(0, x1 - x0, _TILE):
            c1 = min(c0 + _TILE, x1 - x0)
            tile = (y0 + r0, y0 + r1, x0 + c0, x0 + c1)
            const = _uniform_source(tex, sat, tex_origin, tile, geo["axle_xy"], alphas.min(), alphas.max())
            if const is not None:
                acc[r0:r1, c0:c1] = const[None, None, :] * total[r0:r1, None, None]
            else:
                acc[r0:r1, c0:c1] = _warp_sum(tex, tex_origin, tile, geo["axle_xy"], alphas, w32[:, r0:r1],
                                              live[:, r0:r1])
    return acc


_TILE = 96


def _inverse_rotate(x, y, axle, alpha):
    c, s = math.cos(alpha), math.sin(alpha)
    ax, ay = axle
    return ax + c * (x - ax) + s * (y - ay), ay - s * (x - ax) + c * (y - ay)


def _uniform_source(tex, sat, tex_origin, tile, axle, a_lo, a_hi):
    """The texture value if every pose maps ``tile`` onto a uniform texture region, else None."""
    y0, y1, x0, x1 = tile
    xs, ys = [], []
    for alpha in (a_lo, a_hi):
        for x, y in ((x0, y0), (x1, y0), (x0, y1), (x1, y1)):
            sx, sy = _inverse_rotate(x, y, axle, alpha)
            xs.append(sx)
            ys.append(sy)
    tx, ty = tex_origin
    i0, i1 = int(math.floor(min(ys))) - ty - 2, int(math.ceil(max(ys))) - ty + 3
    j0, j1 = int(math.floor(min(xs))) - tx - 2, int(math.ceil(max(xs))) - tx + 3
    if i0 < 0 or j0 < 0 or i1 > tex.shape[0] or j1 > tex.shape[1]:
        return None
    if sat[i1, j1] - sat[i0, j1] - sat[i1, j0] + sat[i0, j0]:
        return None
    return tex[i0, j0].copy()


def _warp_sum(tex, tex_origin, tile, axle, alphas, w, live):
    """Sum over pieces k of w[k, row] x the texture rotated by alphas[k] about the axle, on ``tile``."""
    y0, y1, x0, x1 = tile
    ax, ay = axle
    tx, ty = tex_origin
    out = np.zeros((y1 - y0, x1 - x0, tex.shape[2]), dtype=np.float32)
    any_live = live.any(axis=1)
    first = live.argmax(axis=1)
    last = live.shape[1] - live[:, ::-1].argmax(axis=1)
    flat = w.max(axis=1) == w.min(axis=1)
    for k in np.nonzero(any_live)[0]:
        alpha = float(alphas[k])
        r0, r1 = int(first[k]), int(last[k])
        c, s = math.cos(alpha), math.sin(alpha)
        # Output pixel p (canvas) came from texture point axle + Rot(-alpha) (p - axle).
        ox, oy = x0 - ax, y0 + r0 - ay
        m = np.array([[c, s, c * ox + s * oy + ax - tx],
                      [-s, c, -s * ox + c * oy + ay - ty]], dtype=np.float64)
        warped = cv2.warpAffine(tex, m, (x1 - x0, r1 - r0), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=(0.0, 1.0, 0.0, 0.0))
        if flat[k]:
            cv2.scaleAdd(warped, float(w[k, 0]), out[r0:r1], dst=out[r0:r1])
        else:
            out[r0:r1] += warped * w[k, r0:r1, None, None]
    return out


def row_light(rows_canvas: np.ndarray, geo: dict) -> np.ndarray:
    """Light collected by each row relative to steady light (flicker bands of the static scene)."""
    T = geo["exposure_s"]
    tr = row_windows(rows_canvas.astype(np.float64), geo)
    return light_integral(tr - T / 2, tr + T / 2, geo["flicker_depth"], geo["flicker_hz"], geo["flicker_phase"]) / T


def draw_lcd(bg: np.ndarray, emissive: np.ndarray, lines: list[str], center_xy, rot_deg: float,
             px_per_m: float, blur_px: float) -> tuple[int, int, int, int]:
    """Draw the character LCD module into the background (reflective) and emissive canvases.

    Returns its box (y0, y1, x0, x1) on the canvas.
    """
    w = int(round(_PCB_M[0] * px_per_m))
    h = int(round(_PCB_M[1] * px_per_m))
    pad = int(0.15 * max(w, h))
    W, H = w + 2 * pad, h + 2 * pad
    refl = np.zeros((H, W, 3), np.float32)
    emis = np.zeros((H, W, 3), np.float32)
    mask = np.zeros((H, W), np.float32)
    mask[pad:pad + h, pad:pad + w] = 1.0
    refl[pad:pad + h, pad:pad + w] = _PCB_REFLECTANCE
    ww, wh = int(round(_WINDOW_M[0] * px_per_m)), int(round(_WINDOW_M[1] * px_per_m))
    wx0, wy0 = pad + (w - ww) // 2, pad + (h - wh) // 2 - int(round(0.004 * px_per_m))
    bez = max(2, int(round(0.003 * px_per_m)))
    refl[wy0 - bez:wy0 + wh + bez, wx0 - bez:wx0 + ww + bez] = _BEZEL_REFLECTANCE
    refl[wy0:wy0 + wh, wx0:wx0 + ww] = 0.0
    emis[wy0:wy0 + wh, wx0:wx0 + ww] = _BACKLIGHT
    text = np.zeros((wh, ww), np.uint8)
    cell = wh / max(len(lines), 1)
    for i, line in enumerate(lines):
        cv2.putText(text, line[:16], (int(0.04 * ww), int((i + 0.78) * cell)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.032 * cell, 255, 1, cv2.LINE_AA)
    t = (text.astype(np.float32) / 255.0)[:, :, None]
    emis[wy0:wy0 + wh, wx0:wx0 + ww] = emis[wy0:wy0 + wh, wx0:wx0 + ww] * (1 - t) + _PIXEL_ON * t
    cx, cy = center_xy
    m = cv2.getRotationMatrix2D((W / 2.0, H / 2.0), rot_deg, 1.0)
    m[0, 2] += cx - W / 2.0
    m[1, 2] += cy - H / 2.0
    size = (bg.shape[1], bg.shape[0])
    y0, y1 = max(int(cy - H / 2), 0), min(int(cy + H / 2) + 1, bg.shape[0])
    x0, x1 = max(int(cx - W / 2), 0), min(int(cx + W / 2) + 1, bg.shape[1])
    m[0, 2] -= x0
    m[1, 2] -= y0
    size = (x1 - x0, y1 - y0)
    parts = [cv2.warpAffine(a, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
             for a in (refl, emis, mask)]
    if blur_px > 0:
        parts = [cv2.GaussianBlur(p, (0, 0), blur_px) for p in parts]
    r, e, a = parts
    a = a[:, :, None]
    bg[y0:y1, x0:x1] = bg[y0:y1, x0:x1] * (1 - a) + r
    emissive[y0:y1, x0:x1] += e
    return y0, y1, x0, x1


def psf(image: np.ndarray, kind: str, radius_px: float) -> np.ndarray:
    """Defocus: an antialiased pillbox of ``radius_px`` or a Gaussian of sigma ``radius_px / 2``."""
    if radius_px <= 0.05:
        return image
    if kind == "gaussian":
        return cv2.GaussianBlur(image, (0, 0), radius_px / 2.0, borderType=cv2.BORDER_REPLICATE)
    r = int(math.ceil(radius_px + 0.5))
    g = np.arange(-r, r + 1, dtype=np.float64)
    k = coverage(np.hypot(g[:, None], g[None, :]) - radius_px).astype(np.float32)
    return cv2.filter2D(image, -1, k / k.sum(), borderType=cv2.BORDER_REPLICATE)


def distortion_maps(width: int, height: int, margin: int, k1: float) -> tuple[np.ndarray, np.ndarray]:
    """Remap tables of barrel distortion: output pixel at radius r_d samples r_u = r_d (1 + k1 (r_d/r_n)^2).

    Radii are about the frame centre and normalised by its half-diagonal
    ``r_n``; the tables address the ideal canvas, which has ``margin`` px on every side.
    """
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    rn2 = cx * cx + cy * cy
    xs = np.arange(width, dtype=np.float32) - cx
    ys = np.arange(height, dtype=np.float32) - cy
    f = 1.0 + k1 * (xs[None, :] ** 2 + ys[:, None] ** 2) / rn2
    return ((xs[None, :] * f + cx + margin).astype(np.float32),
            (ys[:, None] * f + cy + margin).astype(np.float32))


def distort_point(x: float, y: float, width: int, height: int, k1: float) -> tuple[float, float]:
    """Where an ideal (undistorted) frame point appears in the output (inverse of the remap, Newton)."""
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    rn2 = cx * cx + cy * cy
    ux, uy = x - cx, y - cy
    ru = math.hypot(ux, uy)
    if ru == 0 or k1 == 0:
        return x, y
    rd = ru
    for _ in range(20):
        g = rd * (1 + k1 * rd * rd / rn2) - ru
        rd -= g / (1 + 3 * k1 * rd * rd / rn2)
    return cx + ux * rd / ru, cy + uy * rd / ru


def tone_lut(kind: str, gamma: float, contrast: float, bits: int = 12) -> np.ndarray:
    """8-bit output of each ``bits``-bit ADC code through the drawn tone curve."""
    x = np.arange(2 ** bits, dtype=np.float64) / (2 ** bits - 1)
    if kind == "gamma":
        y = x ** (1.0 / gamma)
    else:
        y = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
        if kind == "contrast":
            # A phone's S-curve on top of sRGB: smoothstep blended in; stays monotonic for contrast <= 1.
            y = (1.0 - contrast) * y + contrast * y * y * (3.0 - 2.0 * y)
    return np.clip(np.floor(y * 255.0 + 0.5), 0, 255).astype(np.uint8)
