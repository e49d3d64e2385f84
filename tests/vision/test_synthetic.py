"""The synthetic laparoscope: what it promises about its images and their ground truth."""

import math

import numpy as np
import pytest

from console.vision.pose import invert_T, transform_points
from console.vision.synthetic import laparoscope_intrinsics, render_view


def test_rendering_is_deterministic_for_a_seed(pair_small):
    again = render_view(pair_small.scene, pair_small.intrinsics, pair_small.view1.T_fulcrum_cam, noise_seed=3)
    once = render_view(pair_small.scene, pair_small.intrinsics, pair_small.view1.T_fulcrum_cam, noise_seed=3)
    np.testing.assert_array_equal(again.image, once.image)
    np.testing.assert_array_equal(again.depth_m, once.depth_m)


def test_tissue_lies_60_to_110_mm_from_the_lens(pair640):
    d = pair640.view1.depth_m
    assert 0.060 <= np.nanmin(d) and np.nanmax(d) <= 0.110
    assert np.nanmax(d) - np.nanmin(d) > 0.025  # organ-like relief, not a plane


def test_camera_is_the_reports_laparoscope():
    intr = laparoscope_intrinsics(640, 480)
    half_diag = math.hypot(640, 480) / 2
    assert math.degrees(2 * math.atan(half_diag / intr.fx_px)) == pytest.approx(68.0)
    assert intr.fov_radius_px < half_diag  # the scope's circle cuts the corners


def test_images_are_reddish_dark_outside_the_circle_and_lit_by_the_scope(pair640):
    img, d = pair640.image1.astype(float), pair640.view1.depth_m
    inside = pair640.intrinsics.fov_mask() & ~pair640.view1.texture_free
    b, g, r = (img[..., i][inside].mean() for i in range(3))
    assert r > 1.5 * g and r > 1.5 * b
    assert img[~pair640.intrinsics.fov_mask()].mean() < 3
    # 1/r^2 light from the lens: nearer tissue is brighter.
    grey = img.mean(2)[inside]
    assert np.corrcoef(grey, d[inside])[0, 1] < -0.3


def test_ground_truth_depths_agree_between_the_views(pair640):
    intr, v1, v2 = pair640.intrinsics, pair640.view1, pair640.view2
    seen = pair640.covisible1
    X1 = (intr.rays() * v1.depth_m[..., None])[seen]
    X2 = transform_points(invert_T(v2.T_fulcrum_cam) @ v1.T_fulcrum_cam, X1)
    u = np.rint(intr.fx_px * X2[:, 0] / X2[:, 2] + intr.cx_px).astype(int)
    v = np.rint(intr.fy_px * X2[:, 1] / X2[:, 2] + intr.cy_px).astype(int)
    # Depth of the same surface point seen from camera 2 (nearest pixel: ~0.1 mm on these slopes).
    assert np.median(np.abs(v2.depth_m[v, u] - X2[:, 2])) < 2e-4
    assert seen[intr.fov_mask()].mean() > 0.7


def test_the_pair_moves_the_lens_by_the_baseline(pair640):
    assert pair640.motion.baseline_m == pytest.approx(0.010, rel=0.02)
    lens1, lens2 = pair640.view1.T_fulcrum_cam[:3, 3], pair640.view2.T_fulcrum_cam[:3, 3]
    assert np.linalg.norm(lens1) == pytest.approx(np.linalg.norm(lens2))  # same insertion: a pivot
