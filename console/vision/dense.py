"""Dense stereo for the calibrated, robot-held laparoscope (the report's "real application", end of 7.1):
known intrinsics and the camera motion from the holder's kinematics, so no motion is estimated. Rectify,
semi-global matching with a left-right check, texture-free pixels marked invalid (never filled), and depth
in camera 1 with its metric scale from the kinematic baseline.

Frames: camera i (OpenCV axes) and its rectified frame ``rect_i`` (same centre, rotated so the baseline is
+x). ``R_rect1_cam1`` maps camera-1 coordinates into rectified frame 1; camera 2 sits at ``(B, 0, 0)`` of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from console.vision.camera import Intrinsics
from console.vision.errors import ReconstructionError
from console.vision.pose import Motion, angle_between_rad

#: Below this baseline the two views see the scene from the same place: nothing to triangulate.
MIN_BASELINE_M = 1e-4
#: Motions closer than this to the optical axis put the epipole near the image: rectification would have to
#: rotate the views by more than this and the rectified pair would keep little of the overlap.
MIN_BASELINE_ANGLE_DEG = 45.0
#: Texture is the local RMS (7x7) of a band-pass (difference of Gaussians, sigma 0.8 and 1.6 px) of the grey
#: image: shading ramps (the scope's light on a curved organ) cancel in it, sensor noise of ~1 DN leaves
#: ~0.2 DN, low-contrast tissue texture stays above it (measured on the synthetic scope: 99.5 % of textured
#: pixels kept, 97 % of uniform matte pixels 4 px inside their patch rejected). Below: texture-free.
TEXTURE_RMS_DN = 0.45
TEXTURE_SIGMAS_PX = (0.8, 1.6)
TEXTURE_WINDOW_PX = 7
#: The image width the texture measure is tuned at (the synthetic scope and Middlebury quarter size).
TEXTURE_REFERENCE_WIDTH_PX = 640
#: Grey levels at or above this are glare (specular reflection of the scope's light off wet tissue): the
#: sensor clipped, so whatever texture was there is gone, even at a patch's rim.
SATURATED_DN = 248
#: ... and so are pixels this close to glare: a highlight moves with the scope's light, so its rim is no
#: surface feature. 4 px is the least that keeps 95 % of a synthetic highlight's rim refused; on the real
#: Middlebury Motorcycle pair the whole mask (texture and glare) then drops 6.6 % of the matcher's
#: validated pixels, at 0.42 px end-point error against 0.98 px on those it keeps (6 px dropped 7.8 %): the
#: mask costs real pairs a little accurate density for the guarantee that no depth is a guess.
#: Reconstructions report the density with and without it (``density_before_texture_mask``).
GLARE_MARGIN_PX = 4
#: When more than this fraction of the matches sit at the limits of the disparity search, the winners are
#: piling up against a wall: the scene lies (partly) outside the depth range (measured: 0.2 % at the edges
#: with a right range, 25-40 % with a wrong one).
MAX_EDGE_FRACTION = 0.10
#: Matched regions (pixels joined by disparity steps under 2 px) smaller than this fraction of the image are
#: dropped: small islands sit where the views do not overlap and the matcher locked onto something anyway
#: (on the synthetic scope they held 90 % of the depth errors over 5 mm).
MIN_REGION_FRACTION = 1e-3
#: Working distances of a laparoscope, the default search range (the search cost grows as 1/near).
DEFAULT_DEPTH_RANGE_M = (0.05, 0.15)


@dataclass(frozen=True)
class Rectification:
    """Rectifying rotations and the shared rectified camera (same f, same cy; cx may differ per view)."""

    R_rect1_cam1: np.ndarray
    R_rect2_cam2: np.ndarray
    K_rect1: np.ndarray
    K_rect2: np.ndarray
    baseline_m: float
    size: tuple[int, int]  # (width, height)

    @property
    def f_px(self) -> float:
        return float(self.K_rect1[0, 0])

    @property
    def disparity_offset_px(self) -> float:
        """``d = u1 - u2 = f B / Z + (cx1 - cx2)`` in rectified pixels."""
        return float(self.K_rect1[0, 2] - self.K_rect2[0, 2])

    def disparity_range(self, depth_range_m: tuple[float, float]) -> tuple[int, int]:
        """``(min_disparity, num_disparities)`` for SGBM covering ``depth_range_m`` (num a multiple of 16)."""
        near, far = depth_range_m
        fb = self.f_px * self.baseline_m
        d_lo = math.floor(fb / far + self.disparity_offset_px) - 1
        d_hi = math.ceil(fb / near + self.disparity_offset_px) + 1
        return d_lo, 16 * math.ceil((d_hi - d_lo) / 16)


def check_motion(motion: Motion) -> None:
    """Refuse motions that cannot give depth: no baseline (pure rotation), or a baseline near the optical
    axis (the epipole falls in the image; rectified stereo needs sideways motion)."""
    if motion.baseline_m < MIN_BASELINE_M:
        raise ReconstructionError(
            f"no baseline ({motion.baseline_m * 1e3:.3f} mm): the camera only rotated, so there is no "
            "parallax to triangulate; move the scope sideways (pivot about the fulcrum) between the images"
        )
    angle = math.degrees(angle_between_rad(motion.c2_in_cam1_m, np.array([0.0, 0.0, 1.0])))
    angle = min(angle, 180.0 - angle)
    if angle < MIN_BASELINE_ANGLE_DEG:
        raise ReconstructionError(
            f"the camera moved along its optical axis ({angle:.1f} degrees off it, need >= "
            f"{MIN_BASELINE_ANGLE_DEG:.0f}): insertion alone gives no usable stereo; pivot the scope sideways"
        )


def rectify(intrinsics: Intrinsics, motion: Motion, intrinsics2: Intrinsics | None = None) -> Rectification:
    """Rectifying rotations in the style of Fusiello et al. (2000): new x along the baseline (towards camera
    2), new z closest to the mean optical axis; each view's cx chosen so its image centre stays centred.
    ``intrinsics2``: camera 2's own calibration (a stereo rig; e.g. a pre-rectified pair whose principal
    points differ by Middlebury's ``doffs``), by default the same camera as ``intrinsics``."""
    check_motion(motion)
    cam2 = intrinsics if intrinsics2 is None else intrinsics2
    if cam2.size != intrinsics.size:
        raise ValueError(f"the two cameras' images differ in size: {intrinsics.size} and {cam2.size}")
    c2 = motion.c2_in_cam1_m
    R21 = motion.R_cam2_cam1
    e1 = c2 / np.linalg.norm(c2)
    z_mean = np.array([0.0, 0.0, 1.0]) + R21.T @ np.array([0.0, 0.0, 1.0])
    e2 = np.cross(z_mean, e1)
    e2 /= np.linalg.norm(e2)
    e3 = np.cross(e1, e2)
    R_rect1_cam1 = np.stack([e1, e2, e3])
    # Camera-2 coordinates to camera 1: X1 = R21^T (X2 - t); the rectified frames share their orientation.
    R_rect2_cam2 = R_rect1_cam1 @ R21.T
    f = 0.25 * (intrinsics.fx_px + intrinsics.fy_px + cam2.fx_px + cam2.fy_px)
    w, h = intrinsics.size
    axis1, axis2 = R_rect1_cam1[:, 2], R_rect2_cam2[:, 2]
    cx1 = (w - 1) / 2.0 - f * axis1[0] / axis1[2]
    cx2 = (w - 1) / 2.0 - f * axis2[0] / axis2[2]
    cy = (h - 1) / 2.0 - f * 0.5 * (axis1[1] / axis1[2] + axis2[1] / axis2[2])
    K1 = np.array([[f, 0.0, cx1], [0.0, f, cy], [0.0, 0.0, 1.0]])
    K2 = np.array([[f, 0.0, cx2], [0.0, f, cy], [0.0, 0.0, 1.0]])
    return Rectification(R_rect1_cam1, R_rect2_cam2, K1, K2, motion.baseline_m, (w, h))


