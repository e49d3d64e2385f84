"""The robot-held scope's picture of the site: the tissue and the instrument's shaft, from one snapshot.

The tissue is ray-cast by the synthetic laparoscope (:func:`console.vision.synthetic.render_view`, one ray
a pixel, a fixed noise seed: the same pose gives the same picture); the instrument is drawn over it as a
grey capsule of :data:`SHAFT_RADIUS_M` from the fulcrum (the fulcrum frame's origin, where the shaft
enters the body) to the slave's tool tip, lit by the scope's own light as the tissue is, its edges
anti-aliased over :data:`SHAFT_SUPERSAMPLE`^2 rays a pixel. Pure math: the pose, field of view and tip come
in as arrays and numbers (:func:`frame_inputs` reads them from a snapshot).

References: report chapter 7 (the 4-DOF scope holder, a 68-degree laparoscope, the light at the lens).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from console.kinematics.se3 import matrix_from_wxyz
from console.vision.camera import Intrinsics
from console.vision.pose import Motion
from console.vision.scope import ScopeJoints
from console.vision.synthetic import (
    DISPLAY_GAMMA,
    LIGHT_REF_DISTANCE_M,
    Fraction,
    SyntheticPair,
    TissueScene,
    covisible_mask,
    laparoscope_intrinsics,
    render_view,
)

#: The instrument's shaft: 5 mm across, as laparoscopic instruments are.
SHAFT_RADIUS_M = 0.0025
#: Its reflectance (BGR): a matte steel grey.
SHAFT_ALBEDO_BGR = (0.55, 0.55, 0.58)
#: Rays a pixel, per side, that the shaft's edges are averaged over (the tissue gets one: the frame is live).
SHAFT_SUPERSAMPLE = 2
#: The shaft's part nearer the lens than this (m) is not searched for in the picture (it is behind it).
FOOTPRINT_NEAR_M = 0.002
#: The frame's sensor noise seed: fixed, so that a pose has one picture (tests compare frames exactly).
NOISE_SEED = 0


@dataclass(frozen=True)
class FrameInputs:
    """What one scope frame shows, read from a snapshot (fulcrum frame, metres)."""

    T_fulcrum_cam: np.ndarray  # (4, 4), OpenCV camera axes
    fov_deg: float  # diagonal
    p_fulcrum_tip_m: np.ndarray | None  # (3,), None: no instrument drawn


def frame_inputs(snap: dict) -> FrameInputs:
    """The scope's pose and field of view and the slave's measured tip in ``snap`` (ValueError without a
    camera arm)."""
    camera = snap.get("camera")
    if not camera:
        raise ValueError("this loop has no camera arm: there is no scope to see through")
    T = np.eye(4)
    T[:3, :3] = matrix_from_wxyz(camera["pose"]["wxyz"])
    T[:3, 3] = camera["pose"]["position_m"]
    tip = ((snap.get("slave") or {}).get("pose") or {}).get("position_m")
    return FrameInputs(T, float(camera["fov_deg"]), None if tip is None else np.asarray(tip, float))


def capsule_depth(
    origin_m: np.ndarray, dirs: np.ndarray, p0_m: np.ndarray, p1_m: np.ndarray, radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameter ``t`` of the first hit of ``o + t d`` with the capsule of ``radius_m`` around the
    segment ``p0 -> p1`` whose ``p1`` end is rounded (the ``p0`` end is open: it is outside the body), and
    the unit outward normal there; ``t`` is inf and the normal 0 for a miss. ``dirs`` (N, 3)."""
    assert dirs.ndim == 2 and dirs.shape[1] == 3, f"dirs shape should be (N, 3), got {dirs.shape}"
    o, p0, p1 = (np.asarray(v, float) for v in (origin_m, p0_m, p1_m))
    length = float(np.linalg.norm(p1 - p0))
    n = len(dirs)
    t = np.full(n, np.inf)
    if length <= 0.0:
        return t, np.zeros((n, 3))
    a = (p1 - p0) / length
    w = o - p0
    d_perp = dirs - np.outer(dirs @ a, a)
    w_perp = w - (w @ a) * a
    A = np.einsum("ij,ij->i", d_perp, d_perp)
    B = 2.0 * d_perp @ w_perp
    C = float(w_perp @ w_perp) - radius_m**2
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-B - np.sqrt(B * B - 4.0 * A * C)) / (2.0 * A)
        along = (w @ a) + t_side * (dirs @ a)
    side = np.isfinite(t_side) & (t_side > 0) & (along >= 0.0) & (along <= length) & (C > 0)
    t[side] = t_side[side]
    # The rounded end: a sphere at the tip.
    q = o - p1
    b = dirs @ q
    dd = np.einsum("ij,ij->i", dirs, dirs)
    with np.errstate(invalid="ignore"):
        t_cap = (-b - np.sqrt(b * b - dd * (float(q @ q) - radius_m**2))) / dd
    cap = np.isfinite(t_cap) & (t_cap > 0) & (t_cap < t)
    t[cap] = t_cap[cap]
    P = o + np.where(np.isfinite(t), t, 0.0)[:, None] * dirs
    rel = P - p0
    normal = np.where(cap[:, None], P - p1, rel - np.outer(rel @ a, a))
    norm = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(np.isfinite(t)[:, None], normal / np.maximum(norm, 1e-12), 0.0)
    return t, normal


