"""The report's correlation stereo (section 7.1, "Solving Stereo Correspondence", after Faugeras et al. [13]):
window correlation searched in a band ``2 x 4 + 1`` pixels wide around the epipolar line, validated by
searching back from the second image, and the sparse result interpolated under a smoothness assumption.

Run on a rectified pair, where epipolar lines are rows: the band is rows ``y - 4 .. y + 4`` of the second
image (a homography maps a band around the original line to one around the row). Left pixel ``(x, y)`` is
compared with right pixel ``(x - d, y + dy)``.

Two measures: the report's ``<I1, I2> / (|I1| |I2|)`` (sensitive to illumination changes, as the report
found) and zero-mean normalised cross-correlation (the NCC the report recommends).
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
from scipy import ndimage

MEASURES = ("report", "zncc")
#: Correlations below this are not matches at all (flat or unrelated windows).
MIN_SCORE = {"report": 0.9, "zncc": 0.5}


def _shift(img: np.ndarray, dx: int, dy: int, fill: float = np.nan) -> np.ndarray:
    """``out[y, x] = img[y + dy, x - dx]`` (NaN outside)."""
    h, w = img.shape
    out = np.full_like(img, fill)
    ys, yd = (slice(dy, h), slice(0, h - dy)) if dy >= 0 else (slice(0, h + dy), slice(-dy, h))
    xs, xd = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
    out[yd, xd] = img[ys, xs]
    return out


def correlation_stereo(
    left: np.ndarray,
    right: np.ndarray,
    d_min: int,
    d_max: int,
    *,
    band_px: int = 4,
    window_px: int = 7,
    measure: str = "zncc",
    validate: bool = True,
    progress: Callable[[float], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Disparity of every left pixel (float32, NaN where not validated) and its correlation score.

    Every shift ``(d, dy)``, ``d`` in ``[d_min, d_max]`` and ``|dy| <= band_px``, is scored with box filters
    (one product image per shift); the best forward and the best backward (right-to-left) shift are kept
    running, so memory stays at a few images whatever the search size. A left pixel is validated when the
    best match of its best match is the pixel itself (report: "accepting the correspondence only if the
    second match gives the original point"). The disparity is refined to sub-pixel by a parabola through
    the scores at ``d - 1, d, d + 1``. ``progress(fraction)`` is called after each row of the band.
    """
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {MEASURES}, got {measure!r}")
    I1 = left.astype(np.float32)
    I2 = right.astype(np.float32)
    k = (window_px, window_px)
    n = float(window_px * window_px)
    box = lambda a: cv2.boxFilter(a, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)  # noqa: E731
    S1, S11 = box(I1), box(I1 * I1)
    S2, S22 = box(I2), box(I2 * I2)
    if measure == "zncc":
        V1 = np.maximum(S11 - S1 * S1 / n, 1e-6)
        V2 = np.maximum(S22 - S2 * S2 / n, 1e-6)
    else:
        V1, V2 = np.maximum(S11, 1e-6), np.maximum(S22, 1e-6)
    h, w = I1.shape
    best_f = np.full((h, w), -np.inf, np.float32)
    arg_d = np.zeros((h, w), np.int32)
    arg_dy = np.zeros((h, w), np.int32)
    best_b = np.full((h, w), -np.inf, np.float32)
    barg_d = np.zeros((h, w), np.int32)
    barg_dy = np.zeros((h, w), np.int32)
    disparities = np.arange(d_min, d_max + 1)
    for dy in range(-band_px, band_px + 1):
        I2s = _shift(I2, 0, dy, 0.0)  # I2s[y] = I2[y + dy]
        S2s, V2s = _shift(S2, 0, dy), _shift(V2, 0, dy)
        for d in disparities:
            prod = box(I1 * _shift(I2s, int(d), 0, 0.0))
            S2d, V2d = _shift(S2s, int(d), 0), _shift(V2s, int(d), 0)
            num = prod - S1 * S2d / n if measure == "zncc" else prod
            with np.errstate(invalid="ignore"):
                c = num / np.sqrt(V1 * V2d)
            c = np.nan_to_num(c, nan=-np.inf)
            better = c > best_f
            best_f[better], arg_d[better], arg_dy[better] = c[better], d, dy
            # The same score seen from the right pixel (x - d, y + dy).
            cb = _shift(c, -int(d), -dy, -np.inf)
            bb = cb > best_b
            best_b[bb], barg_d[bb], barg_dy[bb] = cb[bb], d, dy
        if progress is not None:
            progress((dy + band_px + 1) / (2 * band_px + 1))
    disp = arg_d.astype(np.float32)
    ok = best_f >= MIN_SCORE[measure]
    if validate:
        ys, xs = np.mgrid[0:h, 0:w]
        xr = xs - arg_d
        yr = ys + arg_dy
        inside = (xr >= 0) & (xr < w) & (yr >= 0) & (yr < h)
        back_ok = np.zeros_like(ok)
        xr_c, yr_c = np.clip(xr, 0, w - 1), np.clip(yr, 0, h - 1)
        back_ok[inside] = (barg_d[yr_c, xr_c][inside] == arg_d[inside]) & (
            barg_dy[yr_c, xr_c][inside] == arg_dy[inside]
        )
        ok &= back_ok
    disp = _subpixel(I1, I2, disp, arg_dy, ok, measure, window_px, V1, S1)
    disp[~ok] = np.nan
    return disp, best_f