def rectifying_homography(K: np.ndarray, R_rect_cam: np.ndarray, K_rect: np.ndarray) -> np.ndarray:
    """Pixel map of a pure rotation of the camera: ``p_rect ~ K_rect R_rect_cam K^-1 p``."""
    return K_rect @ R_rect_cam @ np.linalg.inv(K)


def rectify_images(
    rect: Rectification,
    intrinsics: Intrinsics,
    img1: np.ndarray,
    img2: np.ndarray,
    intrinsics2: Intrinsics | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Warp both images into their rectified frames (no lens distortion: a homography each); also returns
    masks of rectified pixels that come from inside each original image's circular field of view.
    ``intrinsics2``: camera 2's calibration when it is not camera 1's (see :func:`rectify`)."""
    cam2 = intrinsics if intrinsics2 is None else intrinsics2
    out = []
    for img, cam, R, Kr in (
        (img1, intrinsics, rect.R_rect1_cam1, rect.K_rect1),
        (img2, cam2, rect.R_rect2_cam2, rect.K_rect2),
    ):
        inside = cam.fov_mask().astype(np.uint8)
        H = rectifying_homography(cam.K, R, Kr)
        warped = cv2.warpPerspective(
            img, H, rect.size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        cover = cv2.warpPerspective(
            inside, H, rect.size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT
        )
        out += [warped, cover > 0]
    return out[0], out[2], out[1], out[3]


def texture_mask(gray: np.ndarray, window_px: int = TEXTURE_WINDOW_PX, threshold_dn: float = TEXTURE_RMS_DN):
    """See :func:`_texture_mask`; images wider than 1.5 x :data:`TEXTURE_REFERENCE_WIDTH_PX` are judged on
    a pyramid level near that width (and the answer scaled back): tissue texture is a property of the
    surface, so a finer sensor spreads the same detail over more pixels, below the band-pass's band."""
    small = gray
    while small.shape[1] > 1.5 * TEXTURE_REFERENCE_WIDTH_PX:
        small = cv2.pyrDown(small)
    mask = _texture_mask(small, window_px, threshold_dn)
    if small is gray:
        return mask
    h, w = gray.shape[:2]
    return cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0


def _texture_mask(gray: np.ndarray, window_px: int, threshold_dn: float) -> np.ndarray:
    """Pixels with texture to match: the RMS of a band-pass of the grey image over a ``window_px`` square
    above ``threshold_dn`` (8-bit levels), and not clipped by the sensor nor next to clipped pixels
    (:data:`GLARE_MARGIN_PX` at the reference width, fewer on smaller images). Saturated glare, the black
    outside of the field of view and uniform regions (however they are shaded) are texture-free."""
    g = gray.astype(np.float32)
    s1, s2 = TEXTURE_SIGMAS_PX
    band = cv2.GaussianBlur(g, (0, 0), s1) - cv2.GaussianBlur(g, (0, 0), s2)
    energy = cv2.boxFilter(band * band, -1, (window_px, window_px))
    glare: np.ndarray = (gray >= SATURATED_DN).astype(np.uint8)
    if glare.any():
        r = max(2, min(GLARE_MARGIN_PX, round(GLARE_MARGIN_PX * gray.shape[1] / TEXTURE_REFERENCE_WIDTH_PX)))
        k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * r + 1, 2 * r + 1))
        glare = cv2.dilate(glare, k)
    return (energy > threshold_dn**2) & (glare == 0)


