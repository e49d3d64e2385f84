"""From a depth map to what the rest of the console uses: a coloured point cloud and a triangle mesh, in the
camera frame or registered in the robot's fulcrum frame (the tissue surface for display and for contact)."""

from __future__ import annotations

import math

import numpy as np
import trimesh

from console.vision.camera import Intrinsics
from console.vision.pose import transform_points

#: Triangles across a relative depth jump larger than this are dropped: they would bridge an occlusion.
MAX_RELATIVE_JUMP = 0.05
#: Default triangle budget: enough for a 640x480 map at a 2 px step, light enough to stream to the browser.
DEFAULT_MAX_TRIANGLES = 150_000


def depth_to_points(depth_m: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Back-project the finite pixels of a depth map: points ``X_cam = z K^-1 [u, v, 1]`` (N, 3) float32 and
    their flat pixel indices (N,), row-major."""
    if depth_m.shape != (intrinsics.height_px, intrinsics.width_px):
        raise ValueError(
            f"depth shape {depth_m.shape} does not match the intrinsics' {intrinsics.size[::-1]}"
        )
    v, u = np.nonzero(np.isfinite(depth_m))
    z = depth_m[v, u].astype(np.float32)
    # Per-column and per-row ray slopes, gathered: cheaper than arithmetic on a million pixel indices.
    xr = ((np.arange(intrinsics.width_px) - intrinsics.cx_px) / intrinsics.fx_px).astype(np.float32)
    yr = ((np.arange(intrinsics.height_px) - intrinsics.cy_px) / intrinsics.fy_px).astype(np.float32)
    pts = np.empty((len(z), 3), np.float32)
    pts[:, 0] = xr[u] * z
    pts[:, 1] = yr[v] * z
    pts[:, 2] = z
    return pts, v * intrinsics.width_px + u


def register_points(points_cam: np.ndarray, T_fulcrum_cam: np.ndarray) -> np.ndarray:
    """Points (N, 3) in the camera frame expressed in the fulcrum frame (``T_fulcrum_cam`` maps camera
    coordinates to fulcrum coordinates, e.g. from the scope holder's kinematics)."""
    T = np.asarray(T_fulcrum_cam, float)
    if T.shape != (4, 4):
        raise ValueError(f"T_fulcrum_cam must be 4x4, got {T.shape}")
    return transform_points(T, np.asarray(points_cam, float))


def image_colors(image: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """RGB uint8 (N, 3) of flat pixel indices of a BGR (or grey) image."""
    flat = image.reshape(-1, 1) if image.ndim == 2 else image.reshape(-1, image.shape[2])
    c = flat[idx]
    return np.repeat(c, 3, axis=1) if c.shape[1] == 1 else c[:, 2::-1].copy()


def rgb_of(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """RGB uint8 (N, 3) of the pixels under ``mask`` (row-major, as :func:`depth_to_points` orders them)."""
    c = image[mask]
    return np.repeat(c[:, None], 3, axis=1) if c.ndim == 1 else np.ascontiguousarray(c[:, 2::-1])


def depth_mesh(
    depth_m: np.ndarray,
    image: np.ndarray,
    intrinsics: Intrinsics,
    *,
    T_fulcrum_cam: np.ndarray | None = None,
    max_triangles: int = DEFAULT_MAX_TRIANGLES,
    step_px: int | None = None,
) -> trimesh.Trimesh:
    """Triangle mesh of a depth map on a decimated pixel grid, with vertex colours from ``image``.

    Grid nodes every ``step_px`` pixels (by default the smallest step that keeps the triangle count at or
    under ``max_triangles``); each grid cell with four valid corners gives two triangles unless its depths
    differ by more than :data:`MAX_RELATIVE_JUMP`. Faces wind so their normals point at the camera. The mesh
    is in the camera frame, or in the fulcrum frame when ``T_fulcrum_cam`` is given."""
    h, w = depth_m.shape
    if step_px is None:
        step_px = max(1, math.ceil(math.sqrt(2.0 * h * w / max(max_triangles, 2))))
    rows = np.arange(0, h, step_px)
    cols = np.arange(0, w, step_px)
    z = depth_m[np.ix_(rows, cols)].astype(np.float64)
    gh, gw = z.shape
    node = np.full((gh, gw), -1, np.int64)
    ok = np.isfinite(z)
    node[ok] = np.arange(int(ok.sum()))
    uu, vv = np.meshgrid(cols, rows)
    zv = z[ok]
    verts = np.column_stack(
        [
            (uu[ok] - intrinsics.cx_px) / intrinsics.fx_px * zv,
            (vv[ok] - intrinsics.cy_px) / intrinsics.fy_px * zv,
            zv,
        ]
    )
    a, b = node[:-1, :-1], node[:-1, 1:]  # (r, c), (r, c+1)
    c, d = node[1:, :-1], node[1:, 1:]  # (r+1, c), (r+1, c+1)
    za, zb, zc, zd = z[:-1, :-1], z[:-1, 1:], z[1:, :-1], z[1:, 1:]
    with np.errstate(invalid="ignore"):
        zmax = np.fmax(np.fmax(za, zb), np.fmax(zc, zd))
        zmin = np.fmin(np.fmin(za, zb), np.fmin(zc, zd))
        cell = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0) & (zmax - zmin <= MAX_RELATIVE_JUMP * zmin)
    # Image x right, y down, z forward: (a, c, b) turns from +y to +x, a normal towards -z (the camera).
    faces = np.concatenate(
        [np.stack([a[cell], c[cell], b[cell]], 1), np.stack([b[cell], c[cell], d[cell]], 1)]
    )
    pix = (vv[ok] * w + uu[ok]).astype(np.int64)
    colors = np.column_stack([image_colors(image, pix), np.full(len(pix), 255, np.uint8)])
    if T_fulcrum_cam is not None:
        verts = register_points(verts, T_fulcrum_cam)
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, vertex_colors=colors, process=False)
    # Vertices that ended up in no triangle (isolated valid nodes) only weigh on the stream.
    mesh.remove_unreferenced_vertices()
    return mesh
