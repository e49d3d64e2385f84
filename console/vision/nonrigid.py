"""Non-rigid refinement after a rigid registration: a smooth displacement field fitted to the surface's
point-to-plane residuals, defined everywhere (the whole model's vertices, the internal targets).

The field is a sum of Gaussian kernels of width ``beta`` about control points spread over the seen part of
the rigidly registered model: ``v(x) = sum_j G(x, c_j) w_j``. A surface point only says how far the model's
surface is from it along the model's normal: where along the surface a point belongs is not observed (a
closest-point or CPD correspondence slides with the rigid fit's own tangential error, and its tangential
"residual" is noise that the field would carry to the targets). So the weights are fitted to the normal
residuals alone, ``n_i . v(q_i) = n_i . (x_i - q_i)`` for each surface point ``x_i`` and its closest point
``q_i`` on the model (normal ``n_i``; Open3D's ray-casting scene), with a Tukey weight against stray points
and the kernel's own regularizer ``alpha w^T G w``: one linear solve (numpy), then the closest points are
taken again on the moved model and the solve repeated (NONRIGID_ITERATIONS). The field's tangential part is
then only what smoothness implies from the normal residuals on a curved surface. The rigid pose is not
changed.

Limits (measured on the synthetic liver, 3 mm Gaussian-bump deformation, README "Registration"): it brings
the targets' error (20-40 mm under the seen surface) down on average but not in every scene, and not to the
noise floor. The same field fitted to every seen model vertex's true displacement gives 0.2-0.65 mm at the
targets; fitted to only its true normal component, 0.3-0.8 mm: the normal residuals carry most of what can
be recovered, the rest being the part of the deformation a surface view cannot tell from a rigid motion
(the rigid fit absorbs some of it) and the depth the field must reach. A deformation that is not smooth
over about ``beta`` (cuts, retraction) is not modelled.

References: Chen and Medioni 1992 (point-to-plane); Myronenko and Song 2010 (the Gaussian-kernel motion
field of coherent point drift, its regularizer); Schölkopf, Herbrich, Smola 2001 (representer theorem).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Control points of the field (its M x M kernel; the solve is 3M x 3M).
NONRIGID_CONTROL_POINTS = 300
#: The surface points' voxel (one point per voxel: the fit weighs the surface by area, not by density).
NONRIGID_SURFACE_VOXEL_M = 0.002
#: Surface points farther than this from the rigid model are left out (stray points, other tissue); control
#: points farther than this from the surface points take no part (the unseen rest has nothing to fit).
NONRIGID_SURFACE_INLIER_M = 0.005
#: Kernel width (the smoothness of the deformation: wider than a bump, so the field reaches the targets
#: under the surface) and the regularizer's weight against the mean squared normal residual (mm^2).
NONRIGID_BETA_M, NONRIGID_ALPHA = 0.060, 1e-4
#: Tukey loss on the normal residual (a surface point farther off than this from the moved model does not
#: pull), and how many times the closest points are taken again on the moved model.
NONRIGID_TUKEY_M, NONRIGID_ITERATIONS = 0.003, 2
#: Grid of the model's even points (before the control points' subsample).
NONRIGID_EVEN_VOXEL_M = 0.003


@dataclass(frozen=True)
class KernelField:
    """``v(x) = sum_j exp(-|x - c_j|^2 / (2 beta^2)) w_j``, patient frame, metres."""

    control_points_m: np.ndarray  # (M, 3): on the rigidly registered model
    weights_m: np.ndarray  # (M, 3)
    beta_m: float

    def displacement_m(self, points_m: np.ndarray) -> np.ndarray:
        x = np.asarray(points_m, float).reshape(-1, 3)
        return _kernel(x, self.control_points_m, self.beta_m) @ self.weights_m


def _kernel(a: np.ndarray, b: np.ndarray, beta_m: float) -> np.ndarray:
    from scipy.spatial.distance import cdist

    return np.exp(-cdist(a, b, "sqeuclidean") / (2 * beta_m**2))


def _even_points(vertices_m: np.ndarray, faces: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Points spread evenly over a mesh (area-uniform samples thinned on a 3 mm grid), so that the control
    points are as dense everywhere as the surface points."""
    import open3d as o3d
    import trimesh

    dense, _ = trimesh.sample.sample_surface(trimesh.Trimesh(vertices_m, faces, process=False), 40_000,
                                             seed=int(rng.integers(2**31)))  # fmt: skip
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(dense, float)))
    return np.asarray(pcd.voxel_down_sample(NONRIGID_EVEN_VOXEL_M).points)


