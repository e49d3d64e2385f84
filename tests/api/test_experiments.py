"""``/api/experiments``: background runs with progress, bounded queue and history, never the live loop."""

from __future__ import annotations

import time

import api_fake_world
import pytest
from api_fake_world import FAKE_RUNNER

from console.api import ExperimentManager


def wait_done(client, job_id, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/api/experiments/{job_id}").json()
        if job["status"] not in ("queued", "running"):
            return job
        time.sleep(0.02)
    raise AssertionError(f"experiment {job_id} did not finish: {job}")


def test_an_experiment_runs_in_the_background_and_reports_metrics(client, loop):
    before = loop.world.snapshot()["config"]
    r = client.post(
        "/api/experiments", json={"task": "reach", "controller": "pd", "delay_ms": 50, "gains": {"kp": 100}}
    )
    assert r.status_code == 202
    job = r.json()
    assert job["status"] in ("queued", "running")
    assert r.headers["location"] == f"/api/experiments/{job['id']}"
    assert job["params"] == {
        "task": "reach",
        "controller": "pd",
        "delay_ms": 50.0,
        "gains": {"kp": 100.0},
        "seed": 0,
    }
    done = wait_done(client, job["id"])
    assert done["status"] == "done"
    assert done["progress"] == 1.0
    assert done["metrics"]["delay_ms"] == 50.0 and done["metrics"]["gains"] == {"kp": 100.0}
    assert done["started_s"] <= done["finished_s"]
    assert loop.world.snapshot()["config"] == before  # the live loop was not touched
    ids = [j["id"] for j in client.get("/api/experiments").json()["data"]]
    assert job["id"] in ids


def test_progress_is_reported_while_running(client):
    job = client.post("/api/experiments", json={"task": "slow"}).json()
    seen = set()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        j = client.get(f"/api/experiments/{job['id']}").json()
        if j["status"] == "running" and 0 < j["progress"] < 1:
            seen.add(round(j["progress"], 2))
        if j["status"] == "done" or len(seen) >= 2:
            break
        time.sleep(0.05)
    assert len(seen) >= 2, "progress never moved between 0 and 1"
    assert client.delete(f"/api/experiments/{job['id']}").status_code == 409  # running: not cancellable
    assert wait_done(client, job["id"])["status"] == "done"


def test_a_failing_run_is_reported_not_raised(client):
    job = client.post("/api/experiments", json={"task": "fail"}).json()
    done = wait_done(client, job["id"])
    assert done["status"] == "failed"
    assert "failed on purpose" in done["error"]


def test_a_dead_worker_fails_its_run_and_the_next_run_gets_a_new_one(client):
    crashed = wait_done(client, client.post("/api/experiments", json={"task": "crash"}).json()["id"])
    assert crashed["status"] == "failed"
    assert "worker died" in crashed["error"]
    after = wait_done(client, client.post("/api/experiments", json={"task": "reach"}).json()["id"])
    assert after["status"] == "done"


def test_a_queued_run_can_be_cancelled(client):
    running = client.post("/api/experiments", json={"task": "slow"}).json()
    queued = client.post("/api/experiments", json={"task": "reach"}).json()
    r = client.delete(f"/api/experiments/{queued['id']}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert client.get(f"/api/experiments/{queued['id']}").json()["status"] == "cancelled"
    wait_done(client, running["id"])


def test_the_queue_is_bounded(client, experiments):
    client.post("/api/experiments", json={"task": "slow"})
    codes = [client.post("/api/experiments", json={"task": "reach"}).status_code for _ in range(6)]
    assert codes.count(429) >= 1
    assert set(codes) <= {202, 429}
    for job in experiments.list():
        if job["status"] == "queued":
            experiments.cancel(job["id"])
    for job in experiments.list():
        if job["status"] == "running":
            wait_done(client, job["id"])


BAD = {
    "unknown task": ({"task": "juggle"}, ["body", "task"], "reach, palpate"),
    "unknown controller": ({"task": "reach", "controller": "x"}, ["body", "controller"], "kff_rsc, pd, wave"),
    "gain out of schema": ({"task": "reach", "gains": {"kd": 500}}, ["body", "gains", "kd"], "[0, 100]"),
    "unknown gain": ({"task": "reach", "gains": {"b": 1}}, ["body", "gains", "b"], "allowed: kd, kp"),
    "negative delay": ({"task": "reach", "delay_ms": -1}, ["body", "delay_ms"], "greater than or equal"),
    "negative seed": ({"task": "reach", "seed": -1}, ["body", "seed"], "greater than or equal"),
    "zero duration": ({"task": "reach", "duration_s": 0}, ["body", "duration_s"], "greater than"),
    "extra field": ({"task": "reach", "when": "now"}, ["body", "when"], "Extra inputs"),
}


@pytest.mark.parametrize(("body", "loc", "fragment"), BAD.values(), ids=BAD.keys())
def test_bad_experiments_are_422_and_queue_nothing(client, experiments, body, loc, fragment):
    count = len(experiments.list())
    r = client.post("/api/experiments", json=body)
    assert r.status_code == 422
    errors = r.json()["detail"]
    assert any(e["loc"] == loc and fragment in e["msg"] for e in errors), errors
    assert len(experiments.list()) == count


def test_unknown_ids_are_404(client):
    assert client.get("/api/experiments/nope").status_code == 404
    assert client.delete("/api/experiments/nope").status_code == 404


def test_tasks_are_listed(client):
    tasks = list(api_fake_world.TASKS)
    assert client.get("/api/experiments/tasks").json() == {"data": tasks, "count": len(tasks)}


def test_history_is_bounded():
    manager = ExperimentManager(FAKE_RUNNER, history=2)
    try:
        ids = [
            manager.submit(dict(task="reach", controller="pd", delay_ms=0.0, gains={}, seed=i))["id"]
            for i in range(4)
        ]
        deadline = time.monotonic() + 30
        while any((manager.get(i) or {}).get("status") in ("queued", "running") for i in ids):
            assert time.monotonic() < deadline
            time.sleep(0.02)
        kept = [j["id"] for j in manager.list()]
        assert kept == ids[:1:-1]  # the two newest, newest first
    finally:
        manager.close()


def test_the_mode_of_a_run_is_checked_and_kept_in_its_params(client):
    r = client.post("/api/experiments", json={"task": "reach", "mode": "telepathy"})
    assert r.status_code == 422
    assert "mode" in str(r.json())
    r = client.post("/api/experiments", json={"task": "reach", "mode": "supervisory"})
    assert r.status_code == 202
    assert r.json()["params"]["mode"] == "supervisory"
    assert "mode" not in client.post("/api/experiments", json={"task": "reach"}).json()["params"]
