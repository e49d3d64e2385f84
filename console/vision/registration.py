"""Registration of a preoperative model onto a reconstructed surface (report chapter 7's "X-ray eyes").

Rigid, with Open3D's registration pipeline: the reconstruction (partial, noisy, with holes and stray
points) is the source and the model's surface the target, so that the fitness is the share of what the scope
saw that the model explains. A global pre-alignment (voxel-downsampled clouds, FPFH features, RANSAC on
feature matches) then robust point-to-plane ICP (a Tukey loss, coarse to fine) against the model's vertices
and their exact normals. The fitness and inlier RMSE are then measured against the model's triangles, not
its vertices, for all the surface points. An optional non-rigid refinement (a smooth Gaussian-kernel
field fitted to the point-to-plane residuals, :mod:`console.vision.nonrigid`) follows; it never changes the
rigid pose.

References: Rusu et al. 2009 (FPFH); Zhou, Park, Koltun 2018 (Open3D); Chen and Medioni 1992
(point-to-plane ICP); Myronenko and Song 2010 (the kernel field).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from console.vision.nonrigid import KernelField, fit_normal_field
from console.vision.pose import invert_T, transform_points
from console.vision.preop import PreopModel, SceneTruth

#: Voxel of the global step's clouds: about 1 % of an organ's size; FPFH at 5 voxels, normals at 2.
GLOBAL_VOXEL_M = 0.005
#: RANSAC: a feature match is an inlier within 1.5 voxels; its iteration budget and confidence.
RANSAC_DISTANCE_M = 1.5 * GLOBAL_VOXEL_M
RANSAC_MAX_ITERATIONS, RANSAC_CONFIDENCE = 100_000, 0.999
#: Further RANSAC runs (new seeds) when the first pose's ICP fitness is below MIN_FITNESS; the best pose
#: (by fitness after ICP) is kept.
RANSAC_RETRIES = 2
#: ICP's source voxel (the reconstruction, about 5 k points from 20 k) and its coarse-to-fine stages:
#: (max correspondence distance, Tukey k), metres. The last stage's k is three times the 0.5 mm noise a
#: stereo reconstruction of tissue gives; points beyond it barely pull.
ICP_VOXEL_M = 0.002
ICP_STAGES_M = ((0.006, 0.003), (0.003, 0.0015))
ICP_MAX_ITERATIONS = 40
#: A surface point is explained by the model (an inlier) within this distance of its triangles.
INLIER_DISTANCE_M = 0.003
#: Success: at least this share of the surface explained, with at most this RMS distance. Measured on the
#: synthetic organ: a matching reconstruction (0.5-1.5 mm noise, 40-60 % of the organ seen) gives fitness
#: 0.95-0.99 and 0.5-1.3 mm; a plane, a sphere or a cylinder pressed onto the model by ICP give fitness
#: 0.08-0.50, their inliers spread over the whole 3 mm band (1.4-1.7 mm; a uniform spread gives 1.73 mm).
MIN_FITNESS = 0.8
MAX_INLIER_RMSE_MM = 1.5

INITS = ("global", "identity")

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class Registration:
    """Where the model is in the patient (the reconstruction's frame), and how well it fits.

    ``T_patient_model`` is the rigid result in every case. ``tre_mm`` is the largest target registration
    error over the targets' centroids (``tre_by_target_mm`` each), when the truth is known. The non-rigid
    fields are set when the refinement ran: ``nonrigid`` moves the model's points (the rigid pose stays),
    and the targets are carried by its field evaluated at them.
    """

    T_patient_model: np.ndarray  # (4, 4)
    fitness: float  # share of the surface points within INLIER_DISTANCE_M of the registered model
    inlier_rmse_mm: float
    succeeded: bool
    reason: str
    init: str
    tre_mm: float | None = None
    tre_by_target_mm: dict[str, float] = field(default_factory=dict)
    nonrigid: KernelField | None = None  # displacement field in the patient frame
    nonrigid_rmse_mm: float | None = None
    nonrigid_fitness: float | None = None
    tre_nonrigid_mm: float | None = None
    tre_nonrigid_by_target_mm: dict[str, float] = field(default_factory=dict)
    timing_s: dict[str, float] = field(default_factory=dict)

    def targets_patient_m(self, model: PreopModel) -> dict[str, np.ndarray]:
        """Each target's vertices in the patient frame (rigid pose, then the non-rigid field if any)."""
        out = {}
        for name, mesh in model.targets.items():
            v = transform_points(self.T_patient_model, np.asarray(mesh.vertices, float))
            out[name] = v if self.nonrigid is None else v + self.nonrigid.displacement_m(v)
        return out

    def to_json(self) -> dict:
        out = {
            "T_patient_model": self.T_patient_model.tolist(),
            "fitness": self.fitness,
            "inlier_rmse_mm": self.inlier_rmse_mm,
            "succeeded": self.succeeded,
            "reason": self.reason,
            "init": self.init,
            "tre_mm": self.tre_mm,
            "tre_by_target_mm": self.tre_by_target_mm,
            "timing_s": self.timing_s,
        }
        if self.nonrigid is not None:
            out.update(nonrigid_rmse_mm=self.nonrigid_rmse_mm, nonrigid_fitness=self.nonrigid_fitness,
                       tre_nonrigid_mm=self.tre_nonrigid_mm,
                       tre_nonrigid_by_target_mm=self.tre_nonrigid_by_target_mm)  # fmt: skip
        return out


def _cloud(points_m: np.ndarray, normals: np.ndarray | None = None):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(points_m, float)))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.array(normals, float))
    return pcd


