"""The tissue patch drawn under the tool, and the safety shell that rides a margin above it.

Where the tissue is comes from the world, in the fulcrum frame, in this order:

1. the snapshot's optional ``tissue`` object, ``{"kind": ..., "revision": n, ...}`` with kind
   ``"plane"`` (``point_m``, ``normal``), ``"sphere"`` (``center_m``, ``radius_m``, ``normal``: the cap
   facing it), ``"bump"`` / ``"paraboloid"`` (the fields of ``console.plant.tissue.BumpPatch`` /
   ``ParaboloidPatch``) or ``"mesh"`` (drawn by whoever set it, through ``show_surface``: no patch here);
2. else the simulated world's default surface (``console.sim.world.default_surface``);
3. else a plane :data:`~console.ui.layout.DEFAULT_TISSUE_DEPTH_M` below the fulcrum.

Normals point out of the tissue, towards the tool.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from console.plant import tissue as tissue_mod
from console.sim.world import default_surface
from console.ui import layout


@dataclass(frozen=True)
class Patch:
    """A triangle grid in the fulcrum frame: vertices (V, 3), faces (F, 3), unit vertex normals (V, 3)."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray

    def offset(self, distance_m: float) -> np.ndarray:
        """Vertices moved ``distance_m`` along their normals (towards the tool for positive distances)."""
        return (self.vertices + distance_m * self.normals).astype(np.float32)


def _grid(size_m: float, res: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.linspace(-size_m / 2, size_m / 2, res)
    u, v = (a.ravel() for a in np.meshgrid(s, s, indexing="ij"))
    i, j = np.meshgrid(np.arange(res - 1), np.arange(res - 1), indexing="ij")
    a = (i * res + j).ravel()
    b, c, d = a + 1, a + res, a + res + 1
    faces = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype(np.uint32)
    return u, v, faces


def _frame(normal) -> np.ndarray:
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, n)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(n, x), n])


def _finish(vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray) -> Patch:
    # Wind every triangle so that its face normal agrees with the outward normal (front face to the tool).
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", face_n, normals[faces[:, 0]]) < 0
    faces = faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    return Patch(vertices.astype(np.float32), faces, normals.astype(np.float32))


def plane_patch(point_m, normal, size_m: float, res: int) -> Patch:
    R = _frame(normal)
    u, v, faces = _grid(size_m, res)
    point = np.asarray(point_m, dtype=float)
    foot = np.dot(point, R[:, 2]) * R[:, 2]  # the fulcrum's foot on the plane
    vertices = foot + u[:, None] * R[:, 0] + v[:, None] * R[:, 1]
    return _finish(vertices, np.broadcast_to(R[:, 2], vertices.shape).copy(), faces)


def sphere_patch(center_m, radius_m: float, normal, size_m: float, res: int) -> Patch:
    R = _frame(normal)
    u, v, faces = _grid(size_m, res)
    center = np.asarray(center_m, dtype=float)
    d = R[:, 2] * radius_m + u[:, None] * R[:, 0] + v[:, None] * R[:, 1]
    normals = d / np.linalg.norm(d, axis=1, keepdims=True)
    return _finish(center + radius_m * normals, normals, faces)


def height_field_patch(surface, size_m: float, res: int) -> Patch:
    """A patch of a height field (``origin_m``, ``R_fulcrum_patch``, ``height(u, v) -> (h, h_u, h_v)``)."""
    u, v, faces = _grid(size_m, res)
    h, hu, hv = surface.height(u, v)
    R = np.asarray(surface.R_fulcrum_patch, dtype=float)
    local = np.stack([u, v, h], axis=1)
    n_local = np.stack([-hu, -hv, np.ones_like(u)], axis=1)
    n_local /= np.linalg.norm(n_local, axis=1, keepdims=True)
    return _finish(np.asarray(surface.origin_m) + local @ R.T, n_local @ R.T, faces)


def _plant_surface(kind: str, fields: dict):
    cls = {"bump": tissue_mod.BumpPatch, "paraboloid": tissue_mod.ParaboloidPatch}[kind]
    # The snapshot may carry more about the tissue (its stiffness, ...) than the shape takes.
    shape = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: np.asarray(v, dtype=float) if isinstance(v, list) else v
                  for k, v in fields.items() if k in shape})  # fmt: skip


def _world_default():
    return default_surface()


def current(
    snapshot: dict, size_m: float = layout.TISSUE_PATCH_SIZE_M, res: int = layout.TISSUE_PATCH_RES
) -> tuple[tuple, Callable[[], Patch | None]]:
    """``(key, build)``: the patch to draw changes when ``key`` does; ``build()`` makes it (None: none)."""
    t = snapshot.get("tissue")
    if isinstance(t, dict) and "kind" in t:
        key = ("snapshot", t.get("revision", repr(sorted(t.items()))))
        kind = t["kind"]
        if kind == "plane":
            return key, lambda: plane_patch(t["point_m"], t["normal"], size_m, res)
        if kind == "sphere":
            return key, lambda: sphere_patch(t["center_m"], t["radius_m"], t["normal"], size_m, res)
        if kind in ("bump", "paraboloid"):
            fields = {k: v for k, v in t.items() if k not in ("kind", "revision")}
            return key, lambda: height_field_patch(_plant_surface(kind, fields), size_m, res)
        return key, lambda: None
    surface = _world_default()
    if surface is not None and hasattr(surface, "height"):
        return ("world-default",), lambda: height_field_patch(surface, size_m, res)
    return ("plane-default",), lambda: plane_patch(
        (0.0, 0.0, layout.DEFAULT_TISSUE_DEPTH_M), (0.0, 0.0, -1.0), size_m, res
    )
