"""Synthetic laparoscope: tissue-like scenes with known depth, seen from a robot-held scope.

The tissue is a smooth height field ``z = h(x, y)`` in the fulcrum frame (z into the body), 60-110 mm from a
lens inserted 120 mm past the fulcrum, with a blotchy, low-contrast reddish albedo, a few vessels, a few
texture-free specular patches (wet tissue that saturates the sensor) and a few uniform matte ones. Each
pixel's ray is intersected with the height field (marching, then bisection); shading is Lambertian under the
scope's own light, which falls off as 1/r^2 (chapter 7: "low contrast", "tones of red", illumination
changing with the view), followed by a display gamma, sensor noise and the black outside of the circular
field of view. Deterministic for a seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from console.vision.camera import Intrinsics
from console.vision.pose import Motion, invert_T, transform_points
from console.vision.scope import ScopeHolder, ScopeJoints

#: The report's laparoscope: 68 degrees across the image diagonal.
FOV_DIAGONAL_DEG = 68.0
#: Radius of the circular field of view as a fraction of the half-diagonal: the black tube cuts the corners.
FOV_RADIUS_FRACTION = 0.9
#: The light's reference distance: a white, head-on patch this far from the lens reaches full scale.
LIGHT_REF_DISTANCE_M = 0.060
#: Ray marching step; the surfaces' slopes stay below 1, so no crossing is skipped at this step.
MARCH_STEP_M = 0.002
MARCH_RANGE_M = (0.030, 0.250)
BISECTION_STEPS = 15
DISPLAY_GAMMA = 1.0 / 2.2


@dataclass(frozen=True)
class TissueScene:
    """A tissue surface sampled on a square grid centred on the fulcrum's axis (fulcrum frame, metres)."""

    height_m: np.ndarray  # (N, N) float32: z of the surface at each texel
    albedo: np.ndarray  # (N, N, 3) float32 BGR reflectance in [0, 1]
    # (N, N, 4) float32, sampled together: slopes dz/dx, dz/dy, 1 inside the saturating (glare) patches,
    # 1 inside any texture-free patch (glare or uniform matte).
    aux: np.ndarray
    extent_m: float  # side of the square
    seed: int

    @property
    def specular(self) -> np.ndarray:
        return self.aux[..., 2]

    @property
    def texture_free(self) -> np.ndarray:
        return self.aux[..., 3]

    @property
    def texel_m(self) -> float:
        return self.extent_m / self.height_m.shape[0]

    def to_texel(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fulcrum-frame (x, y) to fractional texel (column, row) coordinates."""
        s = 1.0 / self.texel_m
        half = 0.5 * self.extent_m
        return (
            ((x_m + half) * s - 0.5).astype(np.float32, copy=False),
            ((y_m + half) * s - 0.5).astype(np.float32, copy=False),
        )


def _octave(rng: np.random.Generator, n: int, feature_texels: float) -> np.ndarray:
    """Unit-variance smooth noise with blobs about ``feature_texels`` across, on an (n, n) grid (made on a
    coarse grid and upsampled, so coarse octaves cost no more than fine ones)."""
    coarse = max(4, round(n / max(feature_texels / 3.0, 1.0)))
    noise: np.ndarray = rng.standard_normal((coarse, coarse)).astype(np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), 1.0, borderType=cv2.BORDER_REFLECT)
    up = cv2.resize(noise, (n, n), interpolation=cv2.INTER_CUBIC)
    return (up - up.mean()) / (up.std() + 1e-12)


def make_tissue(
    seed: int = 0, *, lens_depth_m: float = 0.12, extent_m: float = 0.22, texel_m: float = 1.4e-4
) -> TissueScene:
    """Organ-like surface 60-110 mm beyond a lens ``lens_depth_m`` past the fulcrum (fulcrum frame)."""
    rng = np.random.default_rng(seed)
    n = round(extent_m / texel_m)
    c = (np.arange(n) + 0.5) * texel_m - 0.5 * extent_m
    x, y = np.meshgrid(c, c)
    # A gently tilted floor with organ-like bulges towards the scope, then a soft clamp into the band.
    z = lens_depth_m + 0.120 + 0.06 * x * rng.uniform(-1, 1) + 0.06 * y * rng.uniform(-1, 1)
    for _ in range(7):
        cx, cy = rng.uniform(-0.06, 0.06, 2)
        sx, sy = rng.uniform(0.015, 0.040, 2)
        z -= rng.uniform(0.010, 0.035) * np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))
    z += 0.0015 * _octave(rng, n, 0.012 / texel_m)
    lo, hi = lens_depth_m + 0.061, lens_depth_m + 0.112
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    z = mid + half * np.tanh((z - mid) / half)
    height = z.astype(np.float32)

    albedo, aux = tissue_appearance(rng, height, texel_m)
    return TissueScene(height, albedo, aux, extent_m, seed)


def tissue_appearance(
    rng: np.random.Generator, height: np.ndarray, texel_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Albedo and the sampled extras (slopes, glare, texture-free) of tissue over the (n, n) ``height`` grid:
    blotchy and reddish with vessels, a few saturating wet patches and a few uniform matte ones."""
    n = height.shape[0]
    # Blotchy reddish albedo: octaves from 0.5 mm to 15 mm, stronger in green/blue (haemoglobin absorbs).
    blotch = 0.14 * _octave(rng, n, 0.015 / texel_m) + 0.09 * _octave(rng, n, 0.004 / texel_m)
    fine = 0.10 * _octave(rng, n, 0.0012 / texel_m) + 0.06 * _octave(rng, n, 0.0005 / texel_m)
    base_bgr = np.array([0.09, 0.11, 0.70], dtype=np.float32)
    gain_bgr = np.array([1.6, 1.6, 0.7], dtype=np.float32)
    albedo = base_bgr * (1.0 + (blotch + fine)[..., None] * gain_bgr)
    vessels: np.ndarray = np.zeros((n, n), np.float32)
    for _ in range(14):
        pts = np.cumsum(rng.normal(0, 0.006 / texel_m, (12, 2)), axis=0) + rng.uniform(0.3, 0.7, 2) * n
        cv2.polylines(
            vessels, [pts.astype(np.int32)], False, 1.0, max(1, round(0.0006 / texel_m)), cv2.LINE_AA
        )
    vessels = cv2.GaussianBlur(vessels, (0, 0), 0.0003 / texel_m)
    albedo *= 1.0 - 0.35 * np.clip(vessels, 0, 1)[..., None] * np.array([1.0, 1.0, 0.4], np.float32)

    def patches(count: int, semi_axes_m: tuple[float, float]) -> np.ndarray:
        mask = np.zeros((n, n), np.float32)
        for _ in range(count):
            centre = (rng.uniform(0.38, 0.62, 2) * n).astype(int)
            axes = (rng.uniform(*semi_axes_m, 2) / texel_m).astype(int)
            angle = float(rng.uniform(0, 180))
            cv2.ellipse(
                mask, (int(centre[0]), int(centre[1])), (int(axes[0]), int(axes[1])), angle, 0, 360, 1.0, -1
            )
        return mask

    specular = patches(5, (0.0015, 0.0035))
    # Matte texture-free patches (a pale, uniform film): not saturated, just nothing to match.
    matte = patches(3, (0.0025, 0.0045)) * (1.0 - specular)
    albedo = np.where(matte[..., None] > 0.5, np.array([0.16, 0.18, 0.62], np.float32), albedo)
    albedo = np.clip(albedo, 0.02, 1.0).astype(np.float32)
    hy, hx = np.gradient(height, texel_m)
    aux = np.dstack([hx, hy, specular, np.maximum(specular, matte)]).astype(np.float32)
    return albedo, aux


def _sample(grid: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear sample of ``grid`` (H, W[, C]) at flat texel coordinates (cv2.remap needs maps under 32k a
    side, so the flat arrays are folded into rows)."""
    n = u.size
    cols = 4096
    rows = -(-n // cols)
    pad = rows * cols - n
    mu = np.pad(u.ravel(), (0, pad)).reshape(rows, cols)
    mv = np.pad(v.ravel(), (0, pad)).reshape(rows, cols)
    out = cv2.remap(grid, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(rows * cols, *grid.shape[2:])[:n]


#: ``progress(fraction)`` of a long render, fraction in [0, 1].
Fraction = Callable[[float], None]


def cast_rays(
    scene: TissueScene, origin_m: np.ndarray, dirs: np.ndarray, progress: Fraction | None = None
) -> np.ndarray:
    """Ray parameter ``t`` of the first crossing of ``o + t d`` with the surface, NaN for no hit.
    ``dirs`` (N, 3) in the fulcrum frame; with camera rays of unit camera-z, ``t`` is the camera depth.
    ``progress`` is told after each march step the fraction of rays that found their crossing (or left the
    range): the march is nearly all of a render's time, so a job's progress moves through it."""
    ox, oy, oz = (float(v) for v in origin_m)
    dx, dy, dz = (np.ascontiguousarray(dirs[:, i], dtype=np.float32) for i in range(3))

    def f(t: np.ndarray, idx: np.ndarray) -> np.ndarray:
        t = t.astype(np.float32)
        u, v = scene.to_texel(ox + t * dx[idx], oy + t * dy[idx])
        return oz + t * dz[idx] - _sample(scene.height_m, u, v)

    n = len(dirs)
    t_hit = np.full(n, np.nan)
    lo = np.full(n, np.nan)
    # No crossing can come before the ray reaches the surface's shallowest z: start the march there.
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cur = np.where(dirs[:, 2] > 0, (float(scene.height_m.min()) - oz) / dirs[:, 2], np.inf)
    t_cur = np.clip(t_cur, MARCH_RANGE_M[0], np.inf)
    active = np.flatnonzero(t_cur < MARCH_RANGE_M[1])
    while active.size:
        if progress is not None:
            progress(0.9 * (1.0 - active.size / max(n, 1)))
        t_next = t_cur[active] + MARCH_STEP_M
        crossed = f(t_next, active) > 0
        lo[active[crossed]] = t_cur[active[crossed]]
        t_cur[active] = t_next
        active = active[~crossed & (t_next < MARCH_RANGE_M[1])]
    found = np.flatnonzero(np.isfinite(lo))
    a, b = lo[found], lo[found] + MARCH_STEP_M
    for _ in range(BISECTION_STEPS):
        m = 0.5 * (a + b)
        above = f(m, found) > 0
        b = np.where(above, m, b)
        a = np.where(above, a, m)
    t_hit[found] = 0.5 * (a + b)
    if progress is not None:
        progress(1.0)
    return t_hit


@dataclass(frozen=True)
class View:
    """One rendered laparoscope image with its ground truth (camera frame of this view)."""

    image: np.ndarray  # (H, W, 3) uint8 BGR
    depth_m: np.ndarray  # (H, W) float32 camera z, NaN outside the field of view or without a hit
    texture_free: np.ndarray  # (H, W) bool: whole pixel on a texture-free patch (glare or matte)
    glare: np.ndarray  # (H, W) bool: the saturated (specular) part of ``texture_free``
    T_fulcrum_cam: np.ndarray


def render_view(
    scene: TissueScene,
    intrinsics: Intrinsics,
    T_fulcrum_cam: np.ndarray,
    *,
    noise_seed: int = 0,
    supersample: int = 2,
    noise_dn: float = 1.2,
    progress: Fraction | None = None,
) -> View:
    """Ray-cast one view. Pixels are averaged over ``supersample``^2 rays (anti-aliasing the texture and the
    rim); depth is taken from the centre ray. ``progress``: see :func:`cast_rays`."""
    W, H, s = intrinsics.width_px, intrinsics.height_px, supersample
    offs = (np.arange(s) + 0.5) / s - 0.5
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    uu = np.broadcast_to(u[..., None, None] + offs[None, None, None, :], (H, W, s, s)).reshape(-1)
    vv = np.broadcast_to(v[..., None, None] + offs[None, None, :, None], (H, W, s, s)).reshape(-1)
    # Centre rays are appended so the ground-truth depth is exactly at each pixel's centre (one ray a pixel
    # is already the centre's: casting it twice would double a live frame's cost).
    separate_centres = s > 1
    if separate_centres:
        uu, vv = np.concatenate([uu, u.ravel()]), np.concatenate([vv, v.ravel()])
    rays_cam = np.stack(
        [
            (uu - intrinsics.cx_px) / intrinsics.fx_px,
            (vv - intrinsics.cy_px) / intrinsics.fy_px,
            np.ones_like(uu),
        ],
        -1,
    )
    R, o = T_fulcrum_cam[:3, :3], T_fulcrum_cam[:3, 3]
    dirs = rays_cam @ R.T
    t = cast_rays(scene, o, dirs, progress)
    hit = np.isfinite(t)
    P = o + np.where(hit, t, 0.0)[:, None] * dirs
    tu, tv = scene.to_texel(P[:, 0], P[:, 1])
    albedo = _sample(scene.albedo, tu, tv)
    aux = _sample(scene.aux, tu, tv)
    spec, flat = aux[:, 2], aux[:, 3]
    # Normal of z = h(x, y) facing the scope: (h_x, h_y, -1); the light sits at the lens.
    n = np.column_stack([aux[:, 0], aux[:, 1], -np.ones(len(tu), np.float32)])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    to_lens = o - P
    r = np.linalg.norm(to_lens, axis=1)
    cos_i = np.clip(np.einsum("ij,ij->i", n, to_lens) / np.maximum(r, 1e-9), 0.0, 1.0)
    radiance = albedo * (cos_i * (LIGHT_REF_DISTANCE_M / np.maximum(r, 1e-9)) ** 2)[:, None]
    radiance = np.where(spec[:, None] > 0.5, 4.0, radiance)  # wet patches saturate every channel
    radiance[~hit] = 0.0
    radius = intrinsics.fov_radius_px
    if radius is not None:
        inside = (uu - intrinsics.cx_px) ** 2 + (vv - intrinsics.cy_px) ** 2 <= radius**2
        radiance[~inside] = 0.0
    m = H * W * s * s
    lin = radiance[:m].reshape(H, W, s * s, 3).mean(2)
    img = 255.0 * np.clip(lin, 0.0, 1.0) ** DISPLAY_GAMMA
    rng = np.random.default_rng(noise_seed)
    img += rng.normal(0.0, 1.0, img.shape) * np.sqrt(noise_dn**2 + 0.004 * img)
    image = np.clip(np.rint(img), 0, 255).astype(np.uint8)

    depth = (t[m:] if separate_centres else t[:m]).reshape(H, W).astype(np.float32)
    flat_pix = flat[:m].reshape(H, W, s * s).min(2) > 0.5
    if radius is not None:
        depth[~intrinsics.fov_mask()] = np.nan
    flat_pix &= np.isfinite(depth)
    glare = (spec[:m].reshape(H, W, s * s).min(2) > 0.5) & flat_pix
    return View(image, depth, flat_pix, glare, np.asarray(T_fulcrum_cam, float))


@dataclass(frozen=True)
class SyntheticPair:
    """Two views of one scene by the scope holder, with everything needed to score a reconstruction."""

    view1: View
    view2: View
    intrinsics: Intrinsics
    motion: Motion  # X_cam2 = R X_cam1 + t, from the holder's kinematics
    joints1: ScopeJoints
    joints2: ScopeJoints
    covisible1: np.ndarray = field(repr=False)  # (H, W) bool: view-1 pixels seen, unoccluded, in view 2
    scene: TissueScene | None = field(default=None, repr=False)

    @property
    def image1(self) -> np.ndarray:
        return self.view1.image

    @property
    def image2(self) -> np.ndarray:
        return self.view2.image


def laparoscope_intrinsics(
    width_px: int = 640,
    height_px: int = 480,
    *,
    fov_deg: float = FOV_DIAGONAL_DEG,
    centre_offset_px: tuple[float, float] = (3.5, -2.0),
) -> Intrinsics:
    """The synthetic scope's camera: square pixels, 68 degrees diagonal, the optical centre a few pixels off
    the frame's middle (as a real scope's is), circular field of view centred on it."""
    cx = (width_px - 1) / 2.0 + centre_offset_px[0] * width_px / 640.0
    cy = (height_px - 1) / 2.0 + centre_offset_px[1] * width_px / 640.0
    radius = FOV_RADIUS_FRACTION * 0.5 * math.hypot(width_px, height_px)
    return Intrinsics.from_fov(
        width_px, height_px, math.radians(fov_deg), centre_px=(cx, cy), fov_radius_px=radius
    )


def covisible_mask(view1: View, view2: View, intrinsics: Intrinsics, tol_m: float = 5e-4) -> np.ndarray:
    """View-1 pixels whose surface point lands inside view 2's field of view and is the first hit there."""
    X1 = intrinsics.rays() * view1.depth_m[..., None]
    T_cam2_cam1 = invert_T(view2.T_fulcrum_cam) @ view1.T_fulcrum_cam
    X2 = transform_points(T_cam2_cam1, X1.reshape(-1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        u = intrinsics.fx_px * X2[:, 0] / X2[:, 2] + intrinsics.cx_px
        v = intrinsics.fy_px * X2[:, 1] / X2[:, 2] + intrinsics.cy_px
    ok = np.isfinite(u) & np.isfinite(v) & (X2[:, 2] > 0)
    ui, vi = np.rint(np.where(ok, u, -1)).astype(int), np.rint(np.where(ok, v, -1)).astype(int)
    ok &= (ui >= 0) & (ui < intrinsics.width_px) & (vi >= 0) & (vi < intrinsics.height_px)
    d2 = np.full(len(u), np.nan)
    d2[ok] = view2.depth_m[vi[ok], ui[ok]]
    with np.errstate(invalid="ignore"):
        ok &= np.abs(d2 - X2[:, 2]) < tol_m + 0.02 * X2[:, 2]
    return ok.reshape(view1.depth_m.shape)


def stereo_joints(
    baseline_m: float, insertion_m: float, *, roll_deg: float = 1.5, tilt_deg: float = 0.3
) -> tuple[ScopeJoints, ScopeJoints]:
    """The scope holder's two poses of a stereo pair about the scope at ``insertion_m`` on the fulcrum's
    axis: pivots mostly sideways (pan) with a little tilt and roll, the lens moving by exactly
    ``baseline_m`` (a chord of the pivot sphere)."""
    # Lens at d (sin pan cos tilt, -sin tilt, cos pan cos tilt): with pan = -+h and tilt = +-tau the chord
    # is 2 d sqrt(sin^2 h cos^2 tau + sin^2 tau).
    tau = 0.5 * math.radians(tilt_deg)
    chord = 0.5 * baseline_m / insertion_m
    if chord <= abs(math.sin(tau)) or chord >= 1.0:
        raise ValueError(
            f"baseline {baseline_m} m cannot be made with tilt {tilt_deg} deg at {insertion_m} m"
        )
    half = math.asin(math.sqrt(chord**2 - math.sin(tau) ** 2) / math.cos(tau))
    return ScopeJoints(-half, tau, insertion_m, 0.0), ScopeJoints(
        half, -tau, insertion_m, math.radians(roll_deg)
    )


def synthetic_pair(
    seed: int = 0,
    *,
    width_px: int = 640,
    height_px: int = 480,
    baseline_m: float = 0.010,
    insertion_m: float = 0.120,
    roll_deg: float = 1.5,
    tilt_deg: float = 0.3,
    supersample: int = 2,
    scene: TissueScene | None = None,
    holder: ScopeHolder | None = None,
    progress: Fraction | None = None,
) -> SyntheticPair:
    """Two views from the scope holder: the scope pivots about the fulcrum, mostly sideways (pan) with a
    little tilt and roll, so that the lens moves by exactly ``baseline_m`` (a chord of the pivot sphere).
    The pair is centred on the scope at ``insertion_m`` along the fulcrum's axis. ``progress(fraction)``
    follows the two renders (the first view is the first half)."""
    scene = scene if scene is not None else make_tissue(seed, lens_depth_m=insertion_m)
    holder = holder if holder is not None else ScopeHolder()
    intr = laparoscope_intrinsics(width_px, height_px)
    q1, q2 = stereo_joints(baseline_m, insertion_m, roll_deg=roll_deg, tilt_deg=tilt_deg)
    T1, T2 = holder.T_fulcrum_cam(q1), holder.T_fulcrum_cam(q2)
    say = progress if progress is not None else (lambda _f: None)
    v1 = render_view(scene, intr, T1, noise_seed=seed * 2 + 1, supersample=supersample,
                     progress=lambda f: say(0.5 * f))  # fmt: skip
    v2 = render_view(scene, intr, T2, noise_seed=seed * 2 + 2, supersample=supersample,
                     progress=lambda f: say(0.5 + 0.5 * f))  # fmt: skip
    return SyntheticPair(v1, v2, intr, Motion.from_poses(T1, T2), q1, q2, covisible_mask(v1, v2, intr), scene)
