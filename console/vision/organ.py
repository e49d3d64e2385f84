"""A synthetic organ for registration: a liver-like surface, its internal targets, a smooth deformation and
the partial, noisy view a laparoscope's reconstruction gives of it. Metres throughout."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

#: Semi-axes of the base ellipsoid (a liver is about 150 x 100 x 70 mm).
ORGAN_SEMI_AXES_M = (0.075, 0.050, 0.046)
#: Icosphere subdivisions: 5 gives 10 242 vertices.
ORGAN_SUBDIVISIONS = 5
#: Random smooth bumps on the base shape: how many, their angular width (rad) and largest relative height.
SHAPE_BUMPS, SHAPE_BUMP_WIDTH_RAD, SHAPE_BUMP_HEIGHT = 14, 0.45, 0.12
#: The deformation's bumps: how many, and their width (a liver's shift under insufflation is smooth over
#: several centimetres).
DEFORMATION_BUMPS, DEFORMATION_WIDTH_M = 3, 0.035
#: Holes in the reconstruction (glare, instruments in the way): how many, and their radius range.
HOLES, HOLE_RADIUS_M = 5, (0.005, 0.010)
#: How far above the surface the stray (outlier) points float at most.
OUTLIER_HEIGHT_M = 0.010


def liver_like_organ(rng: np.random.Generator) -> trimesh.Trimesh:
    """A closed, smooth, asymmetric (no mirror or rotation symmetry to fool a registration) organ surface,
    centred on its centroid: an ellipsoid with random smooth bumps, a thick right lobe (-x) thinning to the
    left, and a flatter underside (the visceral surface)."""
    sphere = trimesh.creation.icosphere(subdivisions=ORGAN_SUBDIVISIONS)
    u = np.asarray(sphere.vertices, float)
    centres = rng.normal(size=(SHAPE_BUMPS, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    heights = SHAPE_BUMP_HEIGHT * rng.uniform(-1.0, 1.0, SHAPE_BUMPS)
    d2 = np.sum((u[:, None, :] - centres[None]) ** 2, axis=2)
    radius = 1.0 + np.exp(-d2 / (2 * SHAPE_BUMP_WIDTH_RAD**2)) @ heights
    p = u * radius[:, None] * np.asarray(ORGAN_SEMI_AXES_M)
    p[:, 2] *= 1.15 - 0.5 * (p[:, 0] + ORGAN_SEMI_AXES_M[0]) / (2 * ORGAN_SEMI_AXES_M[0])
    p[:, 2] = np.where(p[:, 2] < 0, 0.6 * p[:, 2], p[:, 2])
    mesh = trimesh.Trimesh(p, sphere.faces, process=False)
    mesh.apply_translation(-mesh.centroid)
    return mesh


def organ_targets() -> dict[str, trimesh.Trimesh]:
    """A tumour (10 mm radius) in the thick right lobe and a vessel (3 mm radius, 60 mm long) across the
    middle, both well inside :func:`liver_like_organ`'s surface for any seed."""
    tumour = trimesh.creation.icosphere(subdivisions=3, radius=0.010)
    tumour.apply_translation([-0.030, 0.008, 0.006])
    vessel = trimesh.creation.cylinder(radius=0.003, height=0.060, sections=24)
    R = trimesh.transformations.rotation_matrix(np.pi / 2 - 0.3, [0.0, 1.0, 0.0])
    vessel.apply_transform(R)
    vessel.apply_translation([0.015, -0.010, 0.002])
    return {"tumour": tumour, "vessel": vessel}


