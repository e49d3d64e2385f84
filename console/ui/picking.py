"""A click's ray onto the drawn tissue: the point a browser picked, in the fulcrum frame.

The scene draws the tissue as a triangle patch (:class:`~console.ui.tissue.Patch`); a click picks the point
of that patch the ray meets first (Moller-Trumbore, every triangle at once), lifted along the surface's
normal so that a waypoint sits on or above the tissue the loop knows, not inside it between grid nodes.

References: Moller and Trumbore, "Fast, minimum storage ray-triangle intersection", JGT 2(1), 1997.
"""

from __future__ import annotations

import numpy as np

from console.ui.tissue import Patch

#: Rays nearly parallel to a triangle (|det| below this) miss it.
PARALLEL_EPS = 1e-12


def ray_hit(patch: Patch, origin_m, direction) -> tuple[np.ndarray, np.ndarray] | None:
    """``(point, unit normal)`` where the ray (fulcrum frame) first meets ``patch``, or None if it misses.
    The normal is the hit triangle's, turned to the patch's outward side (towards the tool)."""
    o = np.asarray(origin_m, dtype=float)
    d = np.asarray(direction, dtype=float)
    assert o.shape == (3,) and d.shape == (3,), f"a ray is two (3,) vectors, got {o.shape}, {d.shape}"
    tri = np.asarray(patch.vertices, dtype=float)[patch.faces]  # (F, 3, 3)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > PARALLEL_EPS
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not np.any(hit):
        return None
    i = int(np.flatnonzero(hit)[np.argmin(t[hit])])
    n = np.cross(e1[i], e2[i])
    n /= np.linalg.norm(n)
    outward = np.asarray(patch.normals, dtype=float)[patch.faces[i]].mean(axis=0)
    if n @ outward < 0:
        n = -n
    return o + t[i] * d, n


def pick(patch: Patch | None, origin_m, direction, lift_m: float = 0.0) -> np.ndarray | None:
    """The picked point ``lift_m`` above where the ray meets ``patch`` (None: no patch, or a miss)."""
    if patch is None:
        return None
    got = ray_hit(patch, origin_m, direction)
    if got is None:
        return None
    point, normal = got
    return point + lift_m * normal
