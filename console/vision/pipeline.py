"""One entry point, :func:`reconstruct`: two laparoscope images in, a depth map, point cloud and mesh out.

Two methods:

- ``"report"``: the report's pipeline (section 7.1): motion from the images when none is given (SIFT,
  eight-point, Longuet-Higgins refinement), correlation stereo in a +-4 px band around the epipolar lines
  with back-validation, triangulation, sparse-to-dense interpolation.
- ``"sgbm"``: the calibrated, robot-held laparoscope the report calls for: the motion comes from the scope
  holder's kinematics, dense semi-global matching with a left-right check; texture-free pixels stay invalid.

Scale: with a given motion, depth is in the motion's units (metres from the kinematics, and only as good as
its baseline); with an estimated one, the translation is a unit vector and depth is in baselines, unless
``baseline_m`` says how far the camera moved. :attr:`Reconstruction.scale_source` always says which.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from console.vision import correlate, dense
from console.vision import motion as motion_mod
from console.vision.camera import Intrinsics
from console.vision.errors import ReconstructionError
from console.vision.pose import Motion
from console.vision.surface import (
    DEFAULT_MAX_TRIANGLES,
    depth_mesh,
    depth_to_points,
    register_points,
    rgb_of,
)

METHODS = ("report", "sgbm")
Progress = Callable[[float, str], None]

#: An image with less than this fraction of textured pixels in its field of view has nothing to match.
MIN_TEXTURED_FRACTION = 0.05
#: A result with fewer valid pixels than this fraction of the field of view is refused, not returned.
MIN_VALID_FRACTION = 0.01
#: Depth search range around the triangulated feature matches when the scale is unknown.
RANGE_MARGIN = (0.7, 1.4)

SCALE_KINEMATICS = (
    "motion given (e.g. robot kinematics): depth in its units (metres), as good as its baseline"
)
SCALE_BASELINE = "motion estimated from the images, translation scaled to the given baseline_m"
SCALE_UNKNOWN = "unknown: motion estimated from the images, depth in units of the (unknown) camera baseline"


@dataclass(frozen=True)
class Reconstruction:
    """Result of :func:`reconstruct`, all in camera 1 (OpenCV axes: x right, y down, z forward).

    ``depth_m`` (H, W) float32 is camera-1 z, NaN where invalid (``valid`` is its finite mask); ``points``
    (N, 3) are the valid pixels back-projected, row-major, with ``colors`` (N, 3) RGB uint8. Units are metres
    when ``scale_source`` says the scale is known, baselines otherwise."""

    depth_m: np.ndarray
    valid: np.ndarray
    points: np.ndarray
    colors: np.ndarray
    stats: dict
    scale_source: str
    method: str
    intrinsics: Intrinsics
    motion: Motion
    image: np.ndarray = field(repr=False)

    @property
    def density(self) -> float:
        """Valid fraction of the pixels inside the field of view."""
        return float(self.valid[self.intrinsics.fov_mask()].mean())

    def points_in(self, T_fulcrum_cam: np.ndarray) -> np.ndarray:
        """The point cloud registered in the robot's fulcrum frame (``T_fulcrum_cam``: camera-1 pose)."""
        return register_points(self.points, T_fulcrum_cam)

    def mesh(self, T_fulcrum_cam: np.ndarray | None = None, max_triangles: int = DEFAULT_MAX_TRIANGLES):
        """Vertex-coloured triangle mesh (at most ``max_triangles``), camera frame or fulcrum frame."""
        return depth_mesh(
            self.depth_m,
            self.image,
            self.intrinsics,
            T_fulcrum_cam=T_fulcrum_cam,
            max_triangles=max_triangles,
        )


def load_image(path: str | Path) -> np.ndarray:
    """Read an image file (BGR uint8), or raise :class:`ReconstructionError` saying why not."""
    p = Path(path)
    if p.is_dir():
        raise ReconstructionError(f"cannot read image {p}: it is a directory, not an image file")
    if not p.is_file():
        raise ReconstructionError(f"cannot read image {p}: no such file")
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise ReconstructionError(f"cannot read image {p}: not an image format OpenCV can decode")
    return img


