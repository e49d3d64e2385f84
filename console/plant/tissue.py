"""Tissue and walls: the unilateral spring of eq. (6.4) on a surface in the fulcrum frame.

Reading of eq. (6.4). The report models contact "with a nonlinear spring, with the force-position
characteristic ``F(x) = 0 for x < 0, k x for x >= 0``", with ``k in [k_min, k_max]`` treated as a
disturbance. The nonlinearity is the unilateral contact (a spring that only pushes), not a stiffening
law: within contact the spring is linear, its stiffness unknown within the interval. TELEOPERATION.md's
1-DOF wall ``F_e = k max(x - x_w, 0)`` is the same law with ``x`` measured from the wall at ``x_w``.
Section 6.3 extends it to several DOF as a frictionless point contact: the force is along the surface
normal and proportional to the normal deformation (eq. 6.25). Damping is optional (Kelvin-Voigt,
``k x + b x'``, clipped at zero so the tissue never pulls on the tool).

Surfaces (all in the fulcrum frame, ``*_m`` coordinates) answer ``signed_distance(p)``: distance to the
surface, positive on the free side, the outward unit normal (pointing into free space, towards the
instrument) and the closest point. The penetration is minus the signed distance.

* :class:`Plane` - exact.
* :class:`BumpPatch` (Gaussian bump) and :class:`ParaboloidPatch` (dome) - height fields ``z = h(u, v)``
  over a base frame whose +z is the outward normal at the apex. Signed distance to first order,
  ``(z - h) / sqrt(1 + |grad h|^2)``, exact for a plane and accurate to O(d^2 * curvature) near the surface,
  which is where the contact law is used; the normal ``(-h_u, -h_v, 1) / |.|`` is analytic.
* :class:`MeshSurface` - any triangle mesh (a reconstructed surface later): exact closest point per
  triangle (Ericson's region test), candidate triangles found with k-d trees (exact, no rtree needed), sign
  from the angle-weighted pseudo-normal (Baerentzen and Aanaes) so edges and vertices are signed
  correctly. The outward side follows the face winding (counter-clockwise seen from outside).
* :class:`FreeSpace` - never in contact.

In the fulcrum frame the body lies towards +z (the tool points into the body along ``n_f``, eq. 3.11), so
tissue below the tool has an outward normal near ``-z``.

References: Cavusoglu (1997) eqs. (6.4)-(6.6), (6.25); C. Ericson, *Real-Time Collision Detection* (2005)
5.1.5; J. A. Baerentzen and H. Aanaes, "Signed distance computation using the angle weighted
pseudonormal", IEEE TVCG 11(3), 2005.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from scipy.spatial import cKDTree

from console._jit import elementwise, kernel

#: A soft-tissue lower bound chosen for sweeps (the report gives only the upper example).
K_MIN_N_PER_M = 1.0e2
#: Section 6.2.3's example wall stiffness, k_e = 1e4 N/m, the disturbance's upper bound there.
K_MAX_N_PER_M = 1.0e4


@dataclass(frozen=True)
class TissueParams:
    """Eq. (6.4) spring: stiffness (anywhere in ``[k_min, k_max]``; arrays broadcast over the batch)."""

    stiffness_n_per_m: float | np.ndarray = 1.0e3
    damping_n_s_per_m: float | np.ndarray = 0.0


class Contact(NamedTuple):
    # One tip's floats path gives numpy scalars (np.float64, np.bool_) where a batch has arrays.
    force_n: np.ndarray  # (*batch, 3) force of the tissue on the tool tip, along the outward normal
    #: (*batch,) normal deformation: > 0 in contact, < 0 the gap to the surface
    penetration_m: np.ndarray | np.float64
    normal: np.ndarray  # (*batch, 3) outward unit normal at the closest surface point
    in_contact: np.ndarray | np.bool_  # (*batch,) bool


class SignedDistance(NamedTuple):
    distance_m: np.ndarray | np.float64  # (*batch,) positive on the free side
    normal: np.ndarray  # (*batch, 3) outward unit normal
    closest_m: np.ndarray  # (*batch, 3) closest surface point


class Surface(Protocol):
    def signed_distance(self, p_m: np.ndarray) -> SignedDistance: ...


def spring_n(penetration_m: float, penetration_rate_m_per_s: float, k_n_per_m: float, b_n_s_per_m: float):
    """Eq. (6.4), the one tissue law of the console: ``max(k x + b x', 0)`` for a penetration ``x > 0``,
    else 0 (the spring only pushes; a NaN force stays NaN, so the monitor sees it).

    A function of floats: the 6-DOF world calls it as it is, the compiled kernels call its compiled form
    (:data:`spring_compiled`) and arrays (the batched 1-DOF sweeps) its ufunc (:data:`spring_batch`)."""
    if not penetration_m > 0.0:
        return 0.0
    push = k_n_per_m * penetration_m + b_n_s_per_m * penetration_rate_m_per_s
    return push if push > 0.0 or push != push else 0.0


#: :func:`spring_n` compiled, for kernels; and as a ufunc over arrays (broadcasting, any batch shape).
spring_compiled = kernel(spring_n)
spring_batch = elementwise(spring_n)


def spring_force_n(
    penetration_m: np.ndarray | float,
    params: TissueParams,
    penetration_rate_m_per_s: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Eq. (6.4) with optional damping (:func:`spring_n`) over arrays."""
    return spring_batch(
        np.asarray(penetration_m, dtype=float), np.asarray(penetration_rate_m_per_s, dtype=float),
        np.asarray(params.stiffness_n_per_m, dtype=float), np.asarray(params.damping_n_s_per_m, dtype=float),
    )  # fmt: skip


def wall_force_1dof(
    x_m: np.ndarray, x_wall_m: float | np.ndarray, params: TissueParams, v_m_per_s: np.ndarray | float = 0.0
) -> np.ndarray:
    """The 1-DOF reference ``F_e = k max(x - x_w, 0)`` (TELEOPERATION.md), optionally damped."""
    return spring_force_n(np.asarray(x_m, dtype=float) - x_wall_m, params, v_m_per_s)


def contact(
    surface: Surface, params: TissueParams, p_tip_m: np.ndarray, v_tip_m_per_s: np.ndarray
) -> Contact:
    """Contact of the tool tip(s) ``(*batch, 3)`` with ``surface``: eq. (6.4) along the normal (eq. 6.25)."""
    p = np.asarray(p_tip_m, dtype=float)
    v = np.asarray(v_tip_m_per_s, dtype=float)
    if p.shape[-1] != 3 or v.shape != p.shape:
        raise ValueError(f"Shape should be (*, 3) for both, got {p.shape} and {v.shape}")
    if isinstance(surface, FreeSpace):
        return Contact(
            np.zeros_like(p), np.full(p.shape[:-1], -np.inf), np.zeros_like(p), np.zeros(p.shape[:-1], bool)
        )
    k, b = params.stiffness_n_per_m, params.damping_n_s_per_m
    if p.shape == (3,) and isinstance(k, float | int) and isinstance(b, float | int):
        # One tip with scalar parameters (the loop, every tick): the same law in floats.
        dn = getattr(surface, "_distance_normal_floats", None)
        dn = None if dn is None else dn(p.tolist())
        if dn is None:
            sd = surface.signed_distance(p)
            dn = float(sd.distance_m), sd.normal.tolist()
        d, n = dn
        vx, vy, vz = v.tolist()
        f, x = spring_floats(d, n[0], n[1], n[2], vx, vy, vz, k, b)
        return Contact(np.array([f * n[0], f * n[1], f * n[2]]), np.float64(x), np.array(n), np.bool_(x > 0))
    sd = surface.signed_distance(p)
    penetration = -sd.distance_m
    rate = -np.einsum("...i,...i->...", v, sd.normal)
    magnitude = spring_force_n(penetration, params, rate)
    return Contact(magnitude[..., None] * sd.normal, penetration, sd.normal, penetration > 0)


def spring_floats(d: float, nx: float, ny: float, nz: float, vx: float, vy: float, vz: float, k, b):
    """:func:`contact` for one tip in floats: ``(force along the normal, penetration)`` for the signed
    distance ``d`` and outward normal ``n``, by :func:`spring_n`."""
    x = -d
    return spring_n(x, -(vx * nx + vy * ny + vz * nz), k, b), x


def gap_m(surface: Surface, p_m) -> float:
    """Signed distance of one point ``(3,)`` from ``surface`` (positive on the free side), as a float."""
    dn = getattr(surface, "_distance_normal_floats", None)
    if dn is not None:
        p = p_m.tolist() if isinstance(p_m, np.ndarray) else p_m
        got = dn(p)
        if got is not None:
            return got[0]
    return float(surface.signed_distance(np.asarray(p_m, dtype=float)).distance_m)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def frame_from_normal(normal: np.ndarray) -> np.ndarray:
    """A rotation ``R_fulcrum_patch`` whose z column is ``normal`` (x, y: any orthonormal tangents)."""
    n = _unit(np.asarray(normal, dtype=float))
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = _unit(np.cross(helper, n))
    return np.stack([x, np.cross(n, x), n], axis=-1)


@dataclass(frozen=True)
class FreeSpace:
    """No surface: never in contact."""

    def signed_distance(self, p_m: np.ndarray) -> SignedDistance:
        p = np.asarray(p_m, dtype=float)
        return SignedDistance(np.full(p.shape[:-1], np.inf), np.zeros_like(p), np.full_like(p, np.nan))


@dataclass(frozen=True, eq=False)
class Plane:
    """Plane through ``point_m`` with outward unit ``normal`` (normalized on construction)."""

    point_m: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.12]))
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "point_m", np.asarray(self.point_m, dtype=float))
        object.__setattr__(self, "normal", _unit(np.asarray(self.normal, dtype=float)))

    def signed_distance(self, p_m: np.ndarray) -> SignedDistance:
        p = np.asarray(p_m, dtype=float)
        d = (p - self.point_m) @ self.normal
        n = np.broadcast_to(self.normal, p.shape).copy()
        return SignedDistance(d, n, p - d[..., None] * self.normal)


