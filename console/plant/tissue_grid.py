"""A triangle-mesh tissue resampled as a height grid, for contact queries at the loop's rate.

A surface reconstructed from a laparoscope (report chapter 7) is a depth map: a height field over the image
plane. Its exact mesh distance (:class:`console.plant.tissue.MeshSurface`: search trees and candidate
triangles) costs about a millisecond per query, the loop's whole period. Resampled once on a regular grid in
a frame whose z axis is the mesh's mean outward normal, the same surface answers with a bilinear lookup in
floats (microseconds), through the height-field law every patch uses (eq. 6.4 along the normal: signed
distance ``(z - h) / sqrt(1 + |grad h|^2)``).

Only meshes that are height fields over that frame qualify (every face seen from the outward side, none
folded over another): :func:`height_grid_from_mesh` returns None for anything else (a closed organ, an
overhang), which keeps its exact mesh distance. Outside the mesh's footprint there is no tissue (an infinite
gap).

References: Cavusoglu 1997, eq. (6.4) and chapter 7.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from console.plant.tissue import _HeightField, frame_from_normal

#: The grid spacing is this fraction of the mesh's median edge: fine enough to keep its shape.
SPACING_PER_EDGE = 0.5
#: At most this many samples along a side (memory and build time stay bounded for any mesh).
MAX_SIDE_SAMPLES = 512
#: Faces whose normal makes a larger angle with the mean normal than this are folded or seen edge-on: the
#: mesh is then no height field over the mean normal's frame.
MAX_FACE_TILT_RAD = math.radians(80.0)


@dataclass(frozen=True, eq=False)
class HeightGrid(_HeightField):
    """Heights ``heights_m[i, j]`` at ``u = u0_m + i spacing_m``, ``v = v0_m + j spacing_m`` of the patch
    frame, bilinear in between; NaN (and everything outside the grid) is no surface."""

    u0_m: float = 0.0
    v0_m: float = 0.0
    spacing_m: float = 1e-3
    heights_m: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        super().__post_init__()
        h = np.asarray(self.heights_m, dtype=float)
        if h.ndim != 2 or min(h.shape) < 2 or not self.spacing_m > 0:
            raise ValueError("heights_m must be at least 2 x 2 and spacing_m positive")
        object.__setattr__(self, "heights_m", h)

    @functools.cached_property
    def _rows(self) -> list[list[float]]:
        return self.heights_m.tolist()

    def height(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u, v = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(v, dtype=float))
        s, H = self.spacing_m, self.heights_m
        nu, nv = H.shape
        x, y = (u - self.u0_m) / s, (v - self.v0_m) / s
        inside = (x >= 0.0) & (x <= nu - 1) & (y >= 0.0) & (y <= nv - 1)  # NaN coordinates: outside
        x, y = np.where(inside, x, 0.0), np.where(inside, y, 0.0)
        i, j = np.minimum(x.astype(int), nu - 2), np.minimum(y.astype(int), nv - 2)
        a, b = x - i, y - j
        h00, h01, h10, h11 = H[i, j], H[i, j + 1], H[i + 1, j], H[i + 1, j + 1]
        h = (1 - a) * (1 - b) * h00 + a * (1 - b) * h10 + (1 - a) * b * h01 + a * b * h11
        hu = ((1 - b) * (h10 - h00) + b * (h11 - h01)) / s
        hv = ((1 - a) * (h01 - h00) + a * (h11 - h10)) / s
        none = ~inside | np.isnan(h)  # off the footprint or a corner off the mesh: no surface
        return np.where(none, -np.inf, h), np.where(none, 0.0, hu), np.where(none, 0.0, hv)

    def _height_floats(self, u: float, v: float) -> tuple[float, float, float]:
        s = self.spacing_m
        x, y = (u - self.u0_m) / s, (v - self.v0_m) / s
        nu, nv = self.heights_m.shape
        if not (0.0 <= x <= nu - 1 and 0.0 <= y <= nv - 1):
            return -math.inf, 0.0, 0.0  # off the footprint (NaN coordinates land here too)
        i, j = min(int(x), nu - 2), min(int(y), nv - 2)
        a, b = x - i, y - j
        rows = self._rows
        h00, h01 = rows[i][j], rows[i][j + 1]
        h10, h11 = rows[i + 1][j], rows[i + 1][j + 1]
        h = (1 - a) * (1 - b) * h00 + a * (1 - b) * h10 + (1 - a) * b * h01 + a * b * h11
        if h != h:
            return -math.inf, 0.0, 0.0  # a corner off the mesh: a hole, no surface
        hu = ((1 - b) * (h10 - h00) + b * (h11 - h01)) / s
        hv = ((1 - a) * (h01 - h00) + a * (h11 - h10)) / s
        return h, hu, hv


def height_grid_from_mesh(
    vertices_m: np.ndarray, faces: np.ndarray, spacing_m: float | None = None
) -> HeightGrid | None:
    """The mesh (counter-clockwise faces seen from the outward side) as a :class:`HeightGrid`, or None when it
    is no height field over its mean outward normal."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation

    v = np.asarray(vertices_m, dtype=float)
    f = np.asarray(faces, dtype=int)
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    keep = area2 > 0
    if not keep.any():
        return None
    mean = cross[keep].sum(axis=0)
    if not np.linalg.norm(mean) > 0:
        return None
    R = frame_from_normal(mean)
    cos_tilt = (cross[keep] @ R[:, 2]) / area2[keep]
    if np.any(cos_tilt <= math.cos(MAX_FACE_TILT_RAD)):
        return None  # folded over or seen edge-on: not a height field here
    origin = v.mean(axis=0)
    uvz = (v - origin) @ R
    if spacing_m is None:
        edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).ravel()
        spacing_m = SPACING_PER_EDGE * float(np.median(edges[edges > 0]))
    lo, hi = uvz[:, :2].min(axis=0), uvz[:, :2].max(axis=0)
    spacing_m = max(spacing_m, float((hi - lo).max()) / (MAX_SIDE_SAMPLES - 1))
    n = np.maximum(np.ceil((hi - lo) / spacing_m).astype(int) + 1, 2)
    try:
        interp = LinearTriInterpolator(Triangulation(uvz[:, 0], uvz[:, 1], f[keep]), uvz[:, 2])
    except (ValueError, RuntimeError):
        return None  # degenerate footprint (all vertices on a line, repeated points)
    gu, gv = np.meshgrid(
        lo[0] + spacing_m * np.arange(n[0]), lo[1] + spacing_m * np.arange(n[1]), indexing="ij"
    )
    heights = np.ma.filled(interp(gu, gv).astype(float), np.nan)
    if not np.isfinite(heights).any():
        return None
    return HeightGrid(
        origin_m=origin, R_fulcrum_patch=R, u0_m=float(lo[0]), v0_m=float(lo[1]), spacing_m=spacing_m,
        heights_m=heights,
    )  # fmt: skip
