"""Camera motion from two uncalibrated-motion images (report section 7.1, "Recovering Camera Motion"):
automatic correspondences (SIFT + ratio test + a robust estimator, instead of the report's hand-picked
points), the eight-point algorithm, then the Longuet-Higgins criterion (7.5) minimised over a unit
quaternion and a unit translation.

Convention: ``m1``, ``m2`` are normalised image coordinates ``K^-1 [u, v, 1]`` (N, 3) in cameras 1 and 2;
``X2 = R X1 + t`` so ``m2 . (t^ R m1) = 0`` (eq. 7.5 with the report's ``m = m2``, ``m' = m1``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from console.vision.camera import Intrinsics
from console.vision.errors import ReconstructionError
from console.vision.pose import Motion

#: Lowe's ratio test: a match is kept when its best descriptor distance is this much below the second best.
RATIO_TEST = 0.8
#: Fewer robust inliers than this and the motion is not trusted (8 is the algebraic minimum).
MIN_INLIERS = 20
#: Inlier threshold of the robust estimator, in pixels (Sampson distance).
RANSAC_THRESHOLD_PX = 1.0
#: If a homography explains this fraction of the essential-matrix inliers, the views differ by a rotation
#: only (or the scene is a plane): the eight-point algorithm is degenerate and depth is not observable.
HOMOGRAPHY_DEGENERATE_FRACTION = 0.9
#: Median rotation-compensated parallax below this (pixels) means there is no baseline to speak of.
MIN_PARALLAX_PX = 1.0


def skew(v: np.ndarray) -> np.ndarray:
    """``v^`` with ``v^ w = v x w``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def normalized(pts_px: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Pixels (N, 2) to normalised coordinates ``K^-1 [u, v, 1]`` (N, 3) (report eq. 7.4)."""
    pts = np.asarray(pts_px, float)
    return np.column_stack(
        [
            (pts[:, 0] - intrinsics.cx_px) / intrinsics.fx_px,
            (pts[:, 1] - intrinsics.cy_px) / intrinsics.fy_px,
            np.ones(len(pts)),
        ]
    )


def detect_and_match(
    gray1: np.ndarray,
    gray2: np.ndarray,
    *,
    max_features: int = 4000,
    mask1: np.ndarray | None = None,
    mask2: np.ndarray | None = None,
):
    """SIFT keypoints matched both ways with Lowe's ratio test: pixel coordinates ``(pts1, pts2)`` (N, 2).
    The contrast threshold is low because tissue images are (chapter 7: "low contrast")."""
    sift = cv2.SIFT.create(nfeatures=max_features, contrastThreshold=0.01)
    m1 = None if mask1 is None else mask1.astype(np.uint8) * 255
    m2 = None if mask2 is None else mask2.astype(np.uint8) * 255
    k1, d1 = sift.detectAndCompute(gray1, m1)
    k2, d2 = sift.detectAndCompute(gray2, m2)
    if d1 is None or d2 is None or len(k1) < 8 or len(k2) < 8:
        return np.zeros((0, 2)), np.zeros((0, 2))
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    fwd = matcher.knnMatch(d1, d2, k=2)
    bwd = {m[0].queryIdx: m[0].trainIdx for m in matcher.knnMatch(d2, d1, k=2) if len(m) == 2}
    pairs = [
        (m[0].queryIdx, m[0].trainIdx)
        for m in fwd
        if len(m) == 2
        and m[0].distance < RATIO_TEST * m[1].distance
        and bwd.get(m[0].trainIdx) == m[0].queryIdx
    ]
    if not pairs:
        return np.zeros((0, 2)), np.zeros((0, 2))
    i1, i2 = np.array(pairs).T
    p1 = np.array([k.pt for k in k1])[i1]
    p2 = np.array([k.pt for k in k2])[i2]
    return p1, p2


def eight_point(m1: np.ndarray, m2: np.ndarray) -> np.ndarray:
    """Essential matrix by the eight-point algorithm (Longuet-Higgins 1981, with Hartley's normalisation):
    least squares for ``m2^T E m1 = 0``, then projection onto essential matrices (singular values 1, 1, 0)."""
    if len(m1) < 8:
        raise ReconstructionError(f"the eight-point algorithm needs at least 8 matches, got {len(m1)}")

    def conditioner(m: np.ndarray) -> np.ndarray:
        c = m[:, :2].mean(0)
        s = math.sqrt(2.0) / max(np.mean(np.linalg.norm(m[:, :2] - c, axis=1)), 1e-12)
        return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])

    T1, T2 = conditioner(m1), conditioner(m2)
    a, b = m1 @ T1.T, m2 @ T2.T
    A = (b[:, :, None] * a[:, None, :]).reshape(len(a), 9)
    _, _, vt = np.linalg.svd(A)
    E = T2.T @ vt[-1].reshape(3, 3) @ T1
    u, _, vt = np.linalg.svd(E)
    return u @ np.diag([1.0, 1.0, 0.0]) @ vt


def triangulate_depths(m1: np.ndarray, m2: np.ndarray, R: np.ndarray, t: np.ndarray):
    """Depths ``(s1, s2)`` with ``s2 m2 = R (s1 m1) + t`` in the least-squares sense (midpoint method)."""
    a = m1 @ R.T  # R m1
    # Solve [-a, m2] [s1, s2]^T = t per point (2 unknowns, 3 equations): normal equations in closed form.
    aa = np.einsum("ij,ij->i", a, a)
    bb = np.einsum("ij,ij->i", m2, m2)
    ab = np.einsum("ij,ij->i", a, m2)
    at = a @ t
    bt = m2 @ t
    det = aa * bb - ab * ab
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = (-bb * at + ab * bt) / det
        s2 = (-ab * at + aa * bt) / det
    return s1, s2


def decompose(E: np.ndarray, m1: np.ndarray, m2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The one of the four ``(R, t)`` factorisations of ``E = t^ R`` that puts most points in front of both
    cameras (``|t| = 1``)."""
    R_a, R_b, t = cv2.decomposeEssentialMat(E)
    best, best_count = None, -1
    for R in (R_a, R_b):
        for tt in (t.ravel(), -t.ravel()):
            s1, s2 = triangulate_depths(m1, m2, R, tt)
            count = int(np.sum((s1 > 0) & (s2 > 0)))
            if count > best_count:
                best, best_count = (R, tt / np.linalg.norm(tt)), count
    assert best is not None  # the first of the four candidates is always taken
    return best


def lh_residuals(R: np.ndarray, t: np.ndarray, m1: np.ndarray, m2: np.ndarray) -> np.ndarray:
    """Terms of the Longuet-Higgins criterion (eq. 7.5): ``m2_i . (t^ R m1_i)``."""
    return np.einsum("ij,ij->i", m2, np.cross(t, m1 @ R.T))


def sampson_residuals(R: np.ndarray, t: np.ndarray, m1: np.ndarray, m2: np.ndarray) -> np.ndarray:
    """The LH terms (7.5) divided by their gradient with respect to the image coordinates (Sampson's
    first-order distance, in normalised units): the same zero set, but each term weighted as a distance, so
    points near the epipoles or far off-axis no longer pull harder than the rest."""
    E = skew(t) @ R
    Em1 = m1 @ E.T
    Etm2 = m2 @ E
    g = np.sqrt(Em1[:, 0] ** 2 + Em1[:, 1] ** 2 + Etm2[:, 0] ** 2 + Etm2[:, 1] ** 2)
    return np.einsum("ij,ij->i", m2, Em1) / np.maximum(g, 1e-12)


def lh_cost(R: np.ndarray, t: np.ndarray, m1: np.ndarray, m2: np.ndarray) -> float:
    """``LH(R, t) = sum_i (m2_i . (t^ R m1_i))^2`` (eq. 7.5) at unit ``t``."""
    return float(np.sum(lh_residuals(R, t / np.linalg.norm(t), m1, m2) ** 2))


def refine_lh(
    R0: np.ndarray,
    t0: np.ndarray,
    m1: np.ndarray,
    m2: np.ndarray,
    *,
    weighted: bool = False,
    robust_scale: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Minimise eq. (7.5) over a quaternion ``q`` (wxyz) and translation ``t`` subject to ``|q| = |t| = 1``
    (report section 7.1). The constraints enter as two extra residuals ``|q|^2 - 1``, ``|t|^2 - 1`` and the
    criterion is evaluated at the normalised ``q``, ``t``, so the minimiser lies on the constraint set.
    ``weighted=True`` minimises the Sampson-weighted terms (:func:`sampson_residuals`) instead;
    ``robust_scale`` (normalised units) replaces the squares by a Cauchy loss of that scale, so the few
    outliers a robust estimator lets through cannot pull the solution."""
    terms = sampson_residuals if weighted else lh_residuals
    q0 = Rotation.from_matrix(R0).as_quat(scalar_first=True)
    t0 = t0 / np.linalg.norm(t0)
    scale = 1.0 / math.sqrt(len(m1))

    def residuals(x: np.ndarray) -> np.ndarray:
        q, t = x[:4], x[4:]
        R = Rotation.from_quat(q / np.linalg.norm(q), scalar_first=True).as_matrix()
        r = terms(R, t / np.linalg.norm(t), m1, m2)
        return np.concatenate([r, [scale * (q @ q - 1.0), scale * (t @ t - 1.0)]])

    x0 = np.concatenate([q0, t0])
    if robust_scale is None:
        sol = least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12)
    else:
        sol = least_squares(
            residuals, x0, method="trf", loss="cauchy", f_scale=robust_scale, xtol=1e-12, ftol=1e-12
        )
    q, t = sol.x[:4], sol.x[4:]
    R = Rotation.from_quat(q / np.linalg.norm(q), scalar_first=True).as_matrix()
    return R, t / np.linalg.norm(t)


@dataclass(frozen=True)
class MotionEstimate:
    """Estimated motion (``|t| = 1``: the scale is not observable from images) and its evidence."""

    motion: Motion
    inliers: np.ndarray  # (N,) bool over the matches
    pts1: np.ndarray
    pts2: np.ndarray
    stats: dict


def estimate_motion(
    pts1: np.ndarray, pts2: np.ndarray, intrinsics: Intrinsics, *, seed: int = 0
) -> MotionEstimate:
    """Relative motion from pixel matches with outliers: a robust essential matrix (OpenCV's USAC/MAGSAC++)
    picks the inliers, then the report's steps on them: eight-point, decomposition, LH refinement (7.5).

    Raises :class:`ReconstructionError` for too few matches, or a motion without parallax (pure rotation;
    a homography explains the matches as well as the epipolar geometry)."""
    pts1, pts2 = np.asarray(pts1, float), np.asarray(pts2, float)
    if len(pts1) < MIN_INLIERS:
        raise ReconstructionError(
            f"only {len(pts1)} feature matches between the images (need >= {MIN_INLIERS}): too little "
            "texture or too little overlap to estimate the camera motion; give the motion from the robot"
        )
    cv2.setRNGSeed(seed)
    E_cv, mask = cv2.findEssentialMat(
        pts1, pts2, intrinsics.K, method=cv2.USAC_MAGSAC, prob=0.9999, threshold=RANSAC_THRESHOLD_PX
    )
    if E_cv is None or mask is None or int(mask.sum()) < MIN_INLIERS:
        raise ReconstructionError("no consistent epipolar geometry among the matches (too few inliers)")
    inl = mask.ravel().astype(bool)
    n_inl = int(inl.sum())
    _, hmask = cv2.findHomography(pts1[inl], pts2[inl], cv2.USAC_MAGSAC, RANSAC_THRESHOLD_PX)
    h_frac = float(hmask.sum()) / n_inl if hmask is not None else 0.0
    m1, m2 = normalized(pts1[inl], intrinsics), normalized(pts2[inl], intrinsics)
    E8 = eight_point(m1, m2)
    R8, t8 = decompose(E8, m1, m2)
    R_lh, t_lh = refine_lh(R8, t8, m1, m2)
    # Final polish on Sampson-weighted terms with a Cauchy loss of a third of the inlier threshold.
    R, t = refine_lh(
        R_lh, t_lh, m1, m2, weighted=True, robust_scale=RANSAC_THRESHOLD_PX / 3 / intrinsics.fx_px
    )
    # Parallax left after undoing the rotation: zero for a pure rotation, whatever the scene.
    rot = m1 @ R.T
    rot = rot[:, :2] / rot[:, 2:3]
    parallax_px = float(np.median(np.linalg.norm((m2[:, :2] / m2[:, 2:3] - rot) * intrinsics.fx_px, axis=1)))
    if parallax_px < MIN_PARALLAX_PX or h_frac >= HOMOGRAPHY_DEGENERATE_FRACTION:
        raise ReconstructionError(
            f"no parallax between the views (median {parallax_px:.2f} px after removing the rotation; a "
            f"homography explains {100 * h_frac:.0f} % of the matches): the camera only rotated, or the "
            "scene is flat; depth cannot be recovered. Move the scope sideways between the images"
        )
    stats = {
        "matches": len(pts1),
        "inliers": n_inl,
        "homography_fraction": h_frac,
        "parallax_px": parallax_px,
        "lh_cost_eight_point": lh_cost(R8, t8, m1, m2),
        "lh_cost_refined": lh_cost(R_lh, t_lh, m1, m2),
    }
    return MotionEstimate(Motion(R, t), inl, pts1, pts2, stats)
