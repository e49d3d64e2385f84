"""``GET/PATCH /api/camera`` over the real World, in this process: the camera reads back, bad input is 422
naming the field and changes nothing, a target in an e-stop is 409, and ``GET /api/state`` has the camera."""

from __future__ import annotations

import pytest

from console.api.schemas import CameraPublic, StatePublic
from console.sim.commands import SetCamera


@pytest.fixture
def cam(world_client):
    return world_client


def test_get_camera_has_the_contract(cam):
    r = cam.get("/api/camera")
    assert r.status_code == 200, r.text
    body = CameraPublic.model_validate(r.json())
    assert body.mode == "fixed" and body.lens_angle_deg == 0.0 and body.fov_deg == 68.0
    assert body.video_latency_ms == 0.0 and body.tool_in_view is True


def test_patch_camera_goes_through_the_loop_and_reads_back(cam, world_loop):
    r = cam.patch(
        "/api/camera",
        json={"joints": {"pan_rad": 0.1}, "lens_angle_deg": 30, "fov_deg": 76, "video_latency_ms": 100,
              "mode": "fixed"},
    )  # fmt: skip
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["target"]["pan_rad"] == 0.1 and out["lens_angle_deg"] == 30.0
    assert (out["fov_deg"], out["video_latency_ms"]) == (76.0, 100.0)
    assert world_loop.world.camera.target[0] == 0.1
    assert cam.get("/api/camera").json()["target"] == out["target"]
    assert cam.get("/api/config").json()["camera"]["video_latency_ms"] == 100.0


def test_state_has_the_camera(cam):
    r = cam.get("/api/state")
    assert r.status_code == 200
    state = StatePublic.model_validate(r.json())
    assert state.camera is not None and state.camera.mode == "fixed"


BAD = {
    "lens angle 20": ({"lens_angle_deg": 20}, ["body", "lens_angle_deg"], "0, 30, 45"),
    "fov 100": ({"fov_deg": 100}, ["body", "fov_deg"], "less than or equal"),
    "nan fov": ('{"fov_deg": NaN}', ["body", "fov_deg"], "finite"),
    "nan joint": ('{"joints": {"pan_rad": NaN}}', ["body", "joints", "pan_rad"], "finite"),
    "pan beyond": ({"joints": {"pan_rad": 1.0}}, ["body", "joints", "pan_rad"], "less than or equal"),
    "insertion beyond": ({"joints": {"insertion_m": 0.3}}, ["body", "joints", "insertion_m"], "0.16"),
    "latency": ({"video_latency_ms": 900}, ["body", "video_latency_ms"], "500"),
    "lens into the tissue": (
        {"joints": {"insertion_m": 0.14}},
        ["body", "joints", "insertion_m"],
        "from the tissue",
    ),
    "look_at without a point": ({"mode": "look_at"}, ["body", "look_at_m"], "needs a point"),
    "look_at outside the cone": (
        {"mode": "look_at", "look_at_m": [0.3, 0.0, 0.1]},
        ["body", "look_at_m"],
        "reachable cone",
    ),
    "nan look_at": ('{"look_at_m": [0, NaN, 0.1]}', ["body", "look_at_m", 1], "finite"),
    "short look_at": ({"look_at_m": [0, 0.1]}, ["body", "look_at_m"], "at least 3"),
    "unknown frame": ({"mapping_frame": "tool"}, ["body", "mapping_frame"], "the frames: lab, scope"),
    "pedal in fixed": ({"pedal": True}, ["body", "pedal"], "clutch mode"),
    "unknown mode": ({"mode": "orbit"}, ["body", "mode"], "the modes: fixed, clutch, follow, look_at"),
    "unknown field": ({"zoom": 2}, ["body", "zoom"], "Extra inputs are not permitted"),
    "good joints, bad lens": (
        {"joints": {"pan_rad": 0.1}, "lens_angle_deg": 20},
        ["body", "lens_angle_deg"],
        "30",
    ),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_input_is_422_and_changes_nothing(cam, world_loop, name):
    body, loc, fragment = BAD[name]
    before = cam.get("/api/camera").json()
    config = world_loop.world.config
    kw = {"content": body, "headers": {"content-type": "application/json"}} if isinstance(body, str) else {}
    r = cam.patch("/api/camera", **kw) if kw else cam.patch("/api/camera", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(d["loc"] == loc for d in detail), detail
    assert fragment in r.text
    assert world_loop.world.config is config
    after = cam.get("/api/camera").json()
    assert (after["target"], after["lens_angle_deg"]) == (before["target"], before["lens_angle_deg"])


def test_the_loops_own_limit_check_is_a_422_naming_the_joint(world_loop):
    """A joint target the REST schema let through but the arm refuses comes back as the same 422 shape."""
    from console.api.errors import loop_error_response
    from console.sim.client import LoopError

    with pytest.raises(LoopError) as err:
        world_loop.call(SetCamera({"joints": {"roll_rad": 4.0}}))
    r = loop_error_response(err.value)
    assert r.status_code == 422
    assert b'"loc":["body","joints","roll_rad"]' in r.body


def test_a_target_in_an_estop_is_409_and_nothing_moves(cam, world_loop):
    assert cam.post("/api/estop", json={}).status_code == 200
    world_loop.call(SetCamera({}))  # one more tick: the monitor latches the e-stop
    before = cam.get("/api/camera").json()
    r = cam.patch("/api/camera", json={"joints": {"pan_rad": 0.3}})
    assert r.status_code == 409, r.text
    assert "e-stop" in r.json()["detail"]
    assert cam.get("/api/camera").json()["target"] == before["target"]
