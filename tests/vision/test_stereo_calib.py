"""A calibrated stereo rig (two cameras): metric depth on the Middlebury Motorcycle pair, whose principal
points differ by ``doffs`` (31 px); the three calibration formats read to the same rig."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from console.vision import ReconstructionError
from console.vision.pipeline import reconstruct
from console.vision.stereo_calib import StereoCalibration
from tests.vision.motorcycle import BASELINE_MM, CALIB_TXT, DEPTH_RANGE_M, DOFFS, H, W, depth_truth

skdata = pytest.importorskip("skimage.data")


@pytest.fixture(scope="module")
def motorcycle(tmp_path_factory):
    left, right, disp = skdata.stereo_motorcycle()
    d = tmp_path_factory.mktemp("motorcycle")
    cv2.imwrite(str(d / "im0.png"), left[..., ::-1])
    cv2.imwrite(str(d / "im1.png"), right[..., ::-1])
    (d / "calib.txt").write_text(CALIB_TXT)
    return d, left[..., ::-1].copy(), right[..., ::-1].copy(), depth_truth(disp)


def _mae_fraction(depth, depth_gt) -> tuple[float, float]:
    both = np.isfinite(depth) & np.isfinite(depth_gt)
    return float(np.abs(depth - depth_gt)[both].mean() / depth_gt[both].mean()), float(both.mean())


def test_metric_depth_on_the_motorcycle_pair_is_within_2_percent(motorcycle):
    d, left, right, depth_gt = motorcycle
    rig = StereoCalibration.load(d / "calib.txt")
    assert rig.disparity_offset_px == pytest.approx(DOFFS)
    assert rig.motion.baseline_m == pytest.approx(BASELINE_MM * 1e-3)
    rec = reconstruct(left, right, rig.intrinsics1, rig.motion, depth_range_m=DEPTH_RANGE_M,
                      intrinsics2=rig.intrinsics2)  # fmt: skip
    mae, covered = _mae_fraction(rec.depth_m, depth_gt)
    assert mae < 0.02 and covered > 0.6
    # One camera for both (the principal points' offset ignored): the depth is far off.
    same = reconstruct(left, right, rig.intrinsics1, rig.motion, depth_range_m=DEPTH_RANGE_M)
    assert _mae_fraction(same.depth_m, depth_gt)[0] > 0.3


def test_the_cli_takes_the_rig_and_writes_metric_depth(motorcycle, tmp_path):
    d, _, _, depth_gt = motorcycle
    out = tmp_path / "depth.npy"
    res = subprocess.run(
        [sys.executable, "-m", "console", "reconstruct", str(d / "im0.png"), str(d / "im1.png"),
         "--stereo-calib", str(d / "calib.txt"), "--depth-range-mm", "1000", "6000", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert _mae_fraction(np.load(out), depth_gt)[0] < 0.02
    bad = subprocess.run(
        [sys.executable, "-m", "console", "reconstruct", str(d / "im0.png"), str(d / "im1.png"),
         "--stereo-calib", str(d / "calib.txt"), "--motion", str(d / "calib.txt"), "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert bad.returncode == 2 and "no --motion" in bad.stderr and "Traceback" not in bad.stderr


def test_json_and_opencv_yaml_give_the_same_rig(tmp_path):
    rig = StereoCalibration.from_middlebury(CALIB_TXT)
    K1, K2 = rig.intrinsics1.K, rig.intrinsics2.K
    R, T_m = rig.motion.R_cam2_cam1, rig.motion.t_cam2_cam1_m
    rig_json = {"K1": K1.tolist(), "K2": K2.tolist(), "R": R.tolist(), "T_mm": (T_m * 1e3).tolist()}
    (tmp_path / "rig.json").write_text(json.dumps({**rig_json, "width": W, "height": H}))
    fs = cv2.FileStorage(str(tmp_path / "rig.yml"), cv2.FILE_STORAGE_WRITE)
    for name, value in (("K1", K1), ("K2", K2), ("R", R), ("T", (T_m * 1e3).reshape(3, 1))):
        fs.write(name, value)
    fs.write("image_width", W)
    fs.write("image_height", H)
    fs.release()
    for path in (tmp_path / "rig.json", tmp_path / "rig.yml"):
        other = StereoCalibration.load(path)
        np.testing.assert_allclose(other.intrinsics2.K, K2)
        np.testing.assert_allclose(other.motion.t_cam2_cam1_m, T_m, atol=1e-12)
        assert other.intrinsics1.size == (W, H)


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("calib.ini", "x", "Middlebury calib.txt"),
        ("calib.txt", "cam0=[1 0 0; 0 1 0]\nwidth=4\nheight=4\nbaseline=1\n", "not a usable"),
        ("calib.txt", CALIB_TXT.replace(f"doffs={DOFFS}", "doffs=3"), "doffs"),
        ("rig.json", "{}", "not a usable"),
        ("rig.json", "{not json", "cannot read"),
        ("calib.txt", CALIB_TXT.replace("baseline=193.001", "baseline=nan"), "baseline"),
        ("calib.txt", CALIB_TXT.replace("baseline=193.001", "baseline=-5"), "baseline"),
        ("rig.yml", "%YAML:1.0\n---\nK1: [1, 2\n", "OpenCV FileStorage"),  # truncated
        ("rig.yml", "not yaml at all: [", "OpenCV FileStorage"),
        ("rig.yml", "%YAML:1.0\n---\nK1: 3\nK2: 3\nR: 3\nT: 3\nwidth: 4\nheight: 4\n", "OpenCV FileStorage"),
    ],
)
def test_a_bad_calibration_file_is_a_clear_error(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ReconstructionError, match=message):
        StereoCalibration.load(path)
    with pytest.raises(ReconstructionError, match="no such"):
        StereoCalibration.load(tmp_path / "missing.txt")


def test_an_opencv_calibration_with_lens_distortion_is_refused_with_what_to_do(tmp_path):
    rig = StereoCalibration.from_middlebury(CALIB_TXT)
    fs = cv2.FileStorage(str(tmp_path / "rig.yml"), cv2.FILE_STORAGE_WRITE)
    for name, value in (
        ("K1", rig.intrinsics1.K),
        ("K2", rig.intrinsics2.K),
        ("R", np.eye(3)),
        ("T", np.array([[-193.0], [0.0], [0.0]])),
        ("D1", np.array([[0.1, 0, 0, 0, 0]])),
    ):
        fs.write(name, value)
    fs.write("width", W)
    fs.write("height", H)
    fs.release()
    with pytest.raises(ReconstructionError, match="undistort"):
        StereoCalibration.load(tmp_path / "rig.yml")
