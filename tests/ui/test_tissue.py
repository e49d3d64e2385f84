"""Tissue patches: on the described surface, normals out towards the tool, front faces to the tool."""

import numpy as np
import pytest

from console.ui import tissue


def face_normals(p: tissue.Patch) -> np.ndarray:
    t = p.vertices[p.faces]
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def test_plane_patch_lies_on_the_plane_under_the_fulcrum():
    p = tissue.plane_patch((0.01, 0.02, 0.1), (0, 0, -1), 0.1, 8)
    np.testing.assert_allclose(p.vertices[:, 2], 0.1, atol=1e-7)
    np.testing.assert_allclose(p.vertices[:, :2].mean(axis=0), 0.0, atol=1e-7)
    assert np.all(face_normals(p)[:, 2] < 0)  # wound to face the tool (up, -z in the fulcrum frame)


def test_sphere_patch_lies_on_the_sphere():
    c = np.array([0.0, 0.0, 0.3])
    p = tissue.sphere_patch(c, 0.2, (0, 0, -1), 0.1, 9)
    np.testing.assert_allclose(np.linalg.norm(p.vertices - c, axis=1), 0.2, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(p.normals, axis=1), 1.0, atol=1e-6)


def test_shell_offset_moves_along_the_normal():
    p = tissue.plane_patch((0, 0, 0.1), (0, 0, -1), 0.1, 4)
    np.testing.assert_allclose(p.offset(0.005)[:, 2], 0.095, atol=1e-7)


def test_height_field_patch_matches_the_plant_surface():
    t = pytest.importorskip("console.plant.tissue")
    surface = t.BumpPatch(
        origin_m=np.array([0.0, 0.0, 0.125]),
        R_fulcrum_patch=np.diag([1.0, -1.0, -1.0]),
        height_m=0.008,
        width_m=0.03,
    )
    p = tissue.height_field_patch(surface, 0.1, 11)
    d = surface.signed_distance(p.vertices.astype(float)).distance_m
    np.testing.assert_allclose(d, 0.0, atol=1e-6)
    assert np.all(np.einsum("ij,ij->i", face_normals(p), p.normals[p.faces[:, 0]]) > 0)


def test_snapshot_description_wins_and_changes_with_its_revision():
    snap = {"tissue": {"kind": "plane", "point_m": [0, 0, 0.1], "normal": [0, 0, -1], "revision": 1}}
    k1, build = tissue.current(snap)
    assert build().vertices[0, 2] == pytest.approx(0.1)
    snap["tissue"]["revision"] = 2
    assert tissue.current(snap)[0] != k1
    assert tissue.current({"tissue": {"kind": "mesh", "revision": 3}})[1]() is None
