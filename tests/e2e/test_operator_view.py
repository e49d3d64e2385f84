"""The operator's view in a real headless Chromium over the real loop: the browser that chooses it looks
through the robot-held scope, one video delay late (the backward delay and the video's own latency); the
other keeps the lab view; a drag to the right in it moves the instrument right on the canvas."""

from __future__ import annotations

import time

import numpy as np
import pytest
import viser

from console.sim.client import LoopClient
from console.sim.commands import Enable, PatchConfig, SetCamera
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI, layout
from console.ui.operator_view import scope_camera
from console.ui.page import pull, scene_canvas_box, to_pixels
from console.ui.view_hand import SCALE_M, R_world_cam, rest_pose
from tests.e2e.conftest import ARTIFACTS, chromium, open_console

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console():
    with LoopClient() as loop:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        ui = ConsoleUI(server, loop, controllers=CONTROLLERS).start()
        yield ui, loop
        ui.stop()
        server.stop()


def _camera_of(server, page_index: int):
    return list(server.get_clients().values())[page_index].camera


def test_one_browser_looks_through_the_scope_a_video_delay_late(console):
    ui, loop = console
    loop.call(PatchConfig({"delay_ms": {"forward": 100, "backward": 100}}))
    loop.call(SetCamera({"video_latency_ms": 50}))  # the video: 100 ms back plus 50 ms of its own
    with chromium() as browser:
        a = open_console(browser, ui.server)
        open_console(browser, ui.server, clients=2)  # B watches in the lab view
        lab = np.asarray(_camera_of(ui.server, 1).position).copy()
        a.get_by_text("Operator's", exact=True).click()
        scope, *_ = scope_camera(loop.snapshot())
        deadline = time.monotonic() + 30
        while np.linalg.norm(np.asarray(_camera_of(ui.server, 0).position) - scope) > 1e-3:
            assert time.monotonic() < deadline, "the operator's camera never reached the scope"
            time.sleep(0.2)
        view = next(iter(ui.operator.views.values()))
        ages = []
        for _ in range(40):  # the drawing's age, read between frames: the delay plus up to a frame
            ages.append(loop.snapshot()["time_s"] - view.shown_time_s)
            time.sleep(0.025)
        assert 0.15 - 0.005 < min(ages) < 0.15 + 0.03, ages  # one video delay: 150 ms
        assert float(np.median(ages)) < 0.15 + 0.1, ages
        assert np.allclose(_camera_of(ui.server, 1).position, lab)  # B keeps its lab view
        # A sees through the scope's circle (its mask on its camera); the lab sees the ghost of A's picture.
        assert view.mask.visible and np.allclose(view.mask.position, scope, atol=1e-3)
        assert ui.ghost.frame.visible and ui.ghost.shown_time_s < loop.snapshot()["time_s"] - 0.14
        ARTIFACTS.mkdir(exist_ok=True)
        a.screenshot(path=str(ARTIFACTS / "console_operator_view.png"))
        a.get_by_text("Lab", exact=True).click()
        deadline = time.monotonic() + 15
        while ui.operator.views:
            assert time.monotonic() < deadline
            time.sleep(0.1)
    loop.call(SetCamera({"video_latency_ms": 0}))


def _grey_near(page, u: float, v: float, half_px: int = 40) -> float:
    """The fraction of grey pixels (the instrument: the tissue is pink, the mask black) around a point."""
    import cv2

    image = cv2.imdecode(np.frombuffer(page.screenshot(), np.uint8), cv2.IMREAD_COLOR).astype(int)
    crop = image[max(int(v) - half_px, 0) : int(v) + half_px, max(int(u) - half_px, 0) : int(u) + half_px]
    b, g, r = crop[..., 0], crop[..., 1], crop[..., 2]
    grey = (abs(r - g) < 25) & (abs(g - b) < 25) & (r > 60) & (r < 235)
    return float(grey.mean())


def _grey_centre_u(page, u: float, v: float, half_px: int = 90) -> float:
    """The mean column (page pixels) of the grey pixels (the instrument) around a point."""
    import cv2

    image = cv2.imdecode(np.frombuffer(page.screenshot(), np.uint8), cv2.IMREAD_COLOR).astype(int)
    left, top = max(int(u) - half_px, 0), max(int(v) - half_px, 0)
    crop = image[top : int(v) + half_px, left : int(u) + half_px]
    b, g, r = crop[..., 0], crop[..., 1], crop[..., 2]
    grey = (abs(r - g) < 25) & (abs(g - b) < 25) & (r > 60) & (r < 235)
    assert grey.any(), "no instrument drawn near its tip"
    return left + float(np.nonzero(grey)[1].mean())


def _tip_world(snap: dict) -> np.ndarray:
    T = layout.T_WORLD_FULCRUM
    return T[:3, :3] @ np.asarray(snap["slave"]["pose"]["position_m"]) + T[:3, 3]


def test_a_drag_to_the_right_in_the_operators_view_moves_the_tool_right_on_the_canvas(console):
    ui, loop = console
    loop.call(PatchConfig({"delay_ms": {"forward": 0, "backward": 0}}))
    loop.call(SetCamera({"mapping_frame": "scope", "joints": {"roll_rad": 0.6, "pan_rad": 0.1}}))
    time.sleep(3.0)  # the arm gets there
    with chromium() as browser:
        page = open_console(browser, ui.server)
        page.get_by_text("Operator's", exact=True).click()
        deadline = time.monotonic() + 30
        while True:
            scope, *_ = scope_camera(loop.snapshot())
            if np.linalg.norm(np.asarray(_camera_of(ui.server, 0).position) - scope) < 1e-3:
                break
            assert time.monotonic() < deadline, "the operator's camera never reached the scope"
            time.sleep(0.2)
        time.sleep(1.0)
        if loop.snapshot()["mode"] == "holding":  # a loop starved past its watchdog by a busy machine holds
            loop.call(Enable())
        camera, box = _camera_of(ui.server, 0), scene_canvas_box(page)
        snap = loop.snapshot()
        u0, v0 = to_pixels(camera, _tip_world(snap), box)
        assert box["x"] < u0 < box["x"] + box["width"] and box["y"] < v0 < box["y"] + box["height"]
        assert snap["camera"]["tool_in_view"]
        assert _grey_near(page, u0, v0) > 0.05, "no instrument drawn where its tip projects"
        drawn0 = _grey_centre_u(page, u0, v0)
        rest, _ = rest_pose(snap["camera"])
        grab = rest + R_world_cam(snap["camera"]) @ np.array([0.8 * SCALE_M, 0.0, 0.0])  # the red arrow
        x, y = to_pixels(camera, grab, box)
        sent = ui.gizmo.sent
        pull(page, x, y, 0.0, 6, dx_px=8.0)
        time.sleep(2.0)  # the hand pulls the handle, the slave follows, the view redraws
        u1, v1 = to_pixels(_camera_of(ui.server, 0), _tip_world(loop.snapshot()), box)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "console_operator_drag.png"))
        assert ui.gizmo.sent > sent, f"the drag at {(x, y)} sent nothing"
        after = loop.snapshot()
        assert u1 - u0 > 15.0, (u0, u1, after["mode"])
        assert abs(v1 - v0) < 0.3 * (u1 - u0)
        # ... and on the canvas itself: the instrument's grey pixels moved right.
        assert _grey_centre_u(page, u0, v0) - drawn0 > 5.0, (drawn0, u0, u1)