def check_images(img1: np.ndarray, img2: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for name, img in (("first", img1), ("second", img2)):
        a = np.asarray(img)
        if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3)) or a.size == 0:
            raise ReconstructionError(
                f"the {name} image must be (H, W) grey or (H, W, 3) colour, got {a.shape}"
            )
        if a.dtype != np.uint8:
            if not np.issubdtype(a.dtype, np.number) or not np.all(np.isfinite(a)):
                raise ReconstructionError(f"the {name} image must hold finite numbers, got dtype {a.dtype}")
            a = np.clip(a, 0, 255).astype(np.uint8)
        out.append(a[..., 0] if a.ndim == 3 and a.shape[2] == 1 else a)
    if out[0].shape != out[1].shape:
        raise ReconstructionError(f"the images differ in size: {out[0].shape[:2]} and {out[1].shape[:2]}")
    h, w = out[0].shape[:2]
    if (w, h) != intrinsics.size:
        raise ReconstructionError(
            f"the images are {w}x{h} but the intrinsics are for {intrinsics.size[0]}x{intrinsics.size[1]}"
        )
    return out[0], out[1]


def _depth_range_from_matches(est: motion_mod.MotionEstimate, intrinsics: Intrinsics, motion: Motion):
    m1 = motion_mod.normalized(est.pts1[est.inliers], intrinsics)
    m2 = motion_mod.normalized(est.pts2[est.inliers], intrinsics)
    s1, s2 = motion_mod.triangulate_depths(m1, m2, motion.R_cam2_cam1, motion.t_cam2_cam1_m)
    z = s1[(s1 > 0) & (s2 > 0) & np.isfinite(s1)]
    if z.size < motion_mod.MIN_INLIERS:
        raise ReconstructionError("the matched points do not lie in front of both cameras: motion unreliable")
    lo, hi = np.percentile(z, [1, 99])
    return float(lo * RANGE_MARGIN[0]), float(hi * RANGE_MARGIN[1])


