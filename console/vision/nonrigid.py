"""Non-rigid refinement after a rigid registration: coherent point drift (pycpd's
``DeformableRegistration``) on a subsample, as a smooth displacement field defined everywhere.

CPD moves the model's points (the Gaussian mixture's centroids) onto the surface points, with a motion that
is a sum of Gaussian kernels of width ``beta`` about those points: ``v(x) = sum_j G(x, y_j) w_j``. That field
is evaluated wherever it is needed (the whole model's vertices, the internal targets), so the targets move
with the surface they lie under. The rigid pose is not changed. Run in millimetres, centred, for pycpd's
variance and tolerance.

References: Myronenko and Song, "Point set registration: coherent point drift", IEEE TPAMI 32(12), 2010.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Subsample sizes: CPD's E-step is O(M N) per iteration and its M-step solves an M x M system.
CPD_MODEL_POINTS, CPD_SURFACE_POINTS = 300, 1000
#: Model points farther than this from the seen surface take no part (the unseen rest has nothing to fit).
CPD_NEAR_SURFACE_M = 0.003
#: Kernel width (mm; the smoothness of the deformation), regularization weight, outlier weight, initial
#: variance (mm^2; the rigid result is already within a few mm), iterations and tolerance.
CPD_BETA_MM, CPD_ALPHA, CPD_OUTLIER_W = 30.0, 2.0, 0.1
CPD_SIGMA2_MM2, CPD_MAX_ITERATIONS, CPD_TOLERANCE = 9.0, 60, 1e-4
#: Grid of the model's even points (before the subsample).
CPD_EVEN_VOXEL_M = 0.003
#: Surface points farther than this from the rigid model are left out (stray points, other tissue).
CPD_SURFACE_INLIER_M = 0.005


@dataclass(frozen=True)
class CpdField:
    """``v(x) = sum_j exp(-|x - y_j|^2 / (2 beta^2)) w_j``, patient frame, metres."""

    control_points_m: np.ndarray  # (M, 3): the model's subsampled points before the drift
    weights_m: np.ndarray  # (M, 3)
    beta_m: float

    def displacement_m(self, points_m: np.ndarray) -> np.ndarray:
        from scipy.spatial.distance import cdist

        x = np.asarray(points_m, float).reshape(-1, 3)
        G = np.exp(-cdist(x, self.control_points_m, "sqeuclidean") / (2 * self.beta_m**2))
        return G @ self.weights_m


def _even_points(vertices_m: np.ndarray, faces: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Points spread evenly over a mesh (area-uniform samples thinned on a 3 mm grid): CPD's centroids
    should be as dense everywhere as the data, or its fit slides them towards where they are sparse."""
    import open3d as o3d
    import trimesh

    dense, _ = trimesh.sample.sample_surface(trimesh.Trimesh(vertices_m, faces, process=False), 40_000,
                                             seed=int(rng.integers(2**31)))  # fmt: skip
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(dense, float)))
    return np.asarray(pcd.voxel_down_sample(CPD_EVEN_VOXEL_M).points)


def cpd_refine(
    model_patient_m: np.ndarray,
    faces: np.ndarray,
    surface_m: np.ndarray,
    distance_to_model: Callable[[np.ndarray], np.ndarray],
    *,
    seed: int = 0,
) -> CpdField:
    """The CPD field taking the rigidly registered model's points (patient frame) onto the surface points.

    Subsamples: up to CPD_SURFACE_POINTS surface points within CPD_SURFACE_INLIER_M of the rigid model, and
    up to CPD_MODEL_POINTS model points within CPD_NEAR_SURFACE_M of those (the part of the model the scope
    saw: the rest has nothing to fit).
    """
    from pycpd import DeformableRegistration
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    X = np.asarray(surface_m, float)
    X = X[distance_to_model(X) <= CPD_SURFACE_INLIER_M]
    X = X[rng.choice(len(X), min(len(X), CPD_SURFACE_POINTS), replace=False)]
    Y = _even_points(model_patient_m, faces, rng)
    near, _ = cKDTree(X).query(Y, distance_upper_bound=CPD_NEAR_SURFACE_M)
    Y = Y[np.isfinite(near)]
    Y = Y[rng.choice(len(Y), min(len(Y), CPD_MODEL_POINTS), replace=False)]
    centre = Y.mean(axis=0)
    cpd = DeformableRegistration(
        X=1e3 * (X - centre), Y=1e3 * (Y - centre), alpha=CPD_ALPHA, beta=CPD_BETA_MM, w=CPD_OUTLIER_W,
        sigma2=CPD_SIGMA2_MM2, max_iterations=CPD_MAX_ITERATIONS, tolerance=CPD_TOLERANCE,
    )  # fmt: skip
    cpd.register()
    _, W = cpd.get_registration_parameters()
    return CpdField(Y, 1e-3 * np.asarray(W, float), 1e-3 * CPD_BETA_MM)
