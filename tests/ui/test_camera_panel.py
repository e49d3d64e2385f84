"""The Camera tab over the real world: its sliders drive the camera arm and its config, and follow them."""

import math

import pytest

from console.sim import commands as cmd
from console.sim.world import World
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI
from tests.ui.fakes import InlineLoop, registry


@pytest.fixture
def world_ui(server):
    loop = InlineLoop(World())
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS)
    yield ui, loop
    ui.stop()


def test_a_loop_without_a_camera_arm_has_no_camera_tab(server):
    ui = ConsoleUI(server, InlineLoop(), controllers=registry())
    try:
        assert ui.camera is None
    finally:
        ui.stop()


def test_the_sliders_drive_the_arm_and_the_config_and_follow_a_change_made_elsewhere(world_ui):
    ui, loop = world_ui
    panel = ui.camera
    panel.sliders["pan_rad"].value = 10.0  # a browser's move (callbacks run, as for a user's change)
    assert loop.world.camera.target[0] == pytest.approx(math.radians(10.0))
    snap = loop.run(2000)  # the arm gets there at its bounded speed
    assert snap["camera"]["joints"]["pan_rad"] == pytest.approx(math.radians(10.0))
    loop.call(cmd.SetCamera({"joints": {"insertion_m": 0.08}, "video_latency_ms": 120.0}))  # over REST
    ui.publish(loop.run(10))
    assert panel.sliders["insertion_m"].value == pytest.approx(80.0)
    bound = {b.path[-1]: b.handle for b in ui.bindings._bindings if b.path[0] == "camera"}
    assert bound["video_latency_ms"].value == pytest.approx(120.0)  # the change made elsewhere, shown
    bound["fov_deg"].value = 80.0
    assert loop.world.config.camera.fov_deg == 80.0


def test_a_target_beyond_the_limits_is_refused_and_nothing_moves(world_ui):
    ui, loop = world_ui
    before = list(loop.world.camera.target)
    ui.camera.sliders["tilt_rad"].value = 80.0  # beyond the slider's own range, as a script could set it
    assert loop.world.camera.target == before
    assert ui.bindings.last_error is not None


def test_the_mode_the_pedal_and_the_mapping_frame_drive_the_world(world_ui):
    ui, loop = world_ui
    bound = {b.path[-1]: b.handle for b in ui.bindings._bindings if b.path[0] == "camera"}
    bound["mode"].value = "clutch"
    bound["mapping_frame"].value = "scope"
    assert (loop.world.config.camera.mode, loop.world.config.camera.mapping_frame) == ("clutch", "scope")
    ui.camera.pedal.value = True
    assert loop.world.camera_pedal
    ui.publish(loop.run(20))
    assert ui.camera.pedal.value is True and "clutch camera" in ui.camera.view.content
    bound["mode"].value = "fixed"  # the pedal is let go with the clutch mode, and the box follows
    ui.publish(loop.run(20))
    assert not loop.world.camera_pedal and ui.camera.pedal.value is False


def test_the_pedal_outside_the_clutch_mode_is_refused_and_the_box_clears(world_ui):
    ui, loop = world_ui
    ui.camera.pedal.value = True
    assert not loop.world.camera_pedal
    assert ui.bindings.last_error is not None and "clutch mode" in ui.bindings.last_error[1]
    ui.publish(loop.run(20))
    assert ui.camera.pedal.value is False


def test_a_click_ray_in_the_world_frame_reaches_the_loop_in_the_fulcrum_frame():
    from console.ui import layout
    from console.ui.camera_panel import fulcrum_ray

    T = layout.T_WORLD_FULCRUM
    origin, direction = fulcrum_ray(T[:3, 3] + T[:3, :3] @ [0.01, 0.0, 0.0], T[:3, :3] @ [0.0, 0.0, 1.0])
    assert origin == pytest.approx((0.01, 0.0, 0.0)) and direction == pytest.approx((0.0, 0.0, 1.0))


def test_a_shift_click_on_the_tissue_in_a_page_points_the_scope_there(server, world_ui):
    """The page's shift+click (a real websocket client's pointer message) reaches the loop as LookAtRay."""
    import time

    import numpy as np

    from console.ui import layout
    from tests.ui.wsclient import RawClient

    _ui, loop = world_ui
    T = layout.T_WORLD_FULCRUM
    point = np.array([0.01, -0.01, 0.112])  # near the top of the default bump
    origin = T[:3, 3]
    with RawClient(server) as page:
        page.click(origin, T[:3, :3] @ point, modifier="shift")
        deadline = time.monotonic() + 5
        while loop.world.config.camera.mode != "look_at":
            assert time.monotonic() < deadline, "the shift+click never reached the loop"
            time.sleep(0.02)
    assert any(isinstance(c, cmd.LookAtRay) for c in loop.sent)
    hit = np.array(loop.world.config.camera.look_at_m)
    assert np.linalg.norm(np.cross(hit, point)) / np.linalg.norm(point) < 1e-6  # on the click's ray
    assert 0.10 < hit[2] < 0.12  # where the ray meets the tissue