def reconstruct(
    img1: np.ndarray,
    img2: np.ndarray,
    intrinsics: Intrinsics,
    motion: Motion | None = None,
    method: str = "sgbm",
    progress: Progress | None = None,
    *,
    depth_range_m: tuple[float, float] | None = None,
    baseline_m: float | None = None,
    measure: str = "report",
    intrinsics2: Intrinsics | None = None,
) -> Reconstruction:
    """Reconstruct the surface seen in ``img1`` (BGR or grey uint8) from the pair ``img1``, ``img2``.

    ``motion``: ``X_cam2 = R X_cam1 + t`` (metres), e.g. from the scope holder's kinematics; None estimates
    it from the images (scale then unknown unless ``baseline_m``). ``depth_range_m``: the search range in
    camera-1 depth (default 50-150 mm with a given motion, from the feature matches otherwise).
    ``measure`` picks the report method's correlation (``"report"`` or ``"zncc"``). ``progress(fraction,
    message)`` is called between stages. ``intrinsics2``: the second image's camera when it is not the
    first's (a stereo rig, :mod:`console.vision.stereo_calib`). Raises :class:`ReconstructionError` on input
    that cannot give a trustworthy surface."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    say = progress if progress is not None else (lambda _f, _m: None)
    t_start = time.perf_counter()
    timing: dict[str, float] = {}
    g1, g2 = (dense.to_gray(a) for a in check_images(img1, img2, intrinsics))
    _check_rig(img1, img2, intrinsics2, motion)
    textured = dense.texture_mask(g1) & intrinsics.fov_mask()
    tex_frac = float(textured.sum()) / max(int(intrinsics.fov_mask().sum()), 1)
    if tex_frac < MIN_TEXTURED_FRACTION:
        raise ReconstructionError(
            f"no texture: only {100 * tex_frac:.1f} % of the first image has texture to match (need >= "
            f"{100 * MIN_TEXTURED_FRACTION:.0f} %); the surface would be a guess"
        )
    stats: dict = {"method": method, "textured_fraction": tex_frac}
    if motion is None:
        say(0.05, "matching features")
        t0 = time.perf_counter()
        p1, p2 = motion_mod.detect_and_match(g1, g2, mask1=textured, mask2=dense.texture_mask(g2))
        say(0.2, f"estimating motion from {len(p1)} matches")
        est = motion_mod.estimate_motion(p1, p2, intrinsics)
        scale = 1.0 if baseline_m is None else float(baseline_m)
        used = est.motion.scaled(scale)
        scale_source = SCALE_UNKNOWN if baseline_m is None else SCALE_BASELINE
        dense.check_motion(used)
        if depth_range_m is None:
            depth_range_m = _depth_range_from_matches(est, intrinsics, used)
        stats["motion_estimate"] = est.stats
        timing["motion_s"] = time.perf_counter() - t0
    else:
        used = motion
        scale_source = SCALE_KINEMATICS
        if baseline_m is not None:
            raise ValueError("baseline_m only scales an estimated motion; scale the given motion instead")
        if depth_range_m is None:
            depth_range_m = dense.DEFAULT_DEPTH_RANGE_M
    near, far = depth_range_m
    if not 0 < near < far:
        raise ValueError(f"depth_range_m must be 0 < near < far, got {depth_range_m}")

    say(0.3, f"{method} stereo")
    t0 = time.perf_counter()
    if method == "sgbm":
        depth, dstats = dense.dense_depth(
            g1, g2, intrinsics, used, depth_range_m=depth_range_m, textured=textured, intrinsics2=intrinsics2
        )
        stats.update(dstats)
    else:
        cams = (intrinsics, intrinsics2)
        depth = _report_stereo(g1, g2, cams, used, depth_range_m, measure, textured, stats, say)
    timing["stereo_s"] = time.perf_counter() - t0

    valid = np.isfinite(depth)
    fov = intrinsics.fov_mask()
    density = float(valid[fov].mean())
    if density < MIN_VALID_FRACTION:
        raise ReconstructionError(
            f"no reliable matches: {100 * density:.2f} % of the field of view got a validated depth (texture "
            f"too weak, views too different, or the depth range {near:g}-{far:g} misses the scene)"
        )
    say(0.9, "point cloud")
    points, _ = depth_to_points(depth, intrinsics)
    colors = rgb_of(np.asarray(img1), valid)
    timing["total_s"] = time.perf_counter() - t_start
    stats.update(
        density=density,
        valid_pixels=int(valid.sum()),
        depth_range_m=[float(near), float(far)],
        baseline=used.baseline_m,
        scale_source=scale_source,
        timing=timing,
    )
    depth.setflags(write=False)
    valid.setflags(write=False)
    say(1.0, "done")
    return Reconstruction(
        depth,
        valid,
        points.astype(np.float32),
        colors,
        stats,
        scale_source,
        method,
        intrinsics,
        used,
        np.asarray(img1),
    )


def _check_rig(img1, img2, intrinsics2: Intrinsics | None, motion: Motion | None) -> None:
    """A second camera must fit the images, and a rig comes with the motion between its cameras."""
    if intrinsics2 is None:
        return
    check_images(img1, img2, intrinsics2)
    if motion is None:
        raise ValueError("a stereo rig's two cameras need the motion between them (its calibration)")


def _report_stereo(g1, g2, cams, used, depth_range_m, measure, textured, stats, say) -> np.ndarray:
    """Correlation stereo on the rectified pair, then interpolation of the validated (sparse) depths.
    ``cams``: the two cameras' intrinsics (the second None: the same camera)."""
    intrinsics, intrinsics2 = cams
    rect = dense.rectify(intrinsics, used, intrinsics2)
    r1, r2, cover1, cover2 = dense.rectify_images(rect, intrinsics, g1, g2, intrinsics2)
    d_lo, n = rect.disparity_range(depth_range_m)
    disp, _ = correlate.correlation_stereo(
        r1,
        r2,
        d_lo,
        d_lo + n,
        measure=measure,
        progress=lambda f: say(0.3 + 0.55 * f, "correlation band search"),
    )
    disp = dense.keep_covered(disp, cover1, cover2)
    dense.check_range_edges(disp, d_lo, d_lo + n, depth_range_m)
    depth = dense.disparity_to_depth(disp, rect, intrinsics, depth_range_m)
    unmasked = float(np.isfinite(depth)[intrinsics.fov_mask()].mean())
    depth[~textured] = np.nan
    measured = np.isfinite(depth)
    gap = max(2, round(intrinsics.width_px / 40))
    depth = correlate.interpolate_sparse(depth, textured, gap).astype(np.float32)
    stats.update(
        density_before_texture_mask=unmasked,
        measure=measure,
        measured_fraction=float(measured[intrinsics.fov_mask()].mean()),
        interpolated_fraction=float((np.isfinite(depth) & ~measured)[intrinsics.fov_mask()].mean()),
        disparity_range_px=[d_lo, d_lo + n],
    )
    return depth
