"""The calibrated, robot-held laparoscope: accuracy on synthetic tissue, left-right validation, texture-free
regions, the kinematic scale, and the matcher on a real Middlebury pair."""

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from console.vision import Motion, ScopeHolder, ScopeJoints, reconstruct
from console.vision.dense import (
    disparity_to_depth,
    keep_covered,
    match_rectified,
    rectify,
    rectify_images,
    texture_mask,
    to_gray,
)
from console.vision.synthetic import laparoscope_intrinsics, render_view


@pytest.fixture(scope="module")
def rec640(pair640):
    return reconstruct(pair640.image1, pair640.image2, pair640.intrinsics, pair640.motion, method="sgbm")


def depth_errors_mm(depth_m, gt_m):
    both = np.isfinite(depth_m) & np.isfinite(gt_m)
    return 1e3 * np.abs(depth_m - gt_m)[both]


def test_depth_is_accurate_on_synthetic_tissue(rec640, pair640):
    err = depth_errors_mm(rec640.depth_m, pair640.view1.depth_m)
    assert err.mean() <= 1.0
    assert np.percentile(err, 95) <= 2.5


def test_density_covers_what_both_views_see(rec640, pair640):
    # Density over the pixels a two-view method can reconstruct: inside the field of view and seen by the
    # second camera (the scope's pivot takes ~20 % of the first view out of the second).
    seen = pair640.covisible1 & pair640.intrinsics.fov_mask()
    assert rec640.valid[seen].mean() >= 0.70
    assert rec640.density >= 0.70  # and over the whole circular field of view


def test_scale_comes_from_the_kinematic_baseline(rec640, pair640):
    longer = reconstruct(
        pair640.image1, pair640.image2, pair640.intrinsics, pair640.motion.scaled(1.1), method="sgbm"
    )
    both = rec640.valid & longer.valid
    ratio = np.median(longer.depth_m[both] / rec640.depth_m[both])
    assert ratio == pytest.approx(1.1, rel=0.01)
    # ... so a 10 % baseline error is a 10 % depth error against the truth.
    rel = np.nanmedian(longer.depth_m / pair640.view1.depth_m)
    assert rel == pytest.approx(1.1, rel=0.01)
    assert "motion given" in rec640.scale_source


