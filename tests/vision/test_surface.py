"""Depth map to point cloud and mesh, in the camera frame and registered in the fulcrum frame."""

import numpy as np
import pytest
import trimesh

from console.vision import depth_mesh, depth_to_points, reconstruct, register_points
from console.vision.pose import transform_points


@pytest.fixture(scope="module")
def rec(pair640):
    return reconstruct(pair640.image1, pair640.image2, pair640.intrinsics, pair640.motion)


def test_points_project_back_to_their_pixels(rec):
    intr = rec.intrinsics
    pts = rec.points.astype(float)
    u = intr.fx_px * pts[:, 0] / pts[:, 2] + intr.cx_px
    v = intr.fy_px * pts[:, 1] / pts[:, 2] + intr.cy_px
    _, idx = depth_to_points(rec.depth_m, intr)
    np.testing.assert_allclose(u, idx % intr.width_px, atol=1e-3)
    np.testing.assert_allclose(v, idx // intr.width_px, atol=1e-3)
    assert rec.points.shape == (rec.valid.sum(), 3) and rec.colors.shape == (rec.valid.sum(), 3)
    assert rec.colors.dtype == np.uint8


def test_colours_are_rgb_of_the_first_image(rec, pair640):
    _, idx = depth_to_points(rec.depth_m, rec.intrinsics)
    bgr = pair640.image1.reshape(-1, 3)[idx]
    np.testing.assert_array_equal(rec.colors, bgr[:, ::-1])


def test_registered_points_land_on_the_true_surface(rec, pair640):
    pts_f = rec.points_in(pair640.view1.T_fulcrum_cam)
    scene = pair640.scene
    u, v = scene.to_texel(pts_f[:, 0], pts_f[:, 1])
    h = scene.height_m[np.clip(np.rint(v).astype(int), 0, None), np.clip(np.rint(u).astype(int), 0, None)]
    assert np.median(np.abs(pts_f[:, 2] - h)) < 1e-3


def test_mesh_is_bounded_coloured_and_faces_the_camera(rec):
    mesh = rec.mesh(max_triangles=20_000)
    assert isinstance(mesh, trimesh.Trimesh)
    assert 5_000 < len(mesh.faces) <= 20_000
    assert mesh.visual.vertex_colors.shape == (len(mesh.vertices), 4)
    # Normals point back at the lens (towards -z in camera axes, roughly opposite the viewing ray).
    centres = mesh.triangles_center
    facing = np.einsum(
        "ij,ij->i", mesh.face_normals, -centres / np.linalg.norm(centres, axis=1, keepdims=True)
    )
    assert np.mean(facing > 0) > 0.99


def test_mesh_in_the_fulcrum_frame_is_the_camera_mesh_moved(rec, pair640):
    T = pair640.view1.T_fulcrum_cam
    cam = rec.mesh(max_triangles=5_000)
    ful = rec.mesh(T_fulcrum_cam=T, max_triangles=5_000)
    np.testing.assert_allclose(ful.vertices, transform_points(T, cam.vertices), atol=1e-12)
    np.testing.assert_array_equal(ful.faces, cam.faces)


def test_mesh_does_not_bridge_depth_jumps():
    depth = np.full((40, 40), 0.08, np.float32)
    depth[:, 20:] = 0.12  # a 50 % step
    image = np.zeros((40, 40, 3), np.uint8)
    from console.vision import Intrinsics

    intr = Intrinsics(50.0, 50.0, 19.5, 19.5, 40, 40)
    mesh = depth_mesh(depth, image, intr, step_px=1)
    z = mesh.vertices[mesh.faces][..., 2]
    assert np.all(z.max(1) - z.min(1) < 0.01)


def test_register_points_checks_the_pose_shape():
    with pytest.raises(ValueError, match="4x4"):
        register_points(np.zeros((3, 3)), np.eye(3))
