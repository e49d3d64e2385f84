"""Registration of a preoperative model onto a reconstructed surface (issue 23), on synthetic scenes with a
known answer: rigid accuracy at the targets, the global step's reach, the non-rigid refinement, refusals."""

import numpy as np
import pytest
import trimesh

from console.vision.pose import make_T, transform_points
from console.vision.preop import PreopModel, load_model, model_scene, moved_scene, synthetic_scene
from console.vision.registration import MIN_FITNESS, register


@pytest.fixture(scope="module")
def rigid_scene():
    return synthetic_scene(0, offset_mm=20.0, offset_deg=15.0, noise_mm=0.5, visible_fraction=0.6)


def test_synthetic_scene_is_what_it_says(rigid_scene):
    model, points, truth = rigid_scene
    assert len(model.surface.vertices) == 10_242 and model.surface.is_watertight
    assert np.allclose(model.surface.extents, [0.15, 0.10, 0.07], atol=0.012)
    assert set(model.targets) == {"tumour", "vessel"} and points.shape == (20_000, 3)
    angle = np.degrees(np.arccos((np.trace(truth.T_patient_model[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(15.0)
    assert 1e3 * np.linalg.norm(truth.T_patient_model[:3, 3]) == pytest.approx(20.0)


def test_rigid_truth_global_init_within_1mm_at_the_targets(rigid_scene):
    model, points, truth = rigid_scene
    seen = []
    r = register(model, points, truth=truth, progress=lambda f, stage: seen.append((f, stage)))
    assert r.succeeded, r.reason
    assert r.tre_mm <= 1.0 and set(r.tre_by_target_mm) == {"tumour", "vessel"}
    assert r.fitness > 0.95 and r.inlier_rmse_mm < 0.8
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert "global alignment" in [stage for _, stage in seen]


def test_the_global_step_matters_where_icp_alone_cannot_reach():
    # From the issue's 20 mm / 15 degrees, ICP alone also converges on this organ (it does up to
    # ~40 mm / 30 degrees); half a turn away it does not, and says so, while the global step still converges.
    model, points, _ = synthetic_scene(1, offset_mm=60.0, offset_deg=90.0)
    alone = register(model, points, init="identity")
    assert alone.succeeded is False and alone.tre_mm > 10.0
    glob = register(model, points, init="global")
    assert glob.succeeded and glob.tre_mm <= 1.0


def test_a_moved_scene_is_the_same_problem_elsewhere():
    """Under the tissue, the seen side up: the truth's targets move with the scene, the deformation with
    them, and registration gives the same error as at the origin."""
    model, points, truth = synthetic_scene(2, deformation_mm=3.0)
    R = np.diag([1.0, -1.0, -1.0])
    P = make_T(R, [0.01, -0.02, 0.158])
    moved, moved_points, moved_truth = moved_scene(model, points, P)
    for name, c in truth.target_centroids_patient_m.items():
        assert np.allclose(moved_truth.target_centroids_patient_m[name], transform_points(P, c[None])[0])
    x = points[:50]
    assert np.allclose(
        moved.deformation.displacement_m(transform_points(P, x)), model.deformation.displacement_m(x) @ R.T
    )
    assert np.allclose(moved_points, transform_points(P, points))
    here, there = register(model, points, init="identity"), register(moved, moved_points, init="identity")
    assert there.succeeded and abs(there.tre_mm - here.tre_mm) < 0.1
    with pytest.raises(ValueError, match="4x4"):
        moved_scene(model, points, np.full((4, 4), np.nan))


def test_identity_init_converges_from_the_issue_offset(rigid_scene):
    model, points, _ = rigid_scene
    r = register(model, points, init="identity")
    assert r.succeeded and r.tre_mm <= 1.0


#: Scenes with a smooth 3 mm deformation (README, Registration: the numbers for seeds 0-11).
DEFORMED_SEEDS = (0, 1, 2, 3)


@pytest.fixture(scope="module")
def deformed_scenes():
    out = {}
    for seed in DEFORMED_SEEDS:
        model, points, truth = synthetic_scene(seed, deformation_mm=3.0)
        out[seed] = (model, points, truth, register(model, points, nonrigid=True))
    return out


@pytest.fixture(scope="module")
def deformed(deformed_scenes):
    return deformed_scenes[0]


def test_deformation_rigid_error_reported_honestly(deformed):
    r = deformed[3]
    assert r.succeeded and r.tre_mm > 0.5  # larger than the rigid truth's ~0.05 mm, and said so
    assert r.nonrigid is not None and r.nonrigid_rmse_mm is not None


def test_nonrigid_refinement_fits_the_surface_better(deformed):
    model, points, _, r = deformed
    assert r.nonrigid_rmse_mm < r.inlier_rmse_mm - 0.05
    assert r.nonrigid_fitness >= r.fitness - 0.005
    # the rigid pose stays the rigid result
    assert np.allclose(r.T_patient_model, register(model, points).T_patient_model, atol=1e-9)


def test_nonrigid_refinement_improves_target_error(deformed_scenes):
    # measured: rigid 1.42 / 2.12 / 1.00 / 1.78 mm (mean 1.58), non-rigid 0.90 / 0.68 / 0.96 / 0.68 (0.80)
    runs = [deformed_scenes[seed][3] for seed in DEFORMED_SEEDS]
    rigid = np.array([r.tre_mm for r in runs])
    refined = np.array([r.tre_nonrigid_mm for r in runs])
    assert refined.mean() < 0.7 * rigid.mean(), (rigid, refined)
    assert np.all(refined < rigid + 0.1), (rigid, refined)  # never clearly worse on these scenes
    assert np.sum(refined < rigid - 0.3) >= 3, (rigid, refined)  # and clearly better in most
    assert all(r.tre_nonrigid_by_target_mm.keys() == r.tre_by_target_mm.keys() for r in runs)


@pytest.mark.parametrize("kind", ["plane", "sphere"])
def test_a_surface_that_does_not_match_fails(rigid_scene, kind):
    model, points, _ = rigid_scene
    rng = np.random.default_rng(1)
    c = points.mean(axis=0)
    if kind == "plane":
        other = c + np.c_[rng.uniform(-0.06, 0.06, (8000, 2)), rng.normal(0, 5e-4, 8000)]
    else:  # another organ: a 100 mm ball, its upper part seen
        p, _ = trimesh.sample.sample_surface(trimesh.creation.icosphere(4, radius=0.05), 16_000, seed=1)
        other = c + p[p[:, 2] > -0.01][:8000] + rng.normal(0, 5e-4, (8000, 3))
    r = register(model, other)
    assert r.succeeded is False and r.fitness < MIN_FITNESS and "explains" in r.reason


def test_model_round_trips_through_a_glb_with_its_targets(rigid_scene, tmp_path):
    model = rigid_scene[0]
    model_scene(model).export(tmp_path / "model.glb")
    loaded = load_model(tmp_path / "model.glb")
    assert set(loaded.targets) == {"tumour", "vessel"}
    assert np.allclose(loaded.surface.vertices, model.surface.vertices, atol=1e-6)


def test_a_model_in_millimetres_is_scaled(rigid_scene, tmp_path):
    mesh = rigid_scene[0].surface.copy().apply_scale(1e3)
    mesh.export(tmp_path / "liver_mm.stl")
    assert np.max(load_model(tmp_path / "liver_mm.stl").surface.extents) < 0.2


def test_bad_models_are_refused_clearly(tmp_path):
    (tmp_path / "empty.stl").write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        load_model(tmp_path / "empty.stl")
    trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int)).export(tmp_path / "nofaces.ply")
    with pytest.raises(ValueError, match="empty"):
        load_model(tmp_path / "nofaces.ply")
    (tmp_path / "notes.stl").write_text("this is not a mesh\n" * 10)
    with pytest.raises(ValueError, match=r"not a mesh|no triangle|empty"):
        load_model(tmp_path / "notes.stl")
    (tmp_path / "table.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a mesh"):
        load_model(tmp_path / "table.csv")
    box = trimesh.creation.box()
    box.vertices[0] = np.nan
    box.export(tmp_path / "nan.ply")
    with pytest.raises(ValueError, match="1 vertices are NaN"):
        load_model(tmp_path / "nan.ply")


def test_bad_surfaces_and_options_are_refused(rigid_scene):
    model = rigid_scene[0]
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        register(model, np.zeros((10, 2)))
    with pytest.raises(ValueError, match="at least 100"):
        register(model, np.full((500, 3), np.nan))
    with pytest.raises(ValueError, match="init"):
        register(model, rigid_scene[1], init="ransac")
    assert isinstance(model, PreopModel)
