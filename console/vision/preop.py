"""The preoperative model: an organ's surface and its internal structures (from MRI/CT segmentation), in the
model frame, metres; loaded from a mesh file or generated, with its known pose, for a synthetic scene.

Report chapter 7: information from other sources "can be registered onto the camera or reconstructed display
to give surgeon 'X-ray eyes'". Registration itself is :mod:`console.vision.registration`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from console.vision.organ import Deformation, liver_like_organ, organ_targets, visible_patch_points
from console.vision.pose import invert_T, make_T, transform_points

#: A model whose largest extent is above this is taken to be in millimetres (no organ is 3 m long).
MM_EXTENT_THRESHOLD = 3.0


@dataclass(frozen=True)
class PreopModel:
    """An organ's surface and its named internal structures (tumour, vessel, ...), all in the model frame
    (metres). A synthetic model also carries the truth it was placed with in the patient."""

    surface: trimesh.Trimesh
    targets: dict[str, trimesh.Trimesh] = field(default_factory=dict)
    T_patient_model_truth: np.ndarray | None = None  # (4, 4), when known
    deformation: Deformation | None = None  # applied in the patient after the rigid pose, when known

    def target_centroids_m(self) -> dict[str, np.ndarray]:
        """Each target's centroid (the TRE's points), model frame."""
        return {name: np.asarray(m.centroid, float) for name, m in self.targets.items()}


@dataclass(frozen=True)
class SceneTruth:
    """Where a synthetic scene put the model: ``x_patient = T_patient_model x_model + deformation``."""

    T_patient_model: np.ndarray  # (4, 4)
    target_centroids_patient_m: dict[str, np.ndarray]
    deformation: Deformation | None = None

    @staticmethod
    def of(model: PreopModel) -> SceneTruth | None:
        """The truth a model carries (``None`` for a model from a file without it)."""
        if model.T_patient_model_truth is None:
            return None
        T = np.asarray(model.T_patient_model_truth, float)
        names = list(model.targets)
        c = np.array([model.target_centroids_m()[n] for n in names]).reshape(-1, 3)
        c_patient = transform_points(T, c)
        if model.deformation is not None and len(names):
            c_patient = c_patient + model.deformation.displacement_m(c_patient)
        return SceneTruth(T, dict(zip(names, c_patient, strict=True)), model.deformation)

    def to_json(self) -> dict:
        return {
            "T_patient_model": self.T_patient_model.tolist(),
            "target_centroids_patient_m": {k: v.tolist() for k, v in self.target_centroids_patient_m.items()},
            "deformation": None if self.deformation is None else self.deformation.to_json(),
        }

    @staticmethod
    def from_json(data: dict) -> SceneTruth:
        T = np.asarray(data["T_patient_model"], float)
        if T.shape != (4, 4):
            raise ValueError(f"T_patient_model must be 4x4, got {T.shape}")
        cents = {k: np.asarray(v, float).reshape(3) for k, v in data["target_centroids_patient_m"].items()}
        d = data.get("deformation")
        return SceneTruth(T, cents, None if d is None else Deformation.from_json(d))


def _check_mesh(mesh: trimesh.Trimesh, what: str) -> None:
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise ValueError(f"{what}: the mesh is empty (no triangles)")
    if not np.all(np.isfinite(mesh.vertices)):
        bad = int((~np.isfinite(mesh.vertices).all(axis=1)).sum())
        raise ValueError(f"{what}: {bad} vertices are NaN or infinite")


def _named_meshes(loaded, what: str) -> dict[str, trimesh.Trimesh]:
    """The triangle meshes of a loaded file, by name, with the scene graph's transforms applied."""
    if isinstance(loaded, trimesh.Trimesh):
        return {"surface": loaded}
    if isinstance(loaded, trimesh.Scene) and not loaded.geometry:
        raise ValueError(f"{what}: the mesh is empty (no triangles)")
    if isinstance(loaded, trimesh.Scene):
        out: dict[str, trimesh.Trimesh] = {}
        for node in loaded.graph.nodes_geometry:
            T, geom_name = loaded.graph[node]
            geom = loaded.geometry[geom_name]
            if isinstance(geom, trimesh.Trimesh):
                out[str(node or geom_name)] = geom.copy().apply_transform(T)
        if out:
            return out
    kind = type(loaded).__name__
    raise ValueError(f"{what}: holds no triangle mesh (trimesh read a {kind}); give a surface mesh")


def load_model(path: str | Path, *, unit: str = "auto") -> PreopModel:
    """A preoperative model from any file trimesh reads (STL, PLY, OBJ, GLB, ...). A scene's largest mesh
    (by area) is the organ's surface, the others its targets, by their node names.

    ``unit``: ``"m"``, ``"mm"`` or ``"auto"`` (millimetres when the model is over 3 m across: segmentation
    tools write STL in mm). Raises ``ValueError`` for a file that is not a mesh, an empty mesh, NaN vertices.
    """
    path = Path(path)
    if unit not in ("auto", "m", "mm"):
        raise ValueError(f"unit must be 'auto', 'm' or 'mm', got {unit!r}")
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: the file is empty")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many kinds on a file it cannot parse
        raise ValueError(f"{path}: not a mesh file trimesh can read ({type(exc).__name__}: {exc})") from None
    meshes = _named_meshes(loaded, str(path))
    for name, m in meshes.items():
        _check_mesh(m, f"{path} ({name})")
    surface_name = max(meshes, key=lambda n: meshes[n].area)
    surface = meshes.pop(surface_name)
    extent = float(np.max(surface.extents))
    if unit == "mm" or (unit == "auto" and extent > MM_EXTENT_THRESHOLD):
        surface = surface.copy().apply_scale(1e-3)
        meshes = {n: m.copy().apply_scale(1e-3) for n, m in meshes.items()}
    return PreopModel(surface=surface, targets=meshes)


