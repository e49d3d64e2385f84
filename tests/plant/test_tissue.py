"""Tissue contact: eq. (6.4) law, free space, normals on plane, patches and meshes, batch = per-item."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from console.plant import tissue
from console.plant.tissue import (
    K_MAX_N_PER_M,
    K_MIN_N_PER_M,
    BumpPatch,
    FreeSpace,
    MeshSurface,
    ParaboloidPatch,
    Plane,
    TissueParams,
)

RNG = np.random.default_rng(11)


def _grid_mesh(height, half_width_m=0.05, n=41, R=None, origin=None):
    """A height-field mesh ``z = height(u, v)`` in a patch frame, wound so +z is outward."""
    R = np.eye(3) if R is None else R
    origin = np.zeros(3) if origin is None else origin
    u, v = np.meshgrid(
        np.linspace(-half_width_m, half_width_m, n), np.linspace(-half_width_m, half_width_m, n)
    )
    local = np.stack([u.ravel(), v.ravel(), height(u, v).ravel()], axis=-1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return MeshSurface.from_arrays(origin + local @ R.T, faces)


# --- eq. (6.4) ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("k", [K_MIN_N_PER_M, 1e3, K_MAX_N_PER_M])
def test_spring_force_is_eq_6_4(k):
    x = np.array([-0.01, -1e-9, 0.0, 1e-4, 0.003, 0.02])
    f = tissue.spring_force_n(x, TissueParams(stiffness_n_per_m=k))
    np.testing.assert_allclose(f, np.where(x >= 0, k * x, 0.0))


def test_section_6_2_3_wall_reaches_50_n_at_5_mm():
    assert tissue.wall_force_1dof(np.array(0.105), 0.1, TissueParams(1e4)) == pytest.approx(50.0)


@given(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(1e2, 1e4))
def test_wall_force_is_k_times_positive_part(x, x_w, k):
    f = float(tissue.wall_force_1dof(np.array(x), x_w, TissueParams(k)))
    assert f == pytest.approx(k * max(x - x_w, 0.0))


@given(
    hnp.arrays(float, 20, elements=st.floats(-0.05, 0.05)),
    hnp.arrays(float, 20, elements=st.floats(-10, 10)),
    st.floats(1e2, 1e4),
    st.floats(0, 100),
)
def test_tissue_force_is_never_negative(x, rate, k, b):
    assert np.all(tissue.spring_force_n(x, TissueParams(k, b), rate) >= 0)


@given(st.floats(-0.05, 0.05), st.floats(0, 0.05), st.floats(1e2, 1e4))
def test_tissue_force_is_monotone_in_penetration(x, dx, k):
    p = TissueParams(k)
    assert tissue.spring_force_n(np.array(x + dx), p) >= tissue.spring_force_n(np.array(x), p)


def test_damping_adds_force_pressing_in_and_relieves_it_pulling_out():
    p = TissueParams(1e3, 20.0)
    assert tissue.spring_force_n(np.array(0.01), p, 0.1) == pytest.approx(12.0)
    assert tissue.spring_force_n(np.array(0.01), p, -0.1) == pytest.approx(8.0)
    assert tissue.spring_force_n(np.array(0.01), p, -1.0) == 0.0  # never pulls


def test_free_space_never_touches():
    p = RNG.normal(0, 1, (50, 3))
    c = tissue.contact(FreeSpace(), TissueParams(), p, np.zeros_like(p))
    assert not c.in_contact.any() and np.all(c.force_n == 0) and np.all(np.isneginf(c.penetration_m))


# --- planes ---------------------------------------------------------------------------------------------


def test_plane_contact_force_is_along_the_normal_with_eq_6_4_magnitude():
    plane = Plane(np.array([0.0, 0.0, 0.12]), np.array([0.0, 0.3, -1.0]))
    n = plane.normal
    depth = np.array([-0.01, 0.0, 0.002, 0.01])
    offset = np.array([0.01, -0.02, 0.0])
    tangential = offset - (offset @ n) * n
    p = plane.point_m + tangential - depth[:, None] * n
    c = tissue.contact(plane, TissueParams(2e3), p, np.zeros_like(p))
    np.testing.assert_allclose(c.penetration_m, depth, atol=1e-15)
    np.testing.assert_allclose(c.force_n, 2e3 * np.maximum(depth, 0)[:, None] * n, atol=1e-12)
    np.testing.assert_array_equal(c.in_contact, depth > 0)
    np.testing.assert_allclose(c.normal, np.broadcast_to(n, p.shape))


def test_tissue_pushes_the_tool_out_of_the_tissue():
    plane = Plane()
    p = RNG.uniform(-0.05, 0.05, (100, 3)) + plane.point_m
    c = tissue.contact(plane, TissueParams(1e3, 5.0), p, RNG.normal(0, 0.1, p.shape))
    assert np.all(np.einsum("ij,ij->i", c.force_n, c.normal) >= 0)


# --- analytic patches ------------------------------------------------------------------------------------


def test_flat_bump_in_a_tilted_frame_is_the_plane_of_that_frame():
    R = tissue.frame_from_normal(np.array([0.2, -0.1, -1.0]))
    origin = np.array([0.01, 0.02, 0.1])
    flat = BumpPatch(origin, R, height_m=0.0)
    plane = Plane(origin, R[:, 2])
    p = origin + RNG.uniform(-0.03, 0.03, (200, 3))
    a = tissue.contact(flat, TissueParams(), p, np.zeros_like(p))
    b = tissue.contact(plane, TissueParams(), p, np.zeros_like(p))
    np.testing.assert_allclose(a.penetration_m, b.penetration_m, atol=1e-15)
    np.testing.assert_allclose(a.normal, b.normal, atol=1e-15)


@pytest.mark.parametrize(
    "patch",
    [BumpPatch(np.zeros(3), np.eye(3), 0.01, 0.02), ParaboloidPatch(np.zeros(3), np.eye(3), 10.0)],
    ids=["bump", "paraboloid"],
)
def test_patch_normal_is_perpendicular_to_the_surface(patch):
    uv = RNG.uniform(-0.03, 0.03, (50, 2))
    eps = 1e-6

    def surface_point(u, v):
        return np.stack([u, v, patch.height(u, v)[0]], axis=-1)

    p = surface_point(uv[:, 0], uv[:, 1])
    sd = patch.signed_distance(p)
    np.testing.assert_allclose(sd.distance_m, 0.0, atol=1e-15)
    for du, dv in ((eps, 0.0), (0.0, eps)):
        tangent = surface_point(uv[:, 0] + du, uv[:, 1] + dv) - surface_point(uv[:, 0] - du, uv[:, 1] - dv)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        assert np.max(np.abs(np.einsum("ij,ij->i", tangent, sd.normal))) < 1e-8
    assert np.all(sd.normal[:, 2] > 0)  # outward is the patch's +z side
    np.testing.assert_allclose(np.linalg.norm(sd.normal, axis=1), 1.0)


def test_paraboloid_apex_normal_and_distance_near_the_surface_are_exact_to_second_order():
    dome = ParaboloidPatch(
        np.array([0.0, 0.0, 0.1]), tissue.frame_from_normal(np.array([0.0, 0.0, -1.0])), 20.0
    )
    sd = dome.signed_distance(np.array([[0.0, 0.0, 0.1 - 0.003], [0.0, 0.0, 0.1 + 0.002]]))
    np.testing.assert_allclose(sd.distance_m, [0.003, -0.002], atol=1e-15)
    np.testing.assert_allclose(sd.normal, [[0, 0, -1], [0, 0, -1]], atol=1e-15)
    # Off the apex: against the exact distance to a densely sampled surface.
    sphere_like = ParaboloidPatch(np.zeros(3), np.eye(3), 20.0)
    u = np.linspace(-0.06, 0.06, 1201)
    uu, vv = np.meshgrid(u, u)
    surf = np.stack([uu.ravel(), vv.ravel(), sphere_like.height(uu, vv)[0].ravel()], axis=-1)
    for d in (-0.002, 0.002):
        foot = np.array([0.02, -0.01, sphere_like.height(np.array(0.02), np.array(-0.01))[0]])
        n = sphere_like.signed_distance(foot[None])[1][0]
        q = foot + d * n
        exact = np.min(np.linalg.norm(surf - q, axis=1))
        approx = abs(float(sphere_like.signed_distance(q[None])[0][0]))
        assert approx == pytest.approx(exact, abs=20.0 * d**2 + 1e-5)


# --- meshes ---------------------------------------------------------------------------------------------


def test_meshed_plane_gives_the_plane_result():
    R = tissue.frame_from_normal(np.array([0.1, 0.2, -1.0]))
    origin = np.array([0.0, 0.01, 0.11])
    mesh = _grid_mesh(lambda u, v: 0.0 * u, R=R, origin=origin)
    plane = Plane(origin, R[:, 2])
    local = np.column_stack([RNG.uniform(-0.04, 0.04, (300, 2)), RNG.uniform(-0.02, 0.02, 300)])
    p = origin + local @ R.T
    v = RNG.normal(0, 0.05, p.shape)
    params = TissueParams(3e3, 10.0)
    a, b = tissue.contact(mesh, params, p, v), tissue.contact(plane, params, p, v)
    np.testing.assert_allclose(a.penetration_m, b.penetration_m, atol=1e-14)
    np.testing.assert_allclose(a.normal, b.normal, atol=1e-12)
    np.testing.assert_allclose(a.force_n, b.force_n, atol=1e-9)
    np.testing.assert_array_equal(a.in_contact, b.in_contact)


def test_mesh_signed_distance_of_a_box_is_exact_inside_and_out():
    box = MeshSurface.from_trimesh(trimesh.creation.box((0.1, 0.06, 0.04)))
    p = RNG.uniform(-0.1, 0.1, (2000, 3))
    q = np.abs(p) - np.array([0.05, 0.03, 0.02])
    exact = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    np.testing.assert_allclose(box.signed_distance(p).distance_m, exact, atol=1e-15)


def test_mesh_normals_of_a_sphere_are_radial_and_outward():
    r = 0.05
    sphere = MeshSurface.from_trimesh(trimesh.creation.icosphere(subdivisions=4, radius=r))
    d = RNG.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = d * RNG.uniform(0.8 * r, 1.2 * r, (500, 1))
    sd = sphere.signed_distance(p)
    np.testing.assert_allclose(sd.distance_m, np.linalg.norm(p, axis=1) - r, atol=2e-4)  # facets sag < 0.2 mm
    assert np.min(np.einsum("ij,ij->i", sd.normal, d)) > 0.99


def test_mesh_closest_points_agree_with_trimesh_per_triangle():
    tri = RNG.normal(0, 1, (400, 3, 3))
    p = RNG.normal(0, 2, (400, 3))
    ours, _ = tissue.closest_point_on_triangles(p, tri)
    theirs = trimesh.triangles.closest_point(tri, p)
    np.testing.assert_allclose(ours, theirs, atol=1e-9)


def test_flipped_mesh_swaps_the_outward_side():
    mesh = _grid_mesh(lambda u, v: 0.0 * u)
    flipped = MeshSurface.from_arrays(mesh.vertices_m, mesh.faces, flip=True)
    p = np.array([[0.0, 0.0, 0.01], [0.01, 0.01, -0.01]])
    np.testing.assert_allclose(flipped.signed_distance(p).distance_m, -mesh.signed_distance(p).distance_m)


def test_meshed_bump_approaches_the_analytic_bump():
    bump = BumpPatch(np.zeros(3), np.eye(3), 0.01, 0.02)
    mesh = _grid_mesh(lambda u, v: bump.height(u, v)[0], n=81)
    p = np.column_stack([RNG.uniform(-0.03, 0.03, (200, 2)), RNG.uniform(-0.002, 0.012, 200)])
    a, b = mesh.signed_distance(p), bump.signed_distance(p)
    near = np.abs(b.distance_m) < 1e-3
    np.testing.assert_allclose(a.distance_m[near], b.distance_m[near], atol=1e-4)
    assert np.min(np.einsum("ij,ij->i", a.normal[near], b.normal[near])) > 0.98


def test_degenerate_triangles_are_dropped():
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], dtype=float)
    mesh = MeshSurface.from_arrays(verts, np.array([[0, 1, 2], [0, 1, 3]]))
    assert len(mesh.faces) == 1


# --- batches --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "surface",
    [
        Plane(),
        BumpPatch(np.array([0, 0, 0.1]), tissue.frame_from_normal(np.array([0, 0, -1.0])), 0.01, 0.02),
        MeshSurface.from_trimesh(trimesh.creation.icosphere(subdivisions=2, radius=0.05)),
    ],
    ids=["plane", "bump", "mesh"],
)
def test_batched_contact_equals_per_item(surface):
    p = RNG.uniform(-0.06, 0.06, (4, 5, 3)) + np.array([0, 0, 0.1]) * (not isinstance(surface, MeshSurface))
    v = RNG.normal(0, 0.1, p.shape)
    k = RNG.uniform(K_MIN_N_PER_M, K_MAX_N_PER_M, (4, 5))
    batch = tissue.contact(surface, TissueParams(k, 3.0), p, v)
    assert batch.force_n.shape == (4, 5, 3) and batch.penetration_m.shape == (4, 5)
    for i, j in np.ndindex(4, 5):
        one = tissue.contact(surface, TissueParams(k[i, j], 3.0), p[i, j], v[i, j])
        np.testing.assert_allclose(batch.force_n[i, j], one.force_n, atol=1e-12)
        assert batch.in_contact[i, j] == one.in_contact
        assert math.isclose(batch.penetration_m[i, j], float(one.penetration_m), abs_tol=1e-15)


@pytest.mark.parametrize(
    "surface",
    [
        BumpPatch(np.array([0.0, 0.0, 0.12]), np.diag([1.0, -1.0, -1.0]), 0.008, 0.03),
        BumpPatch(
            np.array([0.01, -0.02, 0.1]), tissue.frame_from_normal(np.array([0.3, -0.2, -1.0])), 0.01, 0.02
        ),
        ParaboloidPatch(
            np.array([0.0, 0.01, 0.11]), tissue.frame_from_normal(np.array([-0.1, 0.2, -1.0])), 12.0
        ),
    ],
    ids=["bump", "tilted-bump", "paraboloid"],
)
def test_single_point_float_path_equals_the_batched_path(surface):
    rng = np.random.default_rng(14)
    p = rng.uniform(-0.05, 0.05, (500, 3)) + np.array([0.0, 0.0, 0.11])
    v = rng.normal(0, 0.2, p.shape)
    params = TissueParams(2e3, 4.0)
    sd_batch = surface.signed_distance(p)
    c_batch = tissue.contact(surface, params, p, v)
    for i in range(len(p)):
        sd = surface.signed_distance(p[i])
        assert np.ndim(sd.distance_m) == 0 and sd.normal.shape == sd.closest_m.shape == (3,)
        assert sd.distance_m == pytest.approx(sd_batch.distance_m[i], abs=1e-15)
        np.testing.assert_allclose(sd.normal, sd_batch.normal[i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(sd.closest_m, sd_batch.closest_m[i], rtol=0, atol=1e-15)
        c = tissue.contact(surface, params, p[i], v[i])
        np.testing.assert_allclose(c.force_n, c_batch.force_n[i], rtol=0, atol=1e-12)
        assert c.penetration_m == pytest.approx(c_batch.penetration_m[i], abs=1e-15)
        assert bool(c.in_contact) == bool(c_batch.in_contact[i])
        np.testing.assert_array_equal(c.normal, sd.normal)


def test_one_point_gap_and_contact_floats_equal_the_array_path():
    from console.plant.tissue import BumpPatch, ParaboloidPatch, Plane, TissueParams, contact, gap_m

    rng = np.random.default_rng(21)
    R = np.diag([1.0, -1.0, -1.0])
    surfaces = [
        BumpPatch(origin_m=np.array([0.0, 0.0, 0.12]), R_fulcrum_patch=R, height_m=0.008, width_m=0.03),
        ParaboloidPatch(origin_m=np.array([0.01, 0.0, 0.11]), R_fulcrum_patch=R, curvature_per_m=12.0),
        Plane(),
    ]
    params = TissueParams(stiffness_n_per_m=800.0, damping_n_s_per_m=3.0)
    for surface in surfaces:
        for _ in range(200):
            p = np.array([0.0, 0.0, 0.115]) + rng.normal(0.0, 0.01, 3)
            v = rng.normal(0.0, 0.05, 3)
            sd = surface.signed_distance(p[None])  # the batched array path
            assert gap_m(surface, p) == pytest.approx(float(sd.distance_m[0]), abs=1e-15)
            c = contact(surface, params, p, v)
            ref = contact(surface, params, p[None], v[None])
            np.testing.assert_allclose(c.force_n, ref.force_n[0], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(c.normal, ref.normal[0], rtol=1e-12, atol=1e-15)
            assert float(c.penetration_m) == pytest.approx(float(ref.penetration_m[0]), abs=1e-15)
            assert bool(c.in_contact) == bool(ref.in_contact[0])