def to_gray(img: np.ndarray) -> np.ndarray:
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def match_rectified(
    left: np.ndarray,
    right: np.ndarray,
    min_disparity: int,
    num_disparities: int,
    *,
    block_px: int = 3,
    uniqueness_pct: int = 15,
) -> np.ndarray:
    """Semi-global matching (Hirschmueller 2008; OpenCV's 3-way variant) of a rectified pair, with its
    left-right check (a disparity is kept only if matching back from the right image agrees to 1 px).
    Returns the left image's disparity in pixels (float32, NaN where invalid); islands smaller than
    :data:`MIN_REGION_FRACTION` of the image are removed.

    The images are padded on the left by the largest disparity: OpenCV otherwise drops that many columns
    at the left edge whatever their true disparity."""
    if num_disparities <= 0 or num_disparities % 16:
        raise ValueError(f"num_disparities must be a positive multiple of 16, got {num_disparities}")
    # Columns left of min_disparity cannot match anything inside the right image, so padding by the search
    # width alone recovers every column that can.
    pad = num_disparities
    lp = cv2.copyMakeBorder(left, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    rp = cv2.copyMakeBorder(right, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    cn = 1 if left.ndim == 2 else left.shape[2]
    sgbm = cv2.StereoSGBM.create(
        minDisparity=min_disparity,
        numDisparities=num_disparities,
        blockSize=block_px,
        P1=8 * cn * block_px * block_px,
        P2=32 * cn * block_px * block_px,
        disp12MaxDiff=1,
        uniquenessRatio=uniqueness_pct,
        speckleWindowSize=100,
        speckleRange=2,
        preFilterCap=63,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    raw = sgbm.compute(lp, rp)[:, pad:]
    disp = raw.astype(np.float32) / 16.0
    disp[raw < (min_disparity * 16)] = np.nan  # OpenCV marks invalid as (min_disparity - 1) * 16
    # A match that falls off the right image's left edge is a guess from the padding.
    cols = np.arange(left.shape[1], dtype=np.float32)[None, :]
    with np.errstate(invalid="ignore"):
        disp[~(cols - disp >= 0)] = np.nan
    # Second speckle pass, on the cropped map and at a size that scales with the image.
    d16 = np.where(np.isfinite(disp), np.rint((disp - min_disparity) * 16.0), -16).astype(np.int16)
    cv2.filterSpeckles(d16, -16, max(100, round(MIN_REGION_FRACTION * disp.size)), 32)
    disp[d16 < 0] = np.nan
    return disp


def check_range_edges(
    disp: np.ndarray, d_min: float, d_max: float, depth_range_m: tuple[float, float]
) -> None:
    """Refuse a disparity map whose matches crowd the limits of the search: a guess, not a surface."""
    d = disp[np.isfinite(disp)]
    if d.size == 0:
        return
    edge = float(np.mean((d < d_min + 1.5) | (d > d_max - 1.5)))
    if edge > MAX_EDGE_FRACTION:
        near, far = depth_range_m
        raise ReconstructionError(
            f"the scene lies (partly) outside the depth range {near:g}-{far:g}: {100 * edge:.0f} % of the "
            "matches sit at the limits of the search; widen the depth range (or check the order of the "
            "images: LEFT is the first view of the motion)"
        )


def keep_covered(disp: np.ndarray, cover1: np.ndarray, cover2: np.ndarray) -> np.ndarray:
    """Invalidate rectified disparities whose left pixel or whose match lies outside the fields of view."""
    disp = disp.copy()
    h, w = disp.shape
    u2 = np.arange(w, dtype=np.float32)[None, :] - disp
    v2 = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))
    seen2 = cv2.remap(
        cover2.astype(np.uint8),
        u2,
        np.ascontiguousarray(v2),
        cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    disp[~cover1 | (seen2 == 0)] = np.nan
    return disp


def disparity_to_depth(
    disp: np.ndarray, rect: Rectification, intrinsics: Intrinsics, depth_range_m: tuple[float, float]
) -> np.ndarray:
    """Camera-1 depth (float32 (H, W), NaN where unknown) from a rectified-frame-1 disparity map.

    The rectified disparity ``d`` at each original pixel's rectified position gives
    ``Z_rect = f B / (d - (cx1 - cx2))`` along the pixel's ray (triangulation of a rectified pair); the
    camera-1 depth is ``Z_rect / r_z`` with ``r = R_rect1_cam1 K^-1 [u, v, 1]`` (affine in ``(u, v)``)."""
    h, w = intrinsics.height_px, intrinsics.width_px
    A = rect.R_rect1_cam1 @ np.linalg.inv(intrinsics.K)
    uu = np.arange(w, dtype=np.float32)[None, :]
    vv = np.arange(h, dtype=np.float32)[:, None]
    rz = np.float32(A[2, 0]) * uu + (np.float32(A[2, 1]) * vv + np.float32(A[2, 2]))
    # Original pixel -> rectified pixel is the homography K_rect1 A: sample the disparity through it.
    H = rectifying_homography(intrinsics.K, rect.R_rect1_cam1, rect.K_rect1)
    disp = disp.astype(np.float32)
    flags = cv2.WARP_INVERSE_MAP
    # Bilinear where all four neighbours are measured; the nearest one at the rims of measured regions.
    d_lin = cv2.warpPerspective(disp, H, (w, h), flags=flags | cv2.INTER_LINEAR, borderValue=np.nan)
    d_near = cv2.warpPerspective(disp, H, (w, h), flags=flags | cv2.INTER_NEAREST, borderValue=np.nan)
    d = np.where(np.isfinite(d_lin), d_lin, d_near)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.float32(rect.f_px * rect.baseline_m) / (d - np.float32(rect.disparity_offset_px)) / rz
    near, far = depth_range_m
    with np.errstate(invalid="ignore"):
        depth[~((depth >= near) & (depth <= far))] = np.nan
    return depth


def dense_depth(
    img1: np.ndarray,
    img2: np.ndarray,
    intrinsics: Intrinsics,
    motion: Motion,
    *,
    depth_range_m: tuple[float, float] = DEFAULT_DEPTH_RANGE_M,
    block_px: int = 3,
    textured: np.ndarray | None = None,
    intrinsics2: Intrinsics | None = None,
) -> tuple[np.ndarray, dict]:
    """Depth (camera-1 z, float32 (H, W), NaN where invalid) from a calibrated pair and known motion, in
    the units of ``motion``'s translation (metres from the kinematics). Scale comes only from the baseline
    ``B = |t|``: a baseline off by x % gives depth off by x %. ``textured``: the texture mask of ``img1``
    (inside the field of view) when the caller has it already. ``intrinsics2``: camera 2's calibration
    when it is not camera 1's (a stereo rig)."""
    rect = rectify(intrinsics, motion, intrinsics2)
    g1, g2 = to_gray(img1), to_gray(img2)
    r1, r2, cover1, cover2 = rectify_images(rect, intrinsics, g1, g2, intrinsics2)
    d_min, n_disp = rect.disparity_range(depth_range_m)
    disp = keep_covered(match_rectified(r1, r2, d_min, n_disp, block_px=block_px), cover1, cover2)
    check_range_edges(disp, d_min, d_min + n_disp - 1, depth_range_m)
    depth = disparity_to_depth(disp, rect, intrinsics, depth_range_m)
    if textured is None:
        textured = texture_mask(g1) & intrinsics.fov_mask()
    unmasked = float(np.isfinite(depth)[intrinsics.fov_mask()].mean())
    depth[~textured] = np.nan
    stats = {
        "density_before_texture_mask": unmasked,
        "baseline": rect.baseline_m,
        "disparity_range_px": [d_min, d_min + n_disp],
        "textured_fraction": float(textured.mean()),
        "rectified_f_px": rect.f_px,
    }
    return depth, stats