def model_scene(model: PreopModel) -> trimesh.Scene:
    """The model as a scene of named meshes (``surface`` and the targets): what :func:`load_model` reads."""
    scene = trimesh.Scene()
    scene.add_geometry(model.surface, node_name="surface", geom_name="surface")
    for name, m in model.targets.items():
        scene.add_geometry(m, node_name=name, geom_name=name)
    return scene


def _random_pose(rng: np.random.Generator, offset_mm: float, offset_deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=3)
    direction = rng.normal(size=3)
    R = Rotation.from_rotvec(np.radians(offset_deg) * axis / np.linalg.norm(axis)).as_matrix()
    return make_T(R, 1e-3 * offset_mm * direction / np.linalg.norm(direction))


def synthetic_scene(
    seed: int = 0,
    offset_mm: float = 20.0,
    offset_deg: float = 15.0,
    deformation_mm: float = 0.0,
    noise_mm: float = 0.5,
    visible_fraction: float = 0.6,
    points: int = 20_000,
    *,
    outlier_fraction: float = 0.01,
) -> tuple[PreopModel, np.ndarray, SceneTruth]:
    """A synthetic registration problem with a known answer: ``(model, surface_points_m, truth)``.

    The model: a liver-like surface (about 150 x 100 x 70 mm, 10 242 vertices) with a tumour (a 10 mm
    radius sphere) and a vessel (a 3 mm radius cylinder) inside. In the patient it is moved by a rigid pose
    ``offset_mm`` / ``offset_deg`` from the identity (random axis and direction from the seed), then, when
    ``deformation_mm > 0``, by a smooth deformation (Gaussian radial bumps on the seen side, the largest
    surface displacement ``deformation_mm``; the targets move with the field). The surface points are what a
    laparoscope's reconstruction gives: one connected patch of ``visible_fraction`` of the area around the
    point facing the scope, with holes (glare, instruments), Gaussian noise of ``noise_mm`` on each axis and
    ``outlier_fraction`` stray points just off the surface. Patient frame, metres; deterministic for a seed.
    The scene is centred on the patient frame's origin, the scope looking down its -z; :func:`moved_scene`
    places it elsewhere.
    """
    if not 0.05 <= visible_fraction <= 1.0:
        raise ValueError(f"visible_fraction must be in [0.05, 1], got {visible_fraction}")
    if points < 100:
        raise ValueError(f"points must be at least 100, got {points}")
    if min(offset_mm, offset_deg, deformation_mm, noise_mm, outlier_fraction) < 0:
        raise ValueError("offsets, deformation, noise and outlier fraction must be >= 0")
    rng = np.random.default_rng(seed)
    surface = liver_like_organ(rng)
    targets = organ_targets()
    T = _random_pose(rng, offset_mm, offset_deg)
    seen = surface.copy().apply_transform(T)
    view_dir = np.array([0.0, 0.0, 1.0]) + 0.25 * rng.normal(size=3)  # from the organ towards the scope
    view_dir /= np.linalg.norm(view_dir)
    deformation = None
    if deformation_mm > 0:
        deformation = Deformation.bumps(seen, view_dir, 1e-3 * deformation_mm, rng)
        seen = trimesh.Trimesh(seen.vertices + deformation.displacement_m(seen.vertices), seen.faces,
                               process=False)  # fmt: skip
    cloud = visible_patch_points(seen, view_dir, visible_fraction, points, rng,
                                 noise_m=1e-3 * noise_mm, outlier_fraction=outlier_fraction)  # fmt: skip
    model = PreopModel(surface, targets, T, deformation)
    truth = SceneTruth.of(model)
    assert truth is not None
    return model, cloud, truth


def moved_scene(
    model: PreopModel, points_m: np.ndarray, T_patient_scene: np.ndarray
) -> tuple[PreopModel, np.ndarray, SceneTruth | None]:
    """A synthetic scene placed at ``T_patient_scene`` in the patient: ``x' = P x`` for every point (the
    model's own frame and its targets move too, so the problem, every registration's error and the identity
    init's distance are the same), ``T' = P T P^-1`` for the true pose, and a deformation's centres moved
    and its directions turned (``d'(x) = R d(P^-1 x)``). The console puts its scenes under its tissue
    (console.api.registrations.on_the_tissue)."""
    P = np.asarray(T_patient_scene, float)
    if P.shape != (4, 4) or not np.all(np.isfinite(P)):
        raise ValueError("T_patient_scene must be a finite 4x4 transform")
    d = model.deformation
    if d is not None:
        R = P[:3, :3]
        d = Deformation(transform_points(P, d.centres_m), d.directions @ R.T, d.amplitudes_m, d.width_m)
    T = model.T_patient_model_truth
    moved = PreopModel(
        model.surface.copy().apply_transform(P),
        {name: mesh.copy().apply_transform(P) for name, mesh in model.targets.items()},
        None if T is None else P @ T @ invert_T(P),
        d,
    )
    return moved, transform_points(P, points_m), SceneTruth.of(moved)