def _outward_normals(pcd, radius_m: float) -> None:
    """Estimate normals and point them away from the cloud's centroid: outward for a seen organ's patch
    (the centroid of a convex-ish cap lies on its concave side)."""
    import open3d as o3d

    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius_m, max_nn=30))
    p, n = np.asarray(pcd.points), np.asarray(pcd.normals)
    flip = np.sum(n * (p - p.mean(axis=0)), axis=1) < 0
    n[flip] *= -1
    pcd.normals = o3d.utility.Vector3dVector(n)


def _fpfh(pcd):
    import open3d as o3d

    return o3d.pipelines.registration.compute_fpfh_feature(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * GLOBAL_VOXEL_M, max_nn=100)
    )


def _ransac(src, dst, src_f, dst_f, seed: int) -> np.ndarray:
    """T_dst_src from FPFH matches: the candidate pose RANSAC's checkers and inliers agree on."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)
    result = reg.registration_ransac_based_on_feature_matching(
        src, dst, src_f, dst_f, False, RANSAC_DISTANCE_M,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         reg.CorrespondenceCheckerBasedOnDistance(RANSAC_DISTANCE_M)],
        reg.RANSACConvergenceCriteria(RANSAC_MAX_ITERATIONS, RANSAC_CONFIDENCE),
    )  # fmt: skip
    return np.asarray(result.transformation)


def _icp(src, dst, T_init: np.ndarray) -> np.ndarray:
    """Robust point-to-plane ICP, coarse to fine (ICP_STAGES_M): T_dst_src."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    T = np.asarray(T_init, float)
    for distance_m, k_m in ICP_STAGES_M:
        result = reg.registration_icp(
            src, dst, distance_m, T,
            reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=k_m)),
            reg.ICPConvergenceCriteria(1e-7, 1e-7, ICP_MAX_ITERATIONS),
        )  # fmt: skip
        T = np.asarray(result.transformation)
    return T


class _SurfaceDistance:
    """Distances of points to a triangle mesh (Open3D's ray-casting scene: a BVH, exact, vectorized)."""

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray):
        import open3d as o3d

        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor.from_numpy(np.array(vertices_m, np.float32)),
                                 o3d.core.Tensor.from_numpy(np.array(faces, np.uint32)))  # fmt: skip

    def __call__(self, points_m: np.ndarray) -> np.ndarray:
        q = self._o3d.core.Tensor.from_numpy(np.array(points_m, np.float32))
        return self.scene.compute_distance(q).numpy().astype(float)


def fit_quality(distances_m: np.ndarray) -> tuple[float, float]:
    """``(fitness, inlier RMSE in mm)`` from point-to-surface distances (INLIER_DISTANCE_M)."""
    inl = distances_m[distances_m <= INLIER_DISTANCE_M]
    fitness = len(inl) / max(len(distances_m), 1)
    rmse_mm = 1e3 * float(np.sqrt(np.mean(inl**2))) if len(inl) else float("inf")
    return fitness, rmse_mm


def verdict(fitness: float, inlier_rmse_mm: float) -> tuple[bool, str]:
    """Success and its reason, from MIN_FITNESS and MAX_INLIER_RMSE_MM."""
    if fitness < MIN_FITNESS:
        return False, (f"the model explains {100 * fitness:.0f} % of the surface (< "
                       f"{100 * MIN_FITNESS:.0f} % within {1e3 * INLIER_DISTANCE_M:g} mm): not this organ, "
                       "or not this view")  # fmt: skip
    if inlier_rmse_mm > MAX_INLIER_RMSE_MM:
        return False, (f"inlier RMSE {inlier_rmse_mm:.2f} mm > {MAX_INLIER_RMSE_MM} mm: the surfaces touch "
                       f"but do not match")  # fmt: skip
    return True, f"{100 * fitness:.0f} % of the surface explained, inlier RMSE {inlier_rmse_mm:.2f} mm"


def _check_points(surface_points_m: np.ndarray) -> np.ndarray:
    pts = np.asarray(surface_points_m, float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"surface points must be an (N, 3) array, got shape {pts.shape}")
    pts = pts[np.all(np.isfinite(pts), axis=1)]  # a depth map's invalid pixels come as NaN
    if len(pts) < 100:
        raise ValueError(f"the surface has {len(pts)} finite points; registration needs at least 100")
    return pts


