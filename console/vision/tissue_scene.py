"""The console's own tissue as a synthetic laparoscope scene, seen from the scope holder's default pose.

A reconstruction of a synthetic pair lands where the scene's surface is (it is registered with the scope
pose it was rendered from). For it to land on the tissue the slave touches, the scene must be that tissue:
:func:`tissue_scene` samples any tissue surface of the loop (plane, bump, dome, a mesh set earlier) as the
height field the renderer casts rays at, under the same procedural albedo as the generated organs, and
:data:`DEFAULT_SCOPE_JOINTS` puts the lens where that tissue lies inside the stereo's working distances.

Tissue surfaces come as the snapshot describes them (``console.sim.world_snapshot.tissue_json``), a mesh
with its vertices and faces added (the snapshot names a mesh tissue but does not carry it).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from console.plant import tissue as tissue_mod
from console.plant.tissue_grid import height_grid_from_mesh
from console.vision.scope import ScopeJoints
from console.vision.synthetic import TissueScene, tissue_appearance

#: The scope on the fulcrum's axis with its lens 40 mm in: the default tissue (its top 112 mm past the
#: fulcrum, its floor 120 mm) is then 72-80 mm from the lens, inside the 50-150 mm the stereo searches.
DEFAULT_SCOPE_JOINTS = ScopeJoints(insertion_m=0.04)
#: Side of the square of tissue the scene holds (m): the 68-degree view spans ~110 mm at 80 mm.
EXTENT_M = 0.18
#: The surface is located on this grid (m), then upsampled to the texture's texels.
HEIGHT_STEP_M = 1.0e-3
#: Texel of the albedo (m): ~0.1 mm per pixel at 640 px across, so the texture is never blurred.
TEXEL_M = 1.5e-4
#: Fulcrum-frame depths searched for the surface along each vertical line (m).
DEPTH_RANGE_M = (0.0, 0.30)
BISECTION_STEPS = 24
#: Where no tissue is found (a mesh's footprint ends), the scene is a dark, texture-free floor this deep.
FLOOR_M = 0.25


def surface_of(tissue: dict[str, Any]) -> Any:
    """The plant surface a snapshot's ``tissue`` describes (a mesh: with ``vertices_m`` and ``faces``).
    Raises ValueError for a tissue it cannot rebuild."""
    kind = tissue.get("kind")
    if kind == "plane":
        return tissue_mod.Plane(np.asarray(tissue["point_m"], float), np.asarray(tissue["normal"], float))
    if kind in ("bump", "paraboloid"):
        cls = tissue_mod.BumpPatch if kind == "bump" else tissue_mod.ParaboloidPatch
        keys = ("height_m", "width_m") if kind == "bump" else ("curvature_per_m",)
        return cls(
            origin_m=np.asarray(tissue["origin_m"], float),
            R_fulcrum_patch=np.asarray(tissue["R_fulcrum_patch"], float),
            **{k: float(tissue[k]) for k in keys},
        )
    if kind == "mesh" and "vertices_m" in tissue:
        v, f = np.asarray(tissue["vertices_m"], float), np.asarray(tissue["faces"], np.int64)
        grid = height_grid_from_mesh(v, f)
        return grid if grid is not None else tissue_mod.MeshSurface.from_arrays(v, f)
    what = kind or "unknown kind"
    raise ValueError(f"cannot render the current tissue ({what}): restore the default tissue")


def surface_depths(surface: Any, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Fulcrum-frame z where the vertical line through each ``(x, y)`` first meets ``surface`` (coming
    from the fulcrum, on the free side), NaN where it does not within :data:`DEPTH_RANGE_M`."""
    x, y = np.ravel(x_m).astype(float), np.ravel(y_m).astype(float)

    def gap(z: np.ndarray) -> np.ndarray:
        d = surface.signed_distance(np.column_stack([x, y, z])).distance_m
        return np.asarray(d, float)

    lo = np.full(x.shape, DEPTH_RANGE_M[0])
    hi = np.full(x.shape, DEPTH_RANGE_M[1])
    with np.errstate(invalid="ignore"):
        found = (gap(lo) > 0) & (gap(hi) <= 0)
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        with np.errstate(invalid="ignore"):
            free = gap(mid) > 0
        lo, hi = np.where(free, mid, lo), np.where(free, hi, mid)
    z = np.where(found, 0.5 * (lo + hi), np.nan)
    return z.reshape(np.shape(x_m))


def tissue_scene(tissue: dict[str, Any], seed: int = 0) -> TissueScene:
    """A renderable scene of the tissue ``tissue`` describes, centred on the fulcrum's axis, its albedo
    drawn from ``seed`` (deterministic). Raises ValueError when the tissue cannot be rebuilt or is not in
    front of the default scope."""
    surface = surface_of(tissue)
    m = round(EXTENT_M / HEIGHT_STEP_M) + 1
    c = np.linspace(-0.5 * EXTENT_M, 0.5 * EXTENT_M, m)
    x, y = np.meshgrid(c, c)
    coarse = surface_depths(surface, x, y)
    missing = ~np.isfinite(coarse)
    if missing.mean() > 0.9:
        raise ValueError("the current tissue is not under the scope (no surface along the fulcrum's axis)")
    n = round(EXTENT_M / TEXEL_M)
    # Texel centres of TissueScene.to_texel lie at (i + 0.5) texel - extent / 2: sample the coarse grid there.
    filled = np.where(missing, FLOOR_M, coarse).astype(np.float32)
    fine = (np.arange(n) + 0.5) * TEXEL_M / HEIGHT_STEP_M
    mx, my = np.meshgrid(fine.astype(np.float32), fine.astype(np.float32))
    height = cv2.remap(filled, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    rng = np.random.default_rng(seed)
    albedo, aux = tissue_appearance(rng, height, TEXEL_M)
    if missing.any():
        hole = cv2.remap(missing.astype(np.float32), mx, my, cv2.INTER_LINEAR) > 0.01
        albedo[hole] = 0.0
        aux[hole, 3] = 1.0
    return TissueScene(height, albedo, aux, EXTENT_M, seed)