def _rays(intrinsics: Intrinsics, T_fulcrum_cam: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Fulcrum-frame directions of the camera rays through pixels ``(u, v)``, of unit camera z."""
    i = intrinsics
    rays = np.stack([(u - i.cx_px) / i.fx_px, (v - i.cy_px) / i.fy_px, np.ones_like(u)], -1)
    return rays @ T_fulcrum_cam[:3, :3].T


def shaft_footprint(
    intrinsics: Intrinsics, T_fulcrum_cam: np.ndarray, p_fulcrum_tip_m: np.ndarray, radius_m: float
) -> np.ndarray:
    """(H, W) bool: a conservative cover of the pixels the shaft (fulcrum to tip, ``radius_m``) can touch,
    drawn as discs around points along its part in front of the lens, each a sphere's image widened for
    the view's edges (where a sphere's image is stretched, by up to 1/cos^2 of the angle off the axis)."""
    i = intrinsics
    mask = np.zeros((i.height_px, i.width_px), np.uint8)
    R, o = T_fulcrum_cam[:3, :3], T_fulcrum_cam[:3, 3]
    a_cam, b_cam = R.T @ (np.zeros(3) - o), R.T @ (np.asarray(p_fulcrum_tip_m, float) - o)
    za, zb = float(a_cam[2]), float(b_cam[2])
    if max(za, zb) < FOOTPRINT_NEAR_M:
        return mask.astype(bool)
    # The part of the segment at camera z >= the near distance (the rest is behind the lens, or so close
    # that it covers the view: its discs are then as large as the image anyway).
    lo, hi = 0.0, 1.0
    if za < FOOTPRINT_NEAR_M:
        lo = (FOOTPRINT_NEAR_M - za) / (zb - za)
    if zb < FOOTPRINT_NEAR_M:
        hi = (FOOTPRINT_NEAR_M - za) / (zb - za)
    length_m = float(np.linalg.norm(b_cam - a_cam)) * (hi - lo)
    n = max(2, int(np.ceil(length_m / radius_m)) + 1)
    points = a_cam + np.linspace(lo, hi, n)[:, None] * (b_cam - a_cam)
    rho_m = radius_m + 0.5 * length_m / (n - 1)  # spheres this large, this close, cover the capsule
    f = max(i.fx_px, i.fy_px)
    half_fov = np.arctan(0.5 * np.hypot(i.width_px, i.height_px) / min(i.fx_px, i.fy_px))
    stretch = 1.0 / np.cos(min(float(half_fov), np.radians(60.0))) ** 2
    lim = 4 * max(i.width_px, i.height_px)
    for x, y, z in points:
        u = float(np.clip(i.fx_px * x / z + i.cx_px, -lim, lim))
        v = float(np.clip(i.fy_px * y / z + i.cy_px, -lim, lim))
        r_px = min(stretch * f * rho_m / z + 2.0, 2.0 * lim)
        cv2.circle(mask, (round(u), round(v)), int(np.ceil(r_px)), 1, -1)
    return mask.astype(bool)


def draw_shaft(
    image: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    T_fulcrum_cam: np.ndarray,
    p_fulcrum_tip_m: np.ndarray,
    radius_m: float = SHAFT_RADIUS_M,
) -> np.ndarray:
    """``image`` (H, W, 3 uint8 BGR) with the shaft from the fulcrum to the tip drawn where it is nearer
    than the tissue (``depth_m``, camera z, NaN: nothing), inside the circular field of view."""
    H, W = depth_m.shape
    assert image.shape == (H, W, 3), f"image shape should be ({H}, {W}, 3), got {image.shape}"
    i, o, tip = intrinsics, T_fulcrum_cam[:3, 3], np.asarray(p_fulcrum_tip_m, float)
    # Only pixels inside the shaft's projected footprint can have a sub-pixel ray hit it: the supersampling
    # is spent on them alone.
    footprint = shaft_footprint(i, T_fulcrum_cam, tip, radius_m)
    if i.fov_radius_px is not None:
        footprint &= i.fov_mask()
    pix = np.flatnonzero(footprint)
    v, u = np.divmod(pix, W)
    if not pix.size:
        return image
    s = SHAFT_SUPERSAMPLE
    offs = (np.arange(s) + 0.5) / s - 0.5
    uu = (u[:, None, None] + offs[None, None, :]).repeat(s, 1).reshape(-1)
    vv = (v[:, None, None] + offs[None, :, None]).repeat(s, 2).reshape(-1)
    dirs = _rays(i, T_fulcrum_cam, uu, vv)
    # Camera rays of unit camera z: t is the camera depth, comparable with the tissue's.
    t, normal = capsule_depth(o, dirs, np.zeros(3), tip, radius_m)
    tissue = np.where(np.isfinite(depth_m), depth_m, np.inf).reshape(-1)[pix].repeat(s * s)
    hit = t < tissue
    P = o + np.where(hit, t, 0.0)[:, None] * dirs
    to_lens = o - P
    r = np.maximum(np.linalg.norm(to_lens, axis=1), 1e-9)
    cos_i = np.clip(np.einsum("ij,ij->i", normal, to_lens) / r, 0.0, 1.0)
    radiance = np.asarray(SHAFT_ALBEDO_BGR) * (cos_i * (LIGHT_REF_DISTANCE_M / r) ** 2)[:, None]
    shaft = np.where(hit[:, None], 255.0 * np.clip(radiance, 0.0, 1.0) ** DISPLAY_GAMMA, 0.0)
    hits = hit.reshape(-1, s * s).sum(1)
    coverage = (hits / (s * s))[:, None]
    colour = shaft.reshape(-1, s * s, 3).sum(1) / np.maximum(hits, 1)[:, None]
    out = image.reshape(-1, 3).copy()
    out[pix] = np.clip(np.rint((1.0 - coverage) * out[pix] + coverage * colour), 0, 255).astype(np.uint8)
    return out.reshape(H, W, 3)


def render_frame(scene: TissueScene, frame: FrameInputs, size_px: tuple[int, int]) -> np.ndarray:
    """The scope's picture (H, W, 3 uint8 BGR) of ``scene`` and the instrument as ``frame`` has them."""
    width_px, height_px = size_px
    intr = laparoscope_intrinsics(width_px, height_px, fov_deg=frame.fov_deg)
    view = render_view(scene, intr, frame.T_fulcrum_cam, noise_seed=NOISE_SEED, supersample=1)
    if frame.p_fulcrum_tip_m is None:
        return view.image
    return draw_shaft(view.image, view.depth_m, intr, frame.T_fulcrum_cam, frame.p_fulcrum_tip_m)


