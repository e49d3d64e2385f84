"""The operator's hand in the operator's view: a drag along the screen moves the master as a hand in front
of the screen, and with the hand mapped in the scope's view the tool moves as the gizmo did."""

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.orientation import R_VIEW_MASTER
from console.sim.world import World
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI, layout
from console.ui.view_hand import REST_CAM_M, R_world_cam, master_target, rest_pose
from tests.ui.fakes import InlineLoop
from tests.ui.wsclient import RawClient


def test_the_resting_hand_sits_in_front_of_the_lens_with_its_arrows_along_the_screen():
    w = World()
    w.handle(cmd.SetCamera({"joints": {"pan_rad": 0.2, "roll_rad": 0.7}}))
    for _ in range(2000):
        w.step()
    camera = w.snapshot()["camera"]
    position, wxyz = rest_pose(camera)
    T = layout.T_WORLD_FULCRUM
    lens = T[:3, :3] @ np.asarray(camera["pose"]["position_m"]) + T[:3, 3]
    R = R_world_cam(camera)
    assert np.allclose(R.T @ (position - lens), REST_CAM_M)
    import viser.transforms as vtf

    assert np.allclose(vtf.SO3(wxyz).as_matrix(), R)


@pytest.mark.parametrize("seed", range(3))
def test_with_the_scope_mapping_the_tool_moves_as_the_hand_was_dragged(seed):
    rng = np.random.default_rng(seed)
    w = World()
    joints = {
        "pan_rad": rng.uniform(-0.3, 0.3),
        "tilt_rad": rng.uniform(-0.3, 0.3),
        "roll_rad": rng.uniform(-3, 3),
    }
    w.handle(cmd.SetCamera({"mapping_frame": "scope", "joints": joints}))
    for _ in range(3000):
        w.step()
    snap = w.snapshot()
    R = R_world_cam(snap["camera"])
    drag_cam = np.array([0.006, -0.003, 0.002])  # right, up a little, into the picture
    p = master_target(snap["master"]["target"]["position_m"], R @ drag_cam, R, w.config.scale)
    tip = w.slave.T_measured[:3, 3].copy()
    w.set_target(p)
    for _ in range(2000):
        w.step()
    R_fulcrum_cam = layout.T_WORLD_FULCRUM[:3, :3].T @ R
    moved = w.slave.T_measured[:3, 3] - tip
    assert np.linalg.norm(moved - R_fulcrum_cam @ drag_cam) < 0.1 * np.linalg.norm(drag_cam)


def test_a_drag_of_the_hand_moves_the_master_target_through_the_one_driver_rule(server):
    loop = InlineLoop(World())
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS)
    try:
        with RawClient(server) as a:
            ui.operator.choose(a.handle, True)
            ui.publish(loop.run(10))
            hand = ui.operator.views[a.handle.client_id].hand
            assert hand is not None
            start = np.array(loop.world.target_p)
            rest, _ = rest_pose(loop.snapshot()["camera"])
            R = R_world_cam(loop.snapshot()["camera"])
            hand.drag("start", rest)
            hand.drag("update", rest + R @ np.array([0.01, 0.0, 0.0]))
            hand.drag("end", rest + R @ np.array([0.01, 0.0, 0.0]))
            moved = np.array(loop.world.target_p) - start
            assert np.allclose(moved, R_VIEW_MASTER.T @ np.array([0.01, 0.0, 0.0]) / loop.world.config.scale)
            assert ui.gizmo.driver == a.handle.client_id
            assert np.allclose(hand.controls.position, rest)  # back at rest after the drag
    finally:
        ui.stop()