def _tre(T: np.ndarray, model: PreopModel, truth: SceneTruth | None, field_: KernelField | None = None):
    if truth is None or not model.targets:
        return None, {}
    errs = {}
    for name, c in model.target_centroids_m().items():
        if name not in truth.target_centroids_patient_m:
            continue
        p = transform_points(T, c[None])
        if field_ is not None:
            p = p + field_.displacement_m(p)
        errs[name] = 1e3 * float(np.linalg.norm(p[0] - truth.target_centroids_patient_m[name]))
    return (max(errs.values()) if errs else None), errs


def _rigid(model: PreopModel, pts: np.ndarray, init: str, progress: Progress, timing: dict) -> np.ndarray:
    """T_model_patient: the surface (source) onto the model (target)."""
    surf = np.asarray(model.surface.vertices, float)
    dst = _cloud(surf, np.asarray(model.surface.vertex_normals, float))
    src = _cloud(pts).voxel_down_sample(ICP_VOXEL_M)
    candidates = [np.eye(4)]
    t0 = time.perf_counter()
    if init == "global":
        progress(0.05, "features")
        src_g, dst_g = src.voxel_down_sample(GLOBAL_VOXEL_M), dst.voxel_down_sample(GLOBAL_VOXEL_M)
        _outward_normals(src_g, 2 * GLOBAL_VOXEL_M)
        src_f, dst_f = _fpfh(src_g), _fpfh(dst_g)
        timing["features_s"] = time.perf_counter() - t0
        progress(0.2, "global alignment")
        candidates = [_ransac(src_g, dst_g, src_f, dst_f, seed=0)]
        timing["global_s"] = time.perf_counter() - t0 - timing["features_s"]
    distance = _SurfaceDistance(surf, model.surface.faces)
    best, best_fit = np.eye(4), -1.0
    for attempt in range(RANSAC_RETRIES + 1):
        progress(0.4 + 0.1 * attempt, "ICP")
        T = _icp(src, dst, candidates[-1])
        fit, _ = fit_quality(distance(transform_points(T, np.asarray(src.points))))
        if fit > best_fit:
            best, best_fit = T, fit
        if init != "global" or best_fit >= MIN_FITNESS or attempt == RANSAC_RETRIES:
            break
        candidates.append(_ransac(src_g, dst_g, src_f, dst_f, seed=attempt + 1))
    timing["icp_s"] = time.perf_counter() - t0 - timing.get("features_s", 0.0) - timing.get("global_s", 0.0)
    return best


def register(
    model: PreopModel,
    surface_points_m: np.ndarray,
    *,
    init: str = "global",
    nonrigid: bool = False,
    truth: SceneTruth | None = None,
    progress: Progress | None = None,
) -> Registration:
    """Register ``model`` onto a reconstructed surface (N, 3 points, metres, the patient's frame).

    ``init="global"`` aligns from scratch (FPFH + RANSAC, then ICP); ``"identity"`` runs ICP alone from the
    model's own frame (for a model already roughly in place: on the synthetic liver it converges from up to
    about 40 mm / 30 degrees, not from 60 mm / 90). ``nonrigid=True`` adds a smooth displacement field
    fitted to the surface's normal residuals, after the rigid result. ``truth`` (default: the model's own,
    for a synthetic scene) gives the TRE. ``progress(fraction, stage)`` is called through the stages.

    A surface the model does not explain (``fitness`` < MIN_FITNESS or inlier RMSE > MAX_INLIER_RMSE_MM)
    comes out ``succeeded=False`` with the reason; the pose is then the best found, not to be trusted.
    """
    if init not in INITS:
        raise ValueError(f"init must be one of {', '.join(INITS)}, got {init!r}")
    report: Progress = progress or (lambda fraction, stage: None)
    pts = _check_points(surface_points_m)
    truth = truth if truth is not None else SceneTruth.of(model)
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    T_model_patient = _rigid(model, pts, init, report, timing)
    T_patient_model = invert_T(T_model_patient)
    report(0.7, "evaluation")
    t1 = time.perf_counter()
    model_patient = transform_points(T_patient_model, model.surface.vertices)
    distance = _SurfaceDistance(model_patient, model.surface.faces)
    fitness, rmse_mm = fit_quality(distance(pts))
    ok, reason = verdict(fitness, rmse_mm)
    tre, tre_by = _tre(T_patient_model, model, truth)
    timing["evaluation_s"] = time.perf_counter() - t1
    result = Registration(T_patient_model, fitness, rmse_mm, ok, reason, init, tre, tre_by, timing_s=timing)
    if nonrigid:
        report(0.75, "non-rigid refinement")
        t2 = time.perf_counter()
        field_ = fit_normal_field(model_patient, model.surface.faces, pts, distance)
        moved = model_patient + field_.displacement_m(model_patient)
        nr_fit, nr_rmse = fit_quality(_SurfaceDistance(moved, model.surface.faces)(pts))
        nr_tre, nr_by = _tre(T_patient_model, model, truth, field_)
        timing["nonrigid_s"] = time.perf_counter() - t2
        result = Registration(T_patient_model, fitness, rmse_mm, ok, reason, init, tre, tre_by, field_,
                              nr_rmse, nr_fit, nr_tre, nr_by, timing)  # fmt: skip
    timing["total_s"] = time.perf_counter() - t0
    report(1.0, "done")
    return result
