"""``/api/plans`` over the real World: a plan refused is 422 naming the waypoint and changes nothing; one
taken is queued, runs and ends; an abort ends it; the control mode through ``PATCH /api/config``."""

from __future__ import annotations

import json

import pytest
from api_fake_world import AUTH, TOKEN, VIEWER_URL, InlineLoop
from fastapi.testclient import TestClient

from console.api import create_app
from console.sim.world import World

NEAR = {"position_m": [0.005, 0.0, 0.103], "speed_m_s": 0.02}
PRESS = {"position_m": [0.0, 0.0, 0.111], "speed_m_s": 0.01, "press_n": 2.0, "hold_s": 10.0}


@pytest.fixture
def rig():
    loop = InlineLoop(World())
    app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL)
    with TestClient(app) as c:
        c.headers.update(AUTH)
        yield c, loop


def supervisory(c) -> None:
    r = c.patch("/api/config", json={"mode": "supervisory", "predictive_display": True})
    assert r.status_code == 200, r.text
    assert r.json()["mode"] == "supervisory" and r.json()["predictive_display"] is True


def test_the_mode_is_in_the_config_and_a_bad_one_is_422(rig):
    c, _ = rig
    assert c.get("/api/config").json()["mode"] == "direct"
    r = c.patch("/api/config", json={"mode": "autonomous"})
    assert r.status_code == 422
    supervisory(c)
    assert c.get("/api/state").json()["config"]["mode"] == "supervisory"


def test_a_plan_outside_supervisory_mode_is_409(rig):
    c, _ = rig
    r = c.post("/api/plans", json={"waypoints": [NEAR]})
    assert r.status_code == 409 and "supervisory" in r.json()["detail"]


def test_a_refused_plan_is_422_with_the_waypoint_and_changes_nothing(rig):
    c, loop = rig
    supervisory(c)
    before = json.dumps(loop.world.snapshot(), sort_keys=True)
    r = c.post("/api/plans", json={"waypoints": [NEAR, {"position_m": [0.1, 0.0, 0.1], "speed_m_s": 0.01}]})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"][0]
    assert detail["loc"] == ["body", "waypoints", 1, "position_m"]
    assert "cone" in detail["msg"]
    assert json.dumps(loop.world.snapshot(), sort_keys=True) == before
    assert c.get("/api/plans/1").status_code == 404


@pytest.mark.parametrize(
    "waypoint",
    [
        {"position_m": [0.0, 0.0], "speed_m_s": 0.01},
        {"position_m": [0.0, 0.0, 0.1]},
        {"position_m": [0.0, 0.0, 0.1], "speed_m_s": 0.01, "force_n": 1.0},
        {"position_m": [0.0, 0.0, 0.1], "speed_m_s": "fast"},
    ],
)
def test_malformed_waypoints_are_422(rig, waypoint):
    c, loop = rig
    supervisory(c)
    r = c.post("/api/plans", json={"waypoints": [waypoint]})
    assert r.status_code == 422
    assert loop.world.supervisory.records == {}


def test_a_plan_runs_to_done_and_reports_both_sides(rig):
    c, loop = rig
    supervisory(c)
    r = c.post("/api/plans", json={"waypoints": [NEAR]})
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["state"] == "queued" and plan["waypoints"][0]["state"] == "pending"
    loop.run(4000)
    plan = c.get(f"/api/plans/{plan['id']}").json()
    assert plan["state"] == "done", plan
    assert plan["waypoints"][0]["state"] == "reached"
    assert plan["slave"]["finished_s"] is not None and plan["master"]["sent_s"] is not None
    assert c.get("/api/state").json()["plan"]["id"] == plan["id"]


def test_an_abort_ends_a_press(rig):
    c, loop = rig
    supervisory(c)
    pid = c.post("/api/plans", json={"waypoints": [PRESS]}).json()["id"]
    loop.run(5000)
    assert c.get(f"/api/plans/{pid}").json()["state"] == "running"
    r = c.post(f"/api/plans/{pid}/abort")
    assert r.status_code == 200 and r.json()["master"]["abort_requested_s"] is not None
    loop.run(3000)
    plan = c.get(f"/api/plans/{pid}").json()
    assert plan["state"] == "aborted" and plan["failure"] == "aborted"
    assert c.post("/api/plans/99/abort").status_code == 404
