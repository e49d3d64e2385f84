"""``python -m console register``: a synthetic model and surface in, T.json out; clean errors on bad input."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def run(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "console", "register", *map(str, args)],
                          capture_output=True, text=True, timeout=120, env=env)  # fmt: skip


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("reg")
    res = run("--synthetic", d, "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["files"] == ["model.glb", "surface.ply", "truth.json"]
    return d


def test_registers_the_synthetic_scene(scene, tmp_path):
    out = tmp_path / "T.json"
    truth = scene / "truth.json"
    res = run(scene / "model.glb", scene / "surface.ply", "--truth", truth, "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    printed, written = json.loads(res.stdout), json.loads(out.read_text())
    assert printed == written
    assert written["succeeded"] is True and written["fitness"] > 0.95 and written["tre_mm"] <= 1.0
    assert np.asarray(written["T_patient_model"]).shape == (4, 4)
    assert {"inlier_rmse_mm", "reason", "init"} <= set(written)


def test_a_npy_point_array_and_identity_init(scene, tmp_path):
    import trimesh

    pts = np.asarray(trimesh.load(scene / "surface.ply").vertices)
    np.save(tmp_path / "points.npy", pts)
    out = tmp_path / "T.json"
    res = run(scene / "model.glb", tmp_path / "points.npy", "--init", "identity", "--out", out)
    assert res.returncode == 0, res.stderr
    assert "registered" in res.stdout


def test_a_plane_is_reported_as_failed(scene, tmp_path):
    rng = np.random.default_rng(0)
    np.save(tmp_path / "plane.npy", np.c_[rng.uniform(-0.06, 0.06, (5000, 2)), np.zeros(5000)])
    res = run(scene / "model.glb", tmp_path / "plane.npy", "--out", tmp_path / "T.json", "--json")
    assert res.returncode == 1
    assert json.loads(res.stdout)["succeeded"] is False


def test_bad_input_is_a_clean_error(scene, tmp_path):
    (tmp_path / "notes.stl").write_text("not a mesh\n")
    np.save(tmp_path / "depth.npy", np.ones((48, 64), np.float32))
    cases = [
        ((tmp_path / "notes.stl", scene / "surface.ply", "--out", tmp_path / "T.json"), "MODEL"),
        ((scene / "model.glb", tmp_path / "depth.npy", "--out", tmp_path / "T.json"), "depth map"),
        ((scene / "model.glb", scene / "surface.ply"), "--out"),
        ((scene / "model.glb",), "MODEL and SURFACE"),
    ]
    for args, words in cases:
        res = run(*args)
        assert res.returncode == 2 and "error:" in res.stderr and words in res.stderr, res.stderr
        assert "Traceback" not in res.stderr


def test_help_answers_the_first_questions():
    res = run("--help")
    assert res.returncode == 0
    for words in ("T_patient_model", "--synthetic", "--nonrigid", "GLB", ".npy"):
        assert words in res.stdout
