"""The report's pipeline (7.1) end to end, and its correlation stereo with both measures."""

import math

import numpy as np
import pytest

from console.vision import intrinsics_from_fov_image, reconstruct
from console.vision.correlate import correlation_stereo, interpolate_sparse


@pytest.fixture(scope="module")
def rec_report(pair_small):
    intr = intrinsics_from_fov_image(pair_small.image1, math.radians(68))
    return reconstruct(pair_small.image1, pair_small.image2, intr, method="report")


def test_report_pipeline_recovers_the_shape_up_to_scale(rec_report, pair_small):
    gt = pair_small.view1.depth_m
    both = rec_report.valid & np.isfinite(gt)
    scale = np.median(gt[both] / rec_report.depth_m[both])
    # The unit baseline stands for the true one: the fitted scale is the baseline in metres.
    assert scale == pytest.approx(pair_small.motion.baseline_m, rel=0.03)
    err_mm = 1e3 * np.abs(scale * rec_report.depth_m[both] - gt[both])
    assert np.median(err_mm) < 1.0
    assert np.percentile(err_mm, 90) < 3.0
    assert "unknown" in rec_report.scale_source


def test_report_pipeline_is_sparse_then_interpolated(rec_report):
    s = rec_report.stats
    assert s["measured_fraction"] >= 0.3
    assert s["interpolated_fraction"] > 0
    assert rec_report.density == pytest.approx(s["measured_fraction"] + s["interpolated_fraction"])


@pytest.mark.parametrize("measure", ["report", "zncc"])
def test_band_search_finds_a_known_shift(measure):
    rng = np.random.default_rng(0)
    import cv2

    base = cv2.GaussianBlur(rng.uniform(0, 255, (80, 120)).astype(np.float32), (0, 0), 1.5)
    left = base[10:70, 20:110]
    right = base[12:72, 26:116]  # left (x, y) is right (x - 6, y - 2): d = 6, dy = -2
    disp, _ = correlation_stereo(left, right, 0, 12, measure=measure)
    inner = np.s_[8:-8, 14:-8]
    good = np.isfinite(disp[inner])
    assert good.mean() > 0.95
    err = np.abs(disp[inner][good] - 6.0)
    assert err.max() <= 0.5  # the right integer shift everywhere; the parabola only refines it
    assert np.median(err) < 0.15


def test_zncc_tolerates_an_illumination_change_the_report_measure_does_not():
    import cv2

    rng = np.random.default_rng(1)
    tex = cv2.GaussianBlur(rng.uniform(0, 1, (60, 100)).astype(np.float32), (0, 0), 1.5)
    left = 100 + 40 * tex
    right = np.roll(150 + 40 * tex, -5, axis=1)  # brighter, same texture; d = 5
    ok = {}
    for measure in ("report", "zncc"):
        disp, _ = correlation_stereo(left, right, 0, 10, measure=measure)
        d = disp[8:-8, 12:-8]
        ok[measure] = np.mean(np.abs(d[np.isfinite(d)] - 5) < 0.5) * np.isfinite(d).mean()
    assert ok["zncc"] > 0.9
    assert ok["zncc"] > ok["report"]


def test_interpolation_fills_small_gaps_only_where_allowed():
    vals = np.full((40, 40), np.nan, np.float32)
    vals[::4, ::4] = 2.0
    allowed = np.ones_like(vals, dtype=bool)
    allowed[:, 30:] = False
    out = interpolate_sparse(vals, allowed, max_gap_px=4)
    assert np.all(np.isnan(out[:, 30:][~np.isfinite(vals[:, 30:])]))
    np.testing.assert_allclose(out[:, :29], 2.0, atol=1e-5)
