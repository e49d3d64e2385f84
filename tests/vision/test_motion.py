"""Camera motion from the images: eight-point, Longuet-Higgins refinement (7.5), robustness to outliers."""

import math

import numpy as np
import pytest

from console.vision import ReconstructionError
from console.vision.dense import to_gray
from console.vision.motion import (
    decompose,
    detect_and_match,
    eight_point,
    estimate_motion,
    lh_cost,
    normalized,
    refine_lh,
    triangulate_depths,
)
from console.vision.pose import angle_between_rad, rotation_angle_rad


def errors_deg(R, t, truth):
    rot = math.degrees(rotation_angle_rad(R.T @ truth.R_cam2_cam1))
    trans = math.degrees(angle_between_rad(t, truth.t_cam2_cam1_m))
    return rot, trans


def projected_matches(pair, n, noise_px, rng):
    """Pixel matches of ``n`` random co-visible scene points, with Gaussian noise."""
    intr, m = pair.intrinsics, pair.motion
    idx = rng.choice(np.flatnonzero(pair.covisible1.ravel()), n, replace=False)
    v, u = np.divmod(idx, intr.width_px)
    X1 = intr.rays()[v, u] * pair.view1.depth_m.ravel()[idx][:, None]
    X2 = X1 @ m.R_cam2_cam1.T + m.t_cam2_cam1_m
    p1 = np.column_stack([u, v]).astype(float)
    p2 = X2[:, :2] / X2[:, 2:] * intr.fx_px + [intr.cx_px, intr.cy_px]
    return p1 + rng.normal(0, noise_px, p1.shape), p2 + rng.normal(0, noise_px, p2.shape)


@pytest.fixture(scope="module")
def sift_matches(pair640):
    return detect_and_match(to_gray(pair640.image1), to_gray(pair640.image2))


def test_eight_point_is_exact_without_noise(pair640):
    rng = np.random.default_rng(0)
    p1, p2 = projected_matches(pair640, 60, 0.0, rng)
    m1, m2 = normalized(p1, pair640.intrinsics), normalized(p2, pair640.intrinsics)
    R, t = decompose(eight_point(m1, m2), m1, m2)
    rot, trans = errors_deg(R, t, pair640.motion)
    assert rot < 1e-6 and trans < 1e-5
    assert lh_cost(R, t, m1, m2) < 1e-20


def test_longuet_higgins_refinement_improves_the_eight_point_estimate(pair640):
    rng = np.random.default_rng(3)
    better = 0
    for _ in range(8):
        p1, p2 = projected_matches(pair640, 40, 0.7, rng)
        m1, m2 = normalized(p1, pair640.intrinsics), normalized(p2, pair640.intrinsics)
        R8, t8 = decompose(eight_point(m1, m2), m1, m2)
        R, t = refine_lh(R8, t8, m1, m2)
        # The refinement works on the constraint set |q| = |t| = 1 and lowers the criterion (7.5) ...
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.norm(t) == pytest.approx(1.0)
        assert lh_cost(R, t, m1, m2) <= lh_cost(R8, t8, m1, m2) * (1 + 1e-9)
        # ... and on most trials lands closer to the true motion.
        better += sum(errors_deg(R, t, pair640.motion)) < sum(errors_deg(R8, t8, pair640.motion))
    assert better >= 6


def test_features_match_across_the_views(sift_matches):
    p1, p2 = sift_matches
    assert len(p1) == len(p2) >= 300


def test_motion_survives_twenty_percent_outliers(sift_matches, pair640):
    p1, p2 = sift_matches
    rng = np.random.default_rng(7)
    k = len(p1) // 4  # outliers = 20 % of all matches
    w, h = pair640.intrinsics.size
    q1 = np.vstack([p1, rng.uniform([0, 0], [w, h], (k, 2))])
    q2 = np.vstack([p2, rng.uniform([0, 0], [w, h], (k, 2))])
    est = estimate_motion(q1, q2, pair640.intrinsics)
    rot, trans = errors_deg(est.motion.R_cam2_cam1, est.motion.t_cam2_cam1_m, pair640.motion)
    assert rot <= 0.1
    assert trans <= 0.5
    assert est.motion.baseline_m == pytest.approx(1.0)  # the scale is not observable
    assert est.inliers[len(p1) :].mean() < 0.02


def test_pure_rotation_is_refused(pair_small, small_rolled_view):
    p1, p2 = detect_and_match(to_gray(pair_small.image1), to_gray(small_rolled_view.image))
    with pytest.raises(ReconstructionError, match="parallax"):
        estimate_motion(p1, p2, pair_small.intrinsics)


def test_too_few_matches_are_refused(pair640):
    with pytest.raises(ReconstructionError, match="matches"):
        estimate_motion(np.zeros((5, 2)), np.zeros((5, 2)), pair640.intrinsics)


def test_triangulation_recovers_the_depths(pair640):
    rng = np.random.default_rng(11)
    intr, m = pair640.intrinsics, pair640.motion
    p1, p2 = projected_matches(pair640, 200, 0.0, rng)
    s1, s2 = triangulate_depths(normalized(p1, intr), normalized(p2, intr), m.R_cam2_cam1, m.t_cam2_cam1_m)
    u, v = p1.astype(int).T
    np.testing.assert_allclose(s1, pair640.view1.depth_m[v, u], rtol=1e-5)
    assert np.all(s2 > 0)