@dataclass(frozen=True)
class Deformation:
    """A smooth displacement field in the patient: Gaussian bumps, each pushing along its own direction,
    ``d(x) = sum_i a_i exp(-|x - c_i|^2 / (2 w^2)) n_i`` (metres). Defined everywhere, so it moves the
    internal targets with the surface."""

    centres_m: np.ndarray  # (K, 3)
    directions: np.ndarray  # (K, 3) unit
    amplitudes_m: np.ndarray  # (K,)
    width_m: float

    def displacement_m(self, points_m: np.ndarray) -> np.ndarray:
        x = np.asarray(points_m, float).reshape(-1, 3)
        d2 = np.sum((x[:, None, :] - self.centres_m[None]) ** 2, axis=2)
        weights = np.exp(-d2 / (2 * self.width_m**2)) * self.amplitudes_m
        return weights @ self.directions

    @staticmethod
    def bumps(mesh: trimesh.Trimesh, view_dir: np.ndarray, amplitude_m: float, rng) -> Deformation:
        """Bumps centred on surface points facing ``view_dir`` (what the scope sees), pushing along the
        surface normal (in or out at random), scaled so that the largest surface displacement is
        ``amplitude_m``."""
        normals = np.asarray(mesh.vertex_normals)
        facing = np.flatnonzero(normals @ view_dir > 0.3)
        idx = rng.choice(facing, DEFORMATION_BUMPS, replace=False)
        signs = rng.choice([-1.0, 1.0], DEFORMATION_BUMPS)
        field = Deformation(np.asarray(mesh.vertices)[idx], normals[idx], signs, DEFORMATION_WIDTH_M)
        peak = float(np.max(np.linalg.norm(field.displacement_m(mesh.vertices), axis=1)))
        return Deformation(field.centres_m, field.directions, signs * amplitude_m / peak, field.width_m)

    def to_json(self) -> dict:
        return {"kind": "gaussian_bumps", "centres_m": self.centres_m.tolist(),
                "directions": self.directions.tolist(), "amplitudes_m": self.amplitudes_m.tolist(),
                "width_m": self.width_m}  # fmt: skip

    @staticmethod
    def from_json(data: dict) -> Deformation:
        return Deformation(
            np.asarray(data["centres_m"], float).reshape(-1, 3),
            np.asarray(data["directions"], float).reshape(-1, 3),
            np.asarray(data["amplitudes_m"], float).reshape(-1),
            float(data["width_m"]),
        )


def _geodesic_patch(mesh: trimesh.Trimesh, seed_vertex: int, fraction: float) -> np.ndarray:
    """Faces of the connected patch of ``fraction`` of the area nearest ``seed_vertex`` along the mesh."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    edges = mesh.edges_unique
    n = len(mesh.vertices)
    graph = coo_matrix((mesh.edges_unique_length, (edges[:, 0], edges[:, 1])), shape=(n, n))
    dist = dijkstra(graph, directed=False, indices=seed_vertex)
    face_dist = dist[mesh.faces].max(axis=1)
    order = np.argsort(face_dist)
    area = np.cumsum(mesh.area_faces[order])
    return order[: int(np.searchsorted(area, fraction * area[-1])) + 1]


def _submesh(mesh: trimesh.Trimesh, faces: np.ndarray) -> trimesh.Trimesh:
    out = mesh.submesh([faces], append=True)
    assert isinstance(out, trimesh.Trimesh)
    return out


def visible_patch_points(
    mesh: trimesh.Trimesh,
    view_dir: np.ndarray,
    fraction: float,
    count: int,
    rng: np.random.Generator,
    *,
    noise_m: float,
    outlier_fraction: float,
) -> np.ndarray:
    """``count`` points (N, 3) as a reconstruction would give them: a connected patch of ``fraction`` of the
    surface around the vertex facing ``view_dir`` most, less a few holes, with Gaussian noise on each axis
    and a fraction of stray points floating up to 10 mm off the surface."""
    seed_vertex = int(np.argmax(np.asarray(mesh.vertices) @ view_dir))
    faces = _geodesic_patch(mesh, seed_vertex, fraction)
    patch = _submesh(mesh, faces)
    verts = np.asarray(patch.vertices)
    centres = verts[rng.choice(len(verts), HOLES, replace=False)]
    radii = rng.uniform(*HOLE_RADIUS_M, HOLES)
    tri_centres = np.asarray(patch.triangles_center)
    d = np.linalg.norm(tri_centres[:, None, :] - centres[None], axis=2)
    patch = _submesh(patch, np.flatnonzero(np.all(d > radii, axis=1)))
    n_out = round(outlier_fraction * count)
    pts, face_idx = trimesh.sample.sample_surface(patch, count, seed=int(rng.integers(2**31)))
    pts = np.asarray(pts, float) + rng.normal(scale=noise_m, size=(count, 3))
    if n_out:
        lift = rng.uniform(0.002, OUTLIER_HEIGHT_M, n_out)[:, None] * patch.face_normals[face_idx[:n_out]]
        pts[:n_out] += lift
    return pts[rng.permutation(count)]