def _closest(vertices_m: np.ndarray, faces: np.ndarray, points_m: np.ndarray):
    """Each point's closest point on the mesh: its triangle and barycentric (u, v) there."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor.from_numpy(np.array(vertices_m, np.float32)),
                        o3d.core.Tensor.from_numpy(np.array(faces, np.uint32)))  # fmt: skip
    found = scene.compute_closest_points(o3d.core.Tensor.from_numpy(np.array(points_m, np.float32)))
    return found["primitive_ids"].numpy().astype(np.int64), found["primitive_uvs"].numpy().astype(float)


def _on_triangles(vertices_m: np.ndarray, faces: np.ndarray, tri: np.ndarray, uv: np.ndarray) -> np.ndarray:
    corners = vertices_m[faces[tri]]
    u, v = uv[:, :1], uv[:, 1:]
    return (1 - u - v) * corners[:, 0] + u * corners[:, 1] + v * corners[:, 2]


def _solve(G: np.ndarray, normals: np.ndarray, residual: np.ndarray, weight: np.ndarray, Gc: np.ndarray):
    """``argmin_W mean_i weight_i (n_i . G_i W - r_i)^2 + alpha tr(W^T Gc W)``, in millimetres. The normal
    equations' blocks (a, b) over the axes: ``G^T diag(weight n_a n_b) G``."""
    M = G.shape[1]
    s = weight / max(float(weight.sum()), 1e-12)
    A = NONRIGID_ALPHA * np.kron(Gc, np.eye(3))
    b = np.zeros(3 * M)
    for a in range(3):
        b[a::3] = G.T @ (s * normals[:, a] * residual)
        for c in range(a, 3):
            block = G.T @ (G * (s * normals[:, a] * normals[:, c])[:, None])
            A[a::3, c::3] += block
            if c != a:
                A[c::3, a::3] += block
    return np.linalg.solve(A, b).reshape(M, 3)


def fit_normal_field(
    model_patient_m: np.ndarray,
    faces: np.ndarray,
    surface_m: np.ndarray,
    distance_to_model: Callable[[np.ndarray], np.ndarray],
    *,
    seed: int = 0,
) -> KernelField:
    """The smooth field moving the rigidly registered model (its vertices, patient frame) onto the surface
    points along its normals.

    Surface points within NONRIGID_SURFACE_INLIER_M of the rigid model, one per NONRIGID_SURFACE_VOXEL_M;
    up to NONRIGID_CONTROL_POINTS control points on the model within NONRIGID_SURFACE_INLIER_M of them.
    """
    import open3d as o3d
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    V = np.asarray(model_patient_m, float)
    F = np.asarray(faces, np.int64)
    X = np.asarray(surface_m, float)
    X = X[distance_to_model(X) <= NONRIGID_SURFACE_INLIER_M]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(X))
    X = np.asarray(pcd.voxel_down_sample(NONRIGID_SURFACE_VOXEL_M).points)
    C = _even_points(V, F, rng)
    near, _ = cKDTree(X).query(C, distance_upper_bound=NONRIGID_SURFACE_INLIER_M)
    C = C[np.isfinite(near)]
    C = C[rng.choice(len(C), min(len(C), NONRIGID_CONTROL_POINTS), replace=False)]
    Gc = _kernel(C, C, NONRIGID_BETA_M)
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    face_normals = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-18)
    field = KernelField(C, np.zeros((len(C), 3)), NONRIGID_BETA_M)
    for _ in range(NONRIGID_ITERATIONS):
        moved = V + field.displacement_m(V)
        tri, uv = _closest(moved, F, X)
        q = _on_triangles(V, F, tri, uv)  # the same surface point on the rigid model
        n = face_normals[tri]
        residual_mm = 1e3 * np.sum((X - q) * n, axis=1)
        off = np.sum((X - _on_triangles(moved, F, tri, uv)) * n, axis=1) / NONRIGID_TUKEY_M
        weight = np.where(np.abs(off) < 1, (1 - off**2) ** 2, 0.0)
        W_mm = _solve(_kernel(q, C, NONRIGID_BETA_M), n, residual_mm, weight, Gc)
        field = KernelField(C, 1e-3 * W_mm, NONRIGID_BETA_M)
    return field
