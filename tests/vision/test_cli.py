"""``python -m console reconstruct``: real files in, DEPTH.npy out; clean ``error:`` exits on bad input."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "console", "reconstruct", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope="module")
def files(tmp_path_factory, pair_small):
    d = tmp_path_factory.mktemp("pair")
    cv2.imwrite(str(d / "left.png"), pair_small.image1)
    cv2.imwrite(str(d / "right.png"), pair_small.image2)
    (d / "motion.json").write_text(json.dumps(pair_small.motion.to_json()))
    (d / "k.json").write_text(json.dumps(pair_small.intrinsics.to_json()))
    (d / "pose.json").write_text(json.dumps({"T_fulcrum_cam": pair_small.view1.T_fulcrum_cam.tolist()}))
    return d


def test_round_trip_with_known_motion(files, pair_small, tmp_path):
    out, mesh = tmp_path / "depth.npy", tmp_path / "surface.ply"
    res = run(
        files / "left.png",
        files / "right.png",
        "--intrinsics",
        files / "k.json",
        "--motion",
        files / "motion.json",
        "--out",
        out,
        "--mesh",
        mesh,
        "--pose",
        files / "pose.json",
        "--json",
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    depth = np.load(out)
    assert depth.dtype == np.float32 and depth.shape == pair_small.image1.shape[:2]
    valid = np.isfinite(depth)
    assert np.isnan(depth[0, 0]) and np.isnan(depth[-1, -1])  # the black corners outside the scope's circle
    assert summary["density"] == pytest.approx(valid[pair_small.intrinsics.fov_mask()].mean())
    assert summary["method"] == "sgbm" and summary["scale_known"] is True
    assert set(summary["timing_s"]) >= {"total_s", "stereo_s"}
    err = np.abs(depth - pair_small.view1.depth_m)[valid & np.isfinite(pair_small.view1.depth_m)]
    assert np.median(err) < 1e-3  # metres
    assert mesh.exists() and summary["mesh"]["frame"] == "fulcrum" and summary["mesh"]["triangles"] > 100


def test_round_trip_with_estimated_motion_says_the_scale_is_unknown(files, tmp_path):
    out = tmp_path / "depth.npy"
    res = run(
        files / "left.png", files / "right.png", "--fov-deg", 68, "--method", "report", "--out", out, "--json"
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["scale_known"] is False and "unknown" in summary["scale_source"]
    assert summary["method"] == "report" and "motion" in summary
    assert np.load(out).dtype == np.float32


def test_synthetic_pair_is_written(tmp_path):
    res = run("--synthetic", tmp_path / "syn", "--size", "160x120", "--json")
    assert res.returncode == 0, res.stderr
    for name in ("left.png", "right.png", "intrinsics.json", "motion.json", "pose.json", "depth_gt.npy"):
        assert (tmp_path / "syn" / name).exists()
    assert np.load(tmp_path / "syn" / "depth_gt.npy").shape == (120, 160)


def test_unreadable_image_is_a_clean_error(files, tmp_path):
    res = run(files / "left.png", tmp_path / "nope.png", "--fov-deg", 68, "--out", tmp_path / "d.npy")
    assert res.returncode == 2
    assert res.stderr.startswith("error: ") and "nope.png" in res.stderr and "Traceback" not in res.stderr


def test_different_sizes_are_a_clean_error(files, tmp_path):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.imread(str(files / "right.png"))[:-2])
    res = run(files / "left.png", small, "--fov-deg", 68, "--out", tmp_path / "d.npy")
    assert res.returncode == 2 and "differ in size" in res.stderr and "Traceback" not in res.stderr


def test_missing_camera_is_a_clean_error(files, tmp_path):
    res = run(files / "left.png", files / "right.png", "--out", tmp_path / "d.npy")
    assert res.returncode == 2 and "--fov-deg" in res.stderr


def test_help_explains_the_conventions():
    res = subprocess.run(
        [sys.executable, "-m", "console", "reconstruct", "--help"], capture_output=True, text=True, check=True
    )
    for word in ("X2 = R X1 + t", "metres", "NaN", "--synthetic", "OpenCV"):
        assert word in res.stdout


def _clean_error(res, *words):
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert res.stderr.startswith("error: ") and "Traceback" not in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    for w in words:
        assert w in res.stderr, res.stderr


def test_outputs_that_cannot_be_written_are_refused_before_any_work(files, tmp_path):
    """An --out in a folder that cannot be made, an --out that is a folder and a --mesh format trimesh
    cannot write: one line, exit 2, and nothing written (the depth map was written before the mesh failed)."""
    k = ("--intrinsics", files / "k.json", "--motion", files / "motion.json")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _clean_error(run(files / "left.png", files / "right.png", *k, "--out", blocker / "d.npy"), "--out")
    _clean_error(run(files / "left.png", files / "right.png", *k, "--out", tmp_path), "directory")
    out = tmp_path / "d.npy"
    res = run(files / "left.png", files / "right.png", *k, "--out", out, "--mesh", tmp_path / "s.xyz3")
    _clean_error(res, "--mesh", ".ply")
    assert not out.exists()


def test_the_reported_out_path_is_the_file_written(files, tmp_path):
    res = run(files / "left.png", files / "right.png", "--intrinsics", files / "k.json", "--motion",
              files / "motion.json", "--out", tmp_path / "depth", "--json")  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)["out"]
    assert out.endswith("depth.npy") and np.load(out).ndim == 2


def test_a_nan_in_the_motion_and_a_folder_as_an_image_are_clear_errors(files, tmp_path):
    bad = tmp_path / "motion.json"
    m = json.loads((files / "motion.json").read_text())
    m["t_m"][0] = float("nan")
    bad.write_text(json.dumps(m))
    k = ("--intrinsics", files / "k.json")
    res = run(files / "left.png", files / "right.png", *k, "--motion", bad, "--out", tmp_path / "d.npy")
    _clean_error(res, "finite")
    _clean_error(run(tmp_path, files / "right.png", *k, "--out", tmp_path / "d.npy"), "directory")


@pytest.mark.parametrize("method", ["sgbm", "report"])
def test_the_summary_gives_the_density_with_and_without_the_texture_mask(files, tmp_path, method):
    res = run(files / "left.png", files / "right.png", "--intrinsics", files / "k.json", "--motion",
              files / "motion.json", "--out", tmp_path / "d.npy", "--method", method, "--json")  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert 0 < summary["density_before_texture_mask"] <= 1
    if method == "sgbm":
        assert summary["density"] <= summary["density_before_texture_mask"]
