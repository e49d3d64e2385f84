"""``GET /api/camera/frame.png`` over the real World, in this process: a PNG of the asked size showing the
tissue and the instrument, another picture when the scope moves, and the operator's delayed one (the scope
where it was one backward delay ago); a bad size is 422 naming the parameter."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from api_fake_world import AUTH, TOKEN, VIEWER_URL, InlineLoop
from fastapi.testclient import TestClient

from console.api import create_app
from console.sim import camera_arm
from console.sim.liveconfig import CameraConfig
from console.sim.world import World
from console.vision.scope_frame import FrameInputs, frame_inputs, render_frame
from console.vision.synthetic import laparoscope_intrinsics, render_view
from console.vision.tissue_scene import tissue_scene

SIZE = (160, 128)
#: The arm's pan speed is 30 degrees/s: this step takes it 95 ms.
PAN_STEP_RAD = 0.05


@pytest.fixture
def world_loop():
    loop = InlineLoop(World())
    loop.run(100)
    return loop


@pytest.fixture
def cam(world_client):
    return world_client


def frame(cam, size=SIZE) -> tuple[np.ndarray, dict]:
    r = cam.get("/api/camera/frame.png", params={"width_px": size[0], "height_px": size[1]})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    image = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    return image, r.headers


def expected(joints: dict, snap: dict, size=SIZE) -> np.ndarray:
    """The picture of the scope at ``joints`` (the arm's FK), the tissue and tip of ``snap``, made here."""
    T = camera_arm.holder(CameraConfig()).T_fulcrum_cam(camera_arm.ScopeJoints(**joints))
    tip = np.asarray(snap["slave"]["pose"]["position_m"])
    return render_frame(tissue_scene(snap["tissue"]), FrameInputs(T, 68.0, tip), size)


def diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.abs(a.astype(float) - b.astype(float))))


def test_the_frame_is_a_png_of_the_asked_size_showing_the_tissue_and_the_instrument(cam, world_loop):
    image, headers = frame(cam)
    assert image.shape == (SIZE[1], SIZE[0], 3)
    centre = image[40:90, 40:120].astype(float)
    # Tissue: lit, reddish (BGR), textured; the corners are the scope's black tube.
    assert centre[..., 2].mean() > 100 and centre[..., 2].mean() > 1.5 * centre[..., 1].mean()
    assert centre.std() > 5 and image[:4, :4].max() < 20
    # The instrument: grey pixels (B close to R) where the tissue alone is red.
    snap = world_loop.snapshot()
    f = frame_inputs(snap)
    tissue_only = render_view(
        tissue_scene(snap["tissue"]), laparoscope_intrinsics(*SIZE), f.T_fulcrum_cam, supersample=1
    ).image
    changed = np.abs(image.astype(int) - tissue_only).max(2) > 40
    grey = np.abs(image[..., 0].astype(int) - image[..., 2]) < 25
    assert changed.sum() > 200 and grey[changed].mean() > 0.9
    assert float(headers["x-video-delay-ms"]) == 0.0
    default = cam.get("/api/camera/frame.png")
    assert cv2.imdecode(np.frombuffer(default.content, np.uint8), cv2.IMREAD_COLOR).shape == (256, 320, 3)


def test_the_frame_changes_when_the_scope_moves_and_is_the_arms_view(cam, world_loop):
    before, _ = frame(cam)
    snap = world_loop.snapshot()
    assert diff(before, expected(snap["camera"]["joints"], snap)) < 0.5
    assert cam.patch("/api/camera", json={"joints": {"pan_rad": 0.1, "tilt_rad": -0.05}}).status_code == 200
    snap = world_loop.run(400)
    assert not snap["camera"]["moving"]
    after, _ = frame(cam)
    assert diff(after, before) > 10
    assert diff(after, expected(snap["camera"]["joints"], snap)) < 0.5


def test_the_frame_is_the_operators_delayed_one(cam, world_loop):
    r = cam.patch("/api/config", json={"delay_ms": {"backward": 200}, "camera": {"video_latency_ms": 50}})
    assert r.status_code == 200, r.text
    old = world_loop.run(400)
    old_joints = dict(old["camera"]["joints"])
    assert cam.patch("/api/camera", json={"joints": {"pan_rad": PAN_STEP_RAD}}).status_code == 200
    live = world_loop.run(150)  # arrived after 95 ms; the video is 250 ms late
    assert not live["camera"]["moving"] and live["camera"]["joints"]["pan_rad"] == pytest.approx(PAN_STEP_RAD)

    image, headers = frame(cam)
    assert float(headers["x-video-delay-ms"]) == pytest.approx(250.0)
    assert float(headers["x-shown-time-s"]) == pytest.approx(live["time_s"] - 0.25, abs=0.011)
    assert diff(image, expected(old_joints, old)) < 0.5  # the scope where it was
    assert diff(image, expected(live["camera"]["joints"], live)) > 5

    live = world_loop.run(300)  # the video catches up with the move
    image, _ = frame(cam)
    assert diff(image, expected(live["camera"]["joints"], live)) < 0.5


BAD = {
    "too narrow": ({"width_px": 10}, "width_px", "greater than or equal to 64"),
    "too tall": ({"height_px": 5000}, "height_px", "less than or equal to 640"),
    "not a number": ({"width_px": "wide"}, "width_px", "valid integer"),
    "fraction": ({"height_px": "12.5"}, "height_px", "valid integer"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_a_bad_size_is_422_naming_the_parameter(cam, name):
    params, field, fragment = BAD[name]
    r = cam.get("/api/camera/frame.png", params=params)
    assert r.status_code == 422, r.text
    assert any(d["loc"] == ["query", field] for d in r.json()["detail"]), r.text
    assert fragment in r.text


def test_a_tissue_that_cannot_be_rendered_is_409_and_the_frame_needs_the_token(client, anon):
    """The suite's fake world (tests/api/conftest.py) has no tissue model to render."""
    assert anon.get("/api/camera/frame.png").status_code == 401
    r = client.get("/api/camera/frame.png")
    assert r.status_code == 409 and "cannot render the current tissue" in r.json()["detail"], r.text


def test_over_the_real_loop_process_the_frame_is_one_video_delay_old():
    """The loop client keeps every snapshot of the last seconds: the frame is as late as the video."""
    from console.sim.client import LoopClient

    with LoopClient() as loop:
        app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL)
        with TestClient(app) as c:
            c.headers.update(AUTH)
            assert c.patch("/api/config", json={"delay_ms": {"backward": 300}}).status_code == 200
            loop.wait_snapshot(lambda s: s["time_s"] > 0.5 and s["delay_ms"]["backward"] == 300, 10.0)
            before = loop.snapshot()["time_s"]
            r = c.get("/api/camera/frame.png")
            assert r.status_code == 200 and r.headers["content-type"] == "image/png", r.text
            assert float(r.headers["x-video-delay-ms"]) == 300.0
            shown = float(r.headers["x-shown-time-s"])
            # The live time when the picture was chosen lies between the two reads.
            assert before - 0.3 - 0.011 <= shown <= loop.snapshot()["time_s"] - 0.3 + 1e-9
            assert len(loop.history) > 50
