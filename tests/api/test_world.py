"""The API over the real loop World (``console.sim.world``), once it exists."""

from __future__ import annotations

import importlib.util

import pytest
from api_fake_world import AUTH, TOKEN, VIEWER_URL
from fastapi.testclient import TestClient

from console.api import create_app
from console.api.schemas import StatePublic
from console.sim.client import LoopClient
from console.sim.snapshot import check_snapshot

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("console.sim.world") is None, reason="console.sim.world is not written yet"
)


@pytest.fixture(scope="module")
def world_client():
    with LoopClient() as loop:
        app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL)
        with TestClient(app) as c:
            c.headers.update(AUTH)
            yield c


def test_state_of_the_real_world_matches_the_contract(world_client):
    r = world_client.get("/api/state")
    assert r.status_code == 200, r.text
    check_snapshot(r.json())
    StatePublic.model_validate(r.json())


def test_config_round_trip_and_rejection(world_client):
    before = world_client.get("/api/config").json()
    names = [c["name"] for c in world_client.get("/api/controllers").json()["data"]]
    assert before["controller"] in names
    r = world_client.patch("/api/config", json={"controller": "no-such-controller"})
    assert r.status_code == 422
    assert all(n in r.json()["detail"][0]["msg"] for n in names)
    assert world_client.get("/api/config").json() == before
    cfg = world_client.patch("/api/config", json={"delay_ms": {"forward": 25}}).json()
    assert cfg["delay_ms"]["forward"] == 25
    world_client.patch("/api/config", json={"delay_ms": before["delay_ms"]})


def test_commands_are_taken(world_client):
    pose = world_client.get("/api/state").json()["master"]["pose"]
    r = world_client.post("/api/master/target", json={"position_m": pose["position_m"], "wxyz": pose["wxyz"]})
    assert r.status_code == 200, r.text
    assert world_client.post("/api/clutch", json={"engaged": False}).status_code == 200
    assert world_client.post("/api/clutch", json={"engaged": True}).status_code == 200


def test_a_real_headless_experiment_runs_in_the_background(world_client):
    import time

    tasks = world_client.get("/api/experiments/tasks").json()["data"]
    assert "pointing" in tasks
    r = world_client.post("/api/experiments", json={"task": "pointing", "delay_ms": 20, "duration_s": 0.1})
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    deadline = time.monotonic() + 60
    while (job := world_client.get(f"/api/experiments/{job_id}").json())["status"] in ("queued", "running"):
        assert time.monotonic() < deadline, job
        time.sleep(0.1)
    assert job["status"] == "done", job
    assert job["metrics"] and job["progress"] == 1.0
    assert world_client.get("/api/state").json()["delay_ms"]["forward"] == 0  # the live loop is untouched