def scope_pair(
    scene: TissueScene,
    poses: tuple[np.ndarray, np.ndarray],
    joints: tuple[ScopeJoints, ScopeJoints],
    size_px: tuple[int, int],
    *,
    fov_deg: float,
    seed: int = 0,
    progress: Fraction | None = None,
) -> SyntheticPair:
    """Two views of the tissue alone (a stereo pair must not match the instrument as tissue) from the scope
    at ``poses`` (``T_fulcrum_cam`` each, the holder's FK of ``joints``), anti-aliased as the synthetic
    pairs are; the motion between them is the kinematics' (report 7.1: "camera motion would be known up to
    the accuracy of the manipulator"). ``progress(fraction)`` follows the two renders."""
    T1, T2 = (np.asarray(T, float) for T in poses)
    intr = laparoscope_intrinsics(*size_px, fov_deg=fov_deg)
    say = progress if progress is not None else (lambda _f: None)
    v1 = render_view(scene, intr, T1, noise_seed=2 * seed + 1, progress=lambda f: say(0.5 * f))
    v2 = render_view(scene, intr, T2, noise_seed=2 * seed + 2, progress=lambda f: say(0.5 + 0.5 * f))
    covisible = covisible_mask(v1, v2, intr)
    return SyntheticPair(v1, v2, intr, Motion.from_poses(T1, T2), joints[0], joints[1], covisible, scene)
