"""A height-field mesh resampled as a grid answers like the exact mesh distance near the surface."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from console.plant.tissue import BumpPatch, MeshSurface, TissueParams, contact, gap_m
from console.plant.tissue_grid import HeightGrid, height_grid_from_mesh

R_FULCRUM_PATCH = np.diag([1.0, -1.0, -1.0])  # outward normal toward the fulcrum, as the default tissue


def bump_mesh(n=61, half_width_m=0.04):
    """The default bump's surface as a triangle mesh in the fulcrum frame (wound so +z_patch is outward)."""
    bump = BumpPatch(origin_m=np.array([0.0, 0.0, 0.12]), R_fulcrum_patch=R_FULCRUM_PATCH, height_m=0.008,
                     width_m=0.03)  # fmt: skip
    u, v = np.meshgrid(
        np.linspace(-half_width_m, half_width_m, n), np.linspace(-half_width_m, half_width_m, n)
    )
    h, _, _ = bump.height(u, v)
    local = np.stack([u.ravel(), v.ravel(), h.ravel()], axis=-1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return bump.origin_m + local @ R_FULCRUM_PATCH.T, faces, bump


def test_a_reconstructed_like_surface_becomes_a_grid_that_matches_the_exact_mesh_distance():
    vertices, faces, bump = bump_mesh()
    grid = height_grid_from_mesh(vertices, faces)
    assert isinstance(grid, HeightGrid)
    mesh = MeshSurface.from_arrays(vertices, faces)
    rng = np.random.default_rng(3)
    params = TissueParams(stiffness_n_per_m=500.0)
    for _ in range(150):
        p = np.array([*rng.uniform(-0.025, 0.025, 2), 0.0])
        p[2] = 0.12 - float(bump.height(np.array(p[0]), np.array(-p[1]))[0]) + rng.uniform(-0.004, 0.004)
        exact = mesh.signed_distance(p)
        assert gap_m(grid, p) == pytest.approx(float(exact.distance_m), abs=1.5e-4)
        c_grid, c_mesh = contact(grid, params, p, np.zeros(3)), contact(mesh, params, p, np.zeros(3))
        assert np.linalg.norm(c_grid.force_n - c_mesh.force_n) <= 0.1 + 0.05 * np.linalg.norm(c_mesh.force_n)
        assert c_grid.normal @ exact.normal > np.cos(np.radians(5.0))


def test_off_the_footprint_there_is_no_tissue():
    vertices, faces, _ = bump_mesh()
    grid = height_grid_from_mesh(vertices, faces)
    assert gap_m(grid, np.array([0.2, 0.0, 0.13])) == np.inf
    c = contact(grid, TissueParams(stiffness_n_per_m=500.0), np.array([0.2, 0.0, 0.13]), np.zeros(3))
    assert not bool(c.in_contact) and np.all(c.force_n == 0.0)


def test_a_closed_mesh_is_no_height_field():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
    vertices = np.asarray(sphere.vertices) + np.array([0.0, 0.0, 0.12])
    assert height_grid_from_mesh(vertices, np.asarray(sphere.faces)) is None


def test_batched_queries_equal_one_point_queries():
    vertices, faces, _ = bump_mesh(n=21)
    grid = height_grid_from_mesh(vertices, faces)
    pts = np.random.default_rng(4).uniform([-0.06, -0.06, 0.1], [0.06, 0.06, 0.125], (40, 3))  # some off it
    batch = grid.signed_distance(pts)
    for k, p in enumerate(pts):
        one = grid.signed_distance(p)
        assert float(one.distance_m) == pytest.approx(float(batch.distance_m[k]), rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(one.normal, batch.normal[k], rtol=1e-12, atol=1e-15)
    assert np.isinf(batch.distance_m).any() and np.isfinite(batch.distance_m).any()


def test_the_world_takes_a_height_field_mesh_as_a_grid_and_keeps_following():
    from console.sim.commands import SetTissueMesh
    from console.sim.world import World

    vertices, faces, _ = bump_mesh(n=41)
    w = World()
    w.handle(SetTissueMesh(vertices, faces, "reconstruction"))
    assert isinstance(w.surface, HeightGrid)
    w.set_target(w.master.position_m + np.array([0.0, 0.0, -0.06]))  # press into it
    for _ in range(800):
        w.step()
    assert w.mode in ("following", "safety_override")
    assert np.all(np.isfinite(w.x_s)) and np.linalg.norm(w.f_tissue) > 0.0
