"""The scope's picture: the capsule's ray hits in closed form, the shaft drawn only where a brute-force
supersampling of every pixel draws it, and the picture read from a snapshot of the world."""

import numpy as np
import pytest

from console.sim.world import World
from console.vision.scope_frame import (
    SHAFT_RADIUS_M,
    SHAFT_SUPERSAMPLE,
    capsule_depth,
    draw_shaft,
    frame_inputs,
    render_frame,
)
from console.vision.synthetic import laparoscope_intrinsics
from console.vision.tissue_scene import tissue_scene


def test_capsule_hits_in_closed_form():
    """A shaft along x from the origin to x = 0.1, radius 5 mm; rays from (0.05, 0, -0.1)."""
    p0, p1, r = np.zeros(3), np.array([0.1, 0.0, 0.0]), 0.005
    o = np.array([0.05, 0.0, -0.1])
    dirs = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.1, 1.0], [0.053, 0.0, 0.1]])
    t, n = capsule_depth(o, dirs, p0, p1, r)
    assert t[0] == pytest.approx(0.1 - r) and n[0] == pytest.approx([0.0, 0.0, -1.0])
    assert np.isinf(t[1]) and np.isinf(t[2])  # away from it; passes 10 mm beside it
    # Aimed just past the tip, at (0.103, 0, 0): the rounded end is hit, its normal away from the tip.
    hit = o + t[3] * dirs[3]
    assert np.linalg.norm(hit - p1) == pytest.approx(r) and n[3] == pytest.approx((hit - p1) / r)


def _brute_force(image, depth, intr, T, tip):
    """Every pixel supersampled, as draw_shaft does on its footprint only."""
    H, W = depth.shape
    s = SHAFT_SUPERSAMPLE
    offs = (np.arange(s) + 0.5) / s - 0.5
    v, u = np.divmod(np.arange(H * W), W)
    uu = (u[:, None, None] + offs[None, None, :]).repeat(s, 1).reshape(-1)
    vv = (v[:, None, None] + offs[None, :, None]).repeat(s, 2).reshape(-1)
    rays = np.stack([(uu - intr.cx_px) / intr.fx_px, (vv - intr.cy_px) / intr.fy_px, np.ones_like(uu)], -1)
    t, _ = capsule_depth(T[:3, 3], rays @ T[:3, :3].T, np.zeros(3), tip, SHAFT_RADIUS_M)
    tissue = np.where(np.isfinite(depth), depth, np.inf).reshape(-1).repeat(s * s)
    covered = (t < tissue).reshape(H, W, s * s).any(2) & intr.fov_mask()
    return covered


@pytest.mark.parametrize("tip", [(0.0, 0.0, 0.1), (0.02, -0.015, 0.11), (-0.03, 0.01, 0.09)])
def test_the_shaft_is_drawn_exactly_where_a_brute_force_supersampling_sees_it(tip):
    w = World()
    snap = w.snapshot()
    inputs = frame_inputs(snap)
    intr = laparoscope_intrinsics(160, 128)
    depth = np.full((128, 160), 0.07, np.float32)  # a flat wall 70 mm from the lens
    image = np.full((128, 160, 3), 7, np.uint8)
    drawn = draw_shaft(image, depth, intr, inputs.T_fulcrum_cam, np.array(tip))
    covered = _brute_force(image, depth, intr, inputs.T_fulcrum_cam, np.array(tip))
    changed = (drawn != image).any(2)
    assert covered.sum() > 50
    assert not (changed & ~covered).any()  # nothing drawn off the shaft
    # Everywhere the shaft covers a pixel it is drawn (a sliver of a dark edge may round back to 7).
    assert (covered & ~changed).sum() <= 0.02 * covered.sum()


def test_the_picture_of_a_snapshot_shows_the_tip_where_the_camera_arm_says():
    snap = World().snapshot()
    assert snap["camera"]["tool_in_view"]
    inputs = frame_inputs(snap)
    assert inputs.p_fulcrum_tip_m == pytest.approx(snap["slave"]["pose"]["position_m"])
    image = render_frame(tissue_scene(snap["tissue"]), inputs, (160, 128))
    intr = laparoscope_intrinsics(160, 128)
    x, y, z = inputs.T_fulcrum_cam[:3, :3].T @ (inputs.p_fulcrum_tip_m - inputs.T_fulcrum_cam[:3, 3])
    u, v = round(intr.fx_px * x / z + intr.cx_px), round(intr.fy_px * y / z + intr.cy_px)
    b, _g, r = image[v, u - 2].astype(int)  # just behind the tip, on the shaft: grey, not red
    assert abs(b - r) < 25 and r > 60
    with pytest.raises(ValueError, match="no camera arm"):
        frame_inputs({k: v for k, v in snap.items() if k != "camera"})
