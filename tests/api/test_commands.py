"""Commands: master target, clutch, e-stop, reset, enable, all through the loop."""

from __future__ import annotations

import math

import pytest


def test_master_target_moves_the_intended_pose(client, loop):
    r = client.post("/api/master/target", json={"position_m": [0.01, -0.02, -0.05], "gripper": 0.3})
    assert r.status_code == 200
    assert r.json()["accepted"] is True and r.json()["command"] == "master_target"
    assert loop.world.target["position_m"] == [0.01, -0.02, -0.05]
    assert loop.world.gripper == 0.3
    assert client.get("/api/state").json()["master"]["target"]["position_m"] == [0.01, -0.02, -0.05]


def test_a_nearly_unit_quaternion_is_normalized(client, loop):
    client.post("/api/master/target", json={"position_m": [0, 0, 0], "wxyz": [0.7071, 0, 0, 0.7071]})
    assert math.isclose(math.hypot(*loop.world.target["wxyz"]), 1.0, rel_tol=1e-12)


BAD_TARGETS = {
    "nan": ('{"position_m": [NaN, 0, 0]}', "finite"),
    "inf": ('{"position_m": [0, Infinity, 0]}', "finite"),
    "metres for millimetres": ({"position_m": [0, 0, 50]}, "less than or equal to 0.35"),
    "two coordinates": ({"position_m": [0, 0]}, "at least 3"),
    "zero quaternion": ({"position_m": [0, 0, 0], "wxyz": [0, 0, 0, 0]}, "unit quaternion"),
    "gripper > 1": ({"position_m": [0, 0, 0], "gripper": 1.5}, "less than or equal"),
    "missing position": ({"wxyz": [1, 0, 0, 0]}, "Field required"),
}


@pytest.mark.parametrize(("body", "fragment"), BAD_TARGETS.values(), ids=BAD_TARGETS.keys())
def test_bad_targets_are_422_and_move_nothing(client, loop, body, fragment):
    before = dict(loop.world.target)
    content = body if isinstance(body, str) else __import__("json").dumps(body)
    r = client.post("/api/master/target", content=content, headers={"Content-Type": "application/json"})
    assert r.status_code == 422
    assert any(fragment in e["msg"] for e in r.json()["detail"]), r.json()
    assert loop.world.target == before


def test_clutch_press_and_release(client):
    assert client.post("/api/clutch", json={"engaged": False}).json()["mode"] == "clutched"
    assert client.post("/api/clutch", json={"engaged": True}).json()["mode"] == "following"
    assert client.post("/api/clutch", json={}).status_code == 422


def test_estop_latches_refuses_motion_until_reset(client, loop):
    r = client.post("/api/estop", json={"reason": "scripted stop"})
    assert r.status_code == 200 and r.json()["mode"] == "estop"
    assert client.get("/api/state").json()["safety"]["events"][-1]["message"] == "scripted stop"
    refused = client.post("/api/master/target", json={"position_m": [0.0, 0.0, 0.0]})
    assert refused.status_code == 409
    assert "e-stop" in refused.json()["detail"]
    assert client.post("/api/reset").json()["mode"] == "following"
    assert client.post("/api/master/target", json={"position_m": [0.0, 0.0, 0.0]}).status_code == 200


def test_estop_needs_no_body(client):
    assert client.post("/api/estop").json()["mode"] == "estop"


def test_reset_can_keep_the_pose(client, loop):
    client.post("/api/master/target", json={"position_m": [0.02, 0, 0]})
    client.post("/api/reset", json={"home": False})
    assert loop.world.target["position_m"] == [0.02, 0, 0]


def test_enable_after_link_loss(client, loop):
    loop.world.mode = "link_lost"
    assert client.post("/api/enable").json()["mode"] == "following"


def test_commands_to_a_silent_loop_are_503(client, loop):
    loop.timeout = True
    assert client.post("/api/estop").status_code == 503


def test_a_stopped_loop_is_503_at_once(client, loop):
    import time

    loop.alive = False
    t0 = time.monotonic()
    assert client.post("/api/clutch", json={"engaged": False}).status_code == 503
    assert client.patch("/api/config", json={"scale": 0.5}).status_code == 503
    assert time.monotonic() - t0 < 0.5  # no waiting for a call timeout