@dataclass(frozen=True, eq=False)
class _HeightField:
    """Height field ``z = h(u, v)`` in the patch frame ``(origin_m, R_fulcrum_patch)``; +z is outward."""

    origin_m: np.ndarray
    R_fulcrum_patch: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin_m", np.asarray(self.origin_m, dtype=float))
        R = np.asarray(self.R_fulcrum_patch, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9):
            raise ValueError("R_fulcrum_patch must be a 3x3 rotation")
        object.__setattr__(self, "R_fulcrum_patch", R)

    def height(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(h, h_u, h_v)``."""
        raise NotImplementedError

    def _height_floats(self, u: float, v: float) -> tuple[float, float, float] | None:
        """:meth:`height` in floats for one point, or None (then the array form is used)."""
        return None

    def signed_distance(self, p_m: np.ndarray) -> SignedDistance:
        p = np.asarray(p_m, dtype=float)
        if p.shape == (3,):
            fast = self._signed_distance_floats(p.tolist())
            if fast is not None:
                return fast
        p_patch = (np.asarray(p_m, dtype=float) - self.origin_m) @ self.R_fulcrum_patch
        u, v, z = p_patch[..., 0], p_patch[..., 1], p_patch[..., 2]
        h, hu, hv = self.height(u, v)
        grad_norm = np.sqrt(1.0 + hu**2 + hv**2)
        n_patch = np.stack([-hu, -hv, np.ones_like(hu)], axis=-1) / grad_norm[..., None]
        d = (z - h) / grad_norm
        n = n_patch @ self.R_fulcrum_patch.T
        return SignedDistance(d, n, np.asarray(p_m, dtype=float) - d[..., None] * n)

    def _signed_distance_floats(self, p: list[float]) -> SignedDistance | None:
        """:meth:`signed_distance` of one point in floats (it runs twice a tick in the loop)."""
        dn = self._distance_normal_floats(p)
        if dn is None:
            return None
        d, n = dn
        closest = [p[0] - d * n[0], p[1] - d * n[1], p[2] - d * n[2]]
        return SignedDistance(np.float64(d), np.array(n), np.array(closest))

    def _distance_normal_floats(self, p) -> tuple[float, list[float]] | None:
        """Signed distance and outward unit normal of one point ``(x, y, z)``, floats; None when the
        height has no float form."""
        R, o = self._R_flat, self._origin
        u, v, z = patch_coordinates(R, o[0], o[1], o[2], p[0], p[1], p[2])
        hh = self._height_floats(u, v)
        if hh is None:
            return None
        d, nx, ny, nz = patch_distance_normal(R, z, *hh)
        return d, [nx, ny, nz]

    @functools.cached_property
    def _R_flat(self) -> tuple[float, ...]:
        """``R_fulcrum_patch`` row by row, nine floats."""
        return tuple(self.R_fulcrum_patch.ravel().tolist())

    @functools.cached_property
    def _origin(self) -> list[float]:
        return self.origin_m.tolist()


@dataclass(frozen=True, eq=False)
class BumpPatch(_HeightField):
    """Gaussian bump ``h = height exp(-(u^2 + v^2) / (2 width^2))``, e.g. an organ surface."""

    height_m: float = 0.01
    width_m: float = 0.02

    def height(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h = self.height_m * np.exp(-(u**2 + v**2) / (2.0 * self.width_m**2))
        return h, -u / self.width_m**2 * h, -v / self.width_m**2 * h

    def _height_floats(self, u: float, v: float) -> tuple[float, float, float] | None:
        if not (isinstance(self.height_m, float) and isinstance(self.width_m, float)):
            return None
        return bump_height(u, v, self.height_m, self.width_m**2)


@dataclass(frozen=True, eq=False)
class ParaboloidPatch(_HeightField):
    """Dome ``h = -(curvature / 2) (u^2 + v^2)``: apex at the origin, radius of curvature 1/curvature."""

    curvature_per_m: float = 10.0

    def height(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.curvature_per_m
        return -0.5 * c * (u**2 + v**2), -c * u, -c * v

    def _height_floats(self, u: float, v: float) -> tuple[float, float, float] | None:
        c = self.curvature_per_m
        return paraboloid_height(u, v, c) if isinstance(c, float) else None


# The height fields' float forms as plain functions of floats: the classes above use them, and so does the
# loop's compiled tick (console.sim.slave_kernel), which gets the same numbers.


def patch_coordinates(R, ox: float, oy: float, oz: float, x: float, y: float, z: float):
    """``(u, v, z)`` of a point in the patch frame: ``R`` is ``R_fulcrum_patch`` row by row (nine floats),
    ``o`` the patch origin."""
    dx, dy, dz = x - ox, y - oy, z - oz
    u = dx * R[0] + dy * R[3] + dz * R[6]
    v = dx * R[1] + dy * R[4] + dz * R[7]
    w = dx * R[2] + dy * R[5] + dz * R[8]
    return u, v, w


def patch_distance_normal(R, z: float, h: float, hu: float, hv: float):
    """Signed distance and outward unit normal (fulcrum frame) of a point at height ``z`` in the patch frame
    over a surface point of height ``h`` and slopes ``(hu, hv)``: ``(d, nx, ny, nz)``."""
    g = math.sqrt(1.0 + hu * hu + hv * hv)
    nu, nv, nz = -hu / g, -hv / g, 1.0 / g
    return (
        (z - h) / g,
        R[0] * nu + R[1] * nv + R[2] * nz,
        R[3] * nu + R[4] * nv + R[5] * nz,
        R[6] * nu + R[7] * nv + R[8] * nz,
    )


def bump_height(u: float, v: float, height_m: float, w2: float):
    """:class:`BumpPatch`'s ``(h, h_u, h_v)`` in floats (``w2`` the width squared)."""
    h = height_m * math.exp(-(u * u + v * v) / (2.0 * w2))  # u * u: float ** raises on overflow
    return h, -u / w2 * h, -v / w2 * h


def paraboloid_height(u: float, v: float, c: float):
    """:class:`ParaboloidPatch`'s ``(h, h_u, h_v)`` in floats."""
    return -0.5 * c * (u * u + v * v), -c * u, -c * v


# Region codes of the closest feature on a triangle (a, b, c): face, vertices, edges ab, bc, ca.
_FACE, _VA, _VB, _VC, _EAB, _EBC, _ECA = range(7)


def closest_point_on_triangles(p: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of ``p`` ``(k, 3)`` on triangles ``(k, 3, 3)`` and the region code (Ericson 5.1.5)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c

    def dot(x, y):
        return np.einsum("ij,ij->i", x, y)

    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_face, w_face = vb / denom, vc / denom
        t_ab = d1 / (d1 - d3)
        t_ca = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    # Tests in Ericson's order; the first that holds decides, so fill in reverse.
    tests = [
        (_VA, (d1 <= 0) & (d2 <= 0), a),
        (_VB, (d3 >= 0) & (d4 <= d3), b),
        (_EAB, (vc <= 0) & (d1 >= 0) & (d3 <= 0), a + t_ab[:, None] * ab),
        (_VC, (d6 >= 0) & (d5 <= d6), c),
        (_ECA, (vb <= 0) & (d2 >= 0) & (d6 <= 0), a + t_ca[:, None] * ac),
        (_EBC, (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + t_bc[:, None] * (c - b)),
    ]
    region = np.full(len(p), _FACE)
    closest = a + v_face[:, None] * ab + w_face[:, None] * ac
    for code, mask, point in reversed(tests):
        region = np.where(mask, code, region)
        closest = np.where(mask[:, None], point, closest)
    return closest, region


@dataclass(frozen=True, eq=False)
class MeshSurface:
    """A triangle mesh with precomputed pseudo-normals and search trees. Build with :meth:`from_arrays`."""

    vertices_m: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3) int, counter-clockwise seen from the outward side
    face_normals: np.ndarray  # (F, 3)
    edge_normals: np.ndarray  # (F, 3, 3): pseudo-normal of edges ab, bc, ca of each face
    vertex_normals: np.ndarray  # (V, 3): angle-weighted pseudo-normals
    centroids_m: np.ndarray  # (F, 3)
    radii_m: np.ndarray  # (F,) centroid-to-vertex bound
    vertex_tree: cKDTree
    centroid_tree: cKDTree

    @classmethod
    def from_arrays(cls, vertices_m: np.ndarray, faces: np.ndarray, flip: bool = False) -> MeshSurface:
        """From vertices and faces; degenerate triangles are dropped; ``flip`` swaps the outward side."""
        verts = np.asarray(vertices_m, dtype=float)
        f = np.asarray(faces, dtype=np.int64)
        if verts.ndim != 2 or verts.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"Shape should be (V, 3) and (F, 3), got {verts.shape} and {f.shape}")
        if flip:
            f = f[:, ::-1]
        tri = verts[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area2 = np.linalg.norm(cross, axis=1)
        keep = area2 > 1e-12 * max(float(np.ptp(verts, axis=0).max()) ** 2, 1e-300)
        if not keep.any():
            raise ValueError("mesh has no non-degenerate triangle")
        f, tri, cross, area2 = f[keep], tri[keep], cross[keep], area2[keep]
        n_face = cross / area2[:, None]
        # Edge pseudo-normal: sum of the incident faces' normals (one face on a boundary edge).
        edges = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1).reshape(-1, 2)
        _, edge_id = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True)
        edge_id = edge_id.ravel()
        edge_sum = np.zeros((edge_id.max() + 1, 3))
        np.add.at(edge_sum, edge_id, np.repeat(n_face, 3, axis=0))
        n_edge = _unit(edge_sum)[edge_id].reshape(-1, 3, 3)
        # Vertex pseudo-normal: face normals weighted by the incident angle.
        vertex_sum = np.zeros_like(verts)
        for i in range(3):
            e1 = tri[:, (i + 1) % 3] - tri[:, i]
            e2 = tri[:, (i + 2) % 3] - tri[:, i]
            cos = np.einsum("ij,ij->i", e1, e2) / (np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1))
            np.add.at(vertex_sum, f[:, i], np.arccos(np.clip(cos, -1.0, 1.0))[:, None] * n_face)
        norm = np.linalg.norm(vertex_sum, axis=1, keepdims=True)
        n_vertex = np.where(norm > 0, vertex_sum / np.where(norm > 0, norm, 1.0), 0.0)
        centroids = tri.mean(axis=1)
        radii = np.linalg.norm(tri - centroids[:, None], axis=2).max(axis=1)
        return cls(verts, f, n_face, n_edge, n_vertex, centroids, radii, cKDTree(verts), cKDTree(centroids))

    @classmethod
    def from_trimesh(cls, mesh, flip: bool = False) -> MeshSurface:
        """From a ``trimesh.Trimesh`` (its vertices and faces)."""
        return cls.from_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces), flip=flip)

    def signed_distance(self, p_m: np.ndarray) -> SignedDistance:
        p_in = np.asarray(p_m, dtype=float)
        p = p_in.reshape(-1, 3)
        if p.shape[0] == 0:
            return SignedDistance(np.zeros(p_in.shape[:-1]), np.zeros_like(p_in), np.zeros_like(p_in))
        # Every triangle within the distance to the nearest vertex (an upper bound) is a candidate.
        upper, _ = self.vertex_tree.query(p)
        lists = self.centroid_tree.query_ball_point(p, upper + self.radii_m.max() + 1e-12)
        counts = np.fromiter((len(c) for c in lists), dtype=np.int64, count=len(lists))
        point_idx = np.repeat(np.arange(len(p)), counts)
        face_idx = np.fromiter((i for c in lists for i in c), dtype=np.int64, count=int(counts.sum()))
        closest, region = closest_point_on_triangles(p[point_idx], self.vertices_m[self.faces[face_idx]])
        d2 = np.einsum("ij,ij->i", p[point_idx] - closest, p[point_idx] - closest)
        order = np.lexsort((d2, point_idx))
        first = order[np.r_[0, np.cumsum(counts)[:-1]]]
        f, reg, c = face_idx[first], region[first], closest[first]
        # Pseudo-normal of the closest feature decides the side.
        pseudo = self.face_normals[f].copy()
        for code, i in ((_EAB, 0), (_EBC, 1), (_ECA, 2)):
            pseudo = np.where((reg == code)[:, None], self.edge_normals[f, i], pseudo)
        for code, i in ((_VA, 0), (_VB, 1), (_VC, 2)):
            pseudo = np.where((reg == code)[:, None], self.vertex_normals[self.faces[f, i]], pseudo)
        delta = p - c
        dist = np.linalg.norm(delta, axis=1)
        sign = np.where(np.einsum("ij,ij->i", delta, pseudo) < 0, -1.0, 1.0)
        # Outward normal: the face's on a face, else the distance gradient (pseudo-normal at zero distance).
        tiny = dist <= 1e-12 * (1.0 + np.abs(p).max())
        grad = sign[:, None] * delta / np.where(tiny, 1.0, dist)[:, None]
        normal = np.where(((reg == _FACE) | tiny)[:, None], pseudo, grad)
        batch = p_in.shape[:-1]
        return SignedDistance((sign * dist).reshape(batch), normal.reshape(p_in.shape), c.reshape(p_in.shape))