def _subpixel(I1, I2, disp, arg_dy, ok, measure, window_px, V1, S1) -> np.ndarray:
    """Parabola through the scores at ``d - 1, d, d + 1`` (same ``dy``), evaluated only where ``ok``."""
    ys, xs = np.nonzero(ok)
    if ys.size == 0:
        return disp
    r = window_px // 2
    h, w = I1.shape
    offs = np.arange(-r, r + 1)
    wy = np.clip(ys[:, None, None] + offs[None, :, None], 0, h - 1)
    wx = np.clip(xs[:, None, None] + offs[None, None, :], 0, w - 1)
    a = I1[wy, wx]
    scores = []
    for step in (-1, 0, 1):
        xr = np.clip(wx - (disp[ys, xs].astype(int) + step)[:, None, None], 0, w - 1)
        yr = np.clip(wy + arg_dy[ys, xs][:, None, None], 0, h - 1)
        b = I2[yr, xr]
        if measure == "zncc":
            a0, b0 = a - a.mean((1, 2), keepdims=True), b - b.mean((1, 2), keepdims=True)
        else:
            a0, b0 = a, b
        num = (a0 * b0).sum((1, 2))
        den = np.sqrt((a0 * a0).sum((1, 2)) * (b0 * b0).sum((1, 2))) + 1e-9
        scores.append(num / den)
    cm, c0, cp = scores
    denom = cm - 2 * c0 + cp
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(denom < 0, 0.5 * (cm - cp) / denom, 0.0)
    out = disp.copy()
    out[ys, xs] += np.clip(delta, -0.5, 0.5).astype(np.float32)
    return out


def interpolate_sparse(values: np.ndarray, allowed: np.ndarray, max_gap_px: int) -> np.ndarray:
    """Fill NaN holes of ``values`` from measured neighbours, under the report's smoothness assumption:
    normalised convolution (a Gaussian-weighted mean of the measured values), only at ``allowed`` pixels
    within ``max_gap_px`` of a measurement. Measured pixels keep their values."""
    measured = np.isfinite(values)
    if not measured.any():
        return values.copy()
    dist = ndimage.distance_transform_edt(~measured)
    sigma = max(1.0, max_gap_px / 2.0)
    v = np.where(measured, values, 0.0).astype(np.float32)
    wgt = measured.astype(np.float32)
    num = cv2.GaussianBlur(v, (0, 0), sigma)
    den = cv2.GaussianBlur(wgt, (0, 0), sigma)
    with np.errstate(divide="ignore", invalid="ignore"):
        filled = num / den
    out = values.copy()
    fill = ~measured & allowed & (dist <= max_gap_px) & (den > 1e-3)
    out[fill] = filled[fill]
    return out