def test_texture_free_patches_are_invalid(rec640, pair640):
    view = pair640.view1
    # Texture-free pixels: a 9x9 matching window wholly inside a glare or uniform matte patch.
    free = cv2.erode(view.texture_free.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    free &= pair640.covisible1
    matte = free & ~view.glare
    assert matte.sum() > 500 and (free & view.glare).sum() > 500  # the scene has both kinds
    assert (~rec640.valid[free]).mean() >= 0.95
    assert (~rec640.valid[matte]).mean() >= 0.95
    # Saturated glare is refused right up to its rim.
    assert (~rec640.valid[view.glare]).mean() >= 0.95


def _rectified_truth(pair):
    """Ground-truth disparity on rectified grid 1, and which rectified pixels are textured and co-visible."""
    intr, rect = pair.intrinsics, rectify(pair.intrinsics, pair.motion)
    w, h = intr.size
    v, u = np.mgrid[0:h, 0:w].astype(float)
    p = np.stack([u, v, np.ones_like(u)], -1)
    # Rectified pixel -> original camera-1 pixel: K R^T K_rect^-1.
    H = intr.K @ rect.R_rect1_cam1.T @ np.linalg.inv(rect.K_rect1)
    q = p @ H.T
    uo, vo = q[..., 0] / q[..., 2], q[..., 1] / q[..., 2]
    ui, vi = np.rint(uo).astype(int), np.rint(vo).astype(int)
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    ui, vi = np.clip(ui, 0, w - 1), np.clip(vi, 0, h - 1)
    z1 = np.where(inside, pair.view1.depth_m[vi, ui], np.nan)
    ray = np.stack([(uo - intr.cx_px) / intr.fx_px, (vo - intr.cy_px) / intr.fy_px, np.ones_like(uo)], -1)
    # The ray through the sub-pixel position, with the depth of the nearest pixel's centre: good to the
    # depth's change over half a pixel (~0.05 px of disparity on these smooth surfaces).
    X_rect = (ray * z1[..., None]) @ rect.R_rect1_cam1.T
    d_gt = rect.f_px * rect.baseline_m / X_rect[..., 2] + rect.disparity_offset_px
    good = inside & pair.covisible1[vi, ui] & ~pair.view1.texture_free[vi, ui] & np.isfinite(d_gt)
    good &= texture_mask(to_gray(pair.image1))[vi, ui]
    return rect, d_gt, good


def test_left_right_check_keeps_textured_pixels_and_rejects_wrong_ones(pair640):
    rect, d_gt, textured = _rectified_truth(pair640)
    g1, g2 = to_gray(pair640.image1), to_gray(pair640.image2)
    r1, r2, c1, c2 = rectify_images(rect, pair640.intrinsics, g1, g2)
    d_min, n = rect.disparity_range((0.05, 0.15))
    disp = keep_covered(match_rectified(r1, r2, d_min, n), c1, c2)
    # Rim pixels of the fields of view are cut by the window, not by the check: judge the interior.
    textured &= c1 & (np.abs(np.arange(disp.shape[1])[None, :] - disp.shape[1] / 2) < disp.shape[1] / 2 - 8)
    kept = np.isfinite(disp) & textured
    assert kept.sum() / textured.sum() >= 0.90
    assert (np.abs(disp - d_gt)[kept] <= 1.0).mean() >= 0.99


def test_depth_from_rectified_disparity_inverts_the_projection(pair640):
    rect, d_gt, textured = _rectified_truth(pair640)
    depth = disparity_to_depth(np.where(textured, d_gt, np.nan), rect, pair640.intrinsics, (0.05, 0.15))
    err = depth_errors_mm(depth, pair640.view1.depth_m)
    assert np.median(err) < 0.05


def test_matcher_is_accurate_on_the_middlebury_motorcycle():
    skdata = pytest.importorskip("skimage.data")
    left, right, gt = skdata.stereo_motorcycle()
    gl, gr = to_gray(left[..., ::-1].copy()), to_gray(right[..., ::-1].copy())
    disp = match_rectified(gl, gr, 0, 64)
    disp[~texture_mask(gl)] = np.nan
    both = np.isfinite(disp) & np.isfinite(gt)
    err = np.abs(disp - gt)[both]
    assert both.sum() / np.isfinite(gt).sum() >= 0.75  # density, reported with the errors
    assert err.mean() <= 1.1  # end-point error (px)
    assert (err > 2.0).mean() <= 0.065  # bad-2


def test_either_camera_may_be_on_the_left(pair640):
    # Swapped roles: camera 2 (now first) sees camera 1 on its left; the rectification turns the views.
    back = Motion.from_poses(pair640.view2.T_fulcrum_cam, pair640.view1.T_fulcrum_cam)
    rec = reconstruct(pair640.image2, pair640.image1, pair640.intrinsics, back)
    err = depth_errors_mm(rec.depth_m, pair640.view2.depth_m)
    assert err.mean() <= 1.0 and np.percentile(err, 95) <= 2.5


def test_a_vertical_baseline_works_too(pair_small):
    # Tilting the scope moves the lens up and down: epipolar lines are vertical in the original images.
    holder, q = ScopeHolder(), pair_small.joints1
    q2 = ScopeJoints(q.pan_rad, q.tilt_rad + 0.08, q.insertion_m, q.roll_rad)
    T1, T2 = pair_small.view1.T_fulcrum_cam, holder.T_fulcrum_cam(q2)
    view2 = render_view(pair_small.scene, pair_small.intrinsics, T2, noise_seed=5)
    rec = reconstruct(pair_small.image1, view2.image, pair_small.intrinsics, Motion.from_poses(T1, T2))
    err = depth_errors_mm(rec.depth_m, pair_small.view1.depth_m)
    assert np.median(err) < 1.0 and rec.density > 0.5


@settings(max_examples=40, deadline=None)
@given(
    pan=st.floats(-0.3, 0.3),
    tilt=st.floats(-0.3, 0.3),
    d_pan=st.floats(-0.12, 0.12),
    d_tilt=st.floats(-0.12, 0.12),
    d_roll=st.floats(-0.5, 0.5),
)
def test_rectified_views_share_their_rows(pan, tilt, d_pan, d_tilt, d_roll):
    assume(abs(d_pan) + abs(d_tilt) > 0.01)
    holder = ScopeHolder()
    T1 = holder.T_fulcrum_cam(ScopeJoints(pan, tilt, 0.12, 0.0))
    T2 = holder.T_fulcrum_cam(ScopeJoints(pan + d_pan, tilt + d_tilt, 0.12, d_roll))
    intr = laparoscope_intrinsics(320, 240)
    motion = Motion.from_poses(T1, T2)
    rect = rectify(intr, motion)
    rng = np.random.default_rng(0)
    X1 = rng.uniform([-0.03, -0.03, 0.06], [0.03, 0.03, 0.11], (50, 3))
    X2 = X1 @ motion.R_cam2_cam1.T + motion.t_cam2_cam1_m
    a, b = X1 @ (rect.K_rect1 @ rect.R_rect1_cam1).T, X2 @ (rect.K_rect2 @ rect.R_rect2_cam2).T
    u1, v1 = a[:, 0] / a[:, 2], a[:, 1] / a[:, 2]
    u2, v2 = b[:, 0] / b[:, 2], b[:, 1] / b[:, 2]
    np.testing.assert_allclose(v1, v2, atol=1e-8)  # same row
    z_rect = (X1 @ rect.R_rect1_cam1.T)[:, 2]
    np.testing.assert_allclose(
        u1 - u2, rect.f_px * rect.baseline_m / z_rect + rect.disparity_offset_px, rtol=1e-9
    )


def test_texture_is_judged_at_the_same_angular_scale_on_finer_sensors(pair640):
    g = to_gray(pair640.image1)
    fine = cv2.resize(g, (1280, 960), interpolation=cv2.INTER_CUBIC)  # the same view on a 2x finer sensor
    coarse = texture_mask(g).mean()
    upsampled = texture_mask(fine)
    assert upsampled.shape == fine.shape
    assert upsampled.mean() == pytest.approx(coarse, abs=0.03)


def test_the_texture_mask_on_a_real_pair_drops_little_and_says_how_much():
    """Middlebury Motorcycle (real, rectified, textured): the texture and glare mask drops under 7 % of what
    the matcher validated, and the reconstruction reports its density with and without the mask."""
    skdata = pytest.importorskip("skimage.data")
    left, right, gt = skdata.stereo_motorcycle()
    gl, gr = to_gray(left[..., ::-1].copy()), to_gray(right[..., ::-1].copy())
    disp = match_rectified(gl, gr, 0, 64)
    valid = np.isfinite(disp) & np.isfinite(gt)
    dropped = valid & ~texture_mask(gl)
    assert dropped.sum() / valid.sum() < 0.07
    err = np.abs(disp - gt)
    assert err[dropped].mean() < err[valid & ~dropped].mean()  # what it drops was accurate: a cost, stated
    from console.vision.stereo_calib import StereoCalibration
    from tests.vision.motorcycle import CALIB_TXT, DEPTH_RANGE_M

    rig = StereoCalibration.from_middlebury(CALIB_TXT)
    rec = reconstruct(left[..., ::-1].copy(), right[..., ::-1].copy(), rig.intrinsics1, rig.motion,
                      depth_range_m=DEPTH_RANGE_M, intrinsics2=rig.intrinsics2)  # fmt: skip
    before, after = rec.stats["density_before_texture_mask"], rec.density
    assert 0 < before - after < 0.07 * before
