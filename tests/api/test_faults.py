"""A value the loop cannot take is refused at the edge; a tick that raises anyway leaves the robot held in a
state every face reports (state, health, events), never a silent wedge. Real loop process, real World."""

from __future__ import annotations

import time

import pytest
from api_fake_world import AUTH, TOKEN, VIEWER_URL
from fastapi.testclient import TestClient

from console.api import create_app
from console.sim import commands as cmd
from console.sim.client import LoopClient
from console.sim.liveconfig import ConfigError, default_config
from console.sim.world import World

pytestmark = pytest.mark.slow


def api(loop, experiments):
    return TestClient(create_app(loop, token=TOKEN, viewer_url=VIEWER_URL, experiments=experiments))


def test_a_force_bound_over_the_actuator_limit_is_refused_and_changes_nothing(experiments):
    with LoopClient() as loop, api(loop, experiments) as c:
        c.headers.update(AUTH)
        before = c.get("/api/config").json()
        r = c.patch("/api/config", json={"safety": {"f_max_n": 25}})
        assert r.status_code == 422, r.text
        assert "20" in r.text and "force limit" in r.text
        assert c.get("/api/config").json() == before
        schema = c.get("/openapi.json").json()["components"]["schemas"]["SafetyPatch"]["properties"]
        assert schema["f_max_n"]["anyOf"][0]["maximum"] == 20.0  # the schema says what the server checks
        ticks = loop.snapshot()["loop"]["ticks"]
        time.sleep(0.2)
        snap = loop.snapshot()
        assert snap["loop"]["ticks"] > ticks and snap["mode"] == "following" and snap["fault"] is None


def test_a_world_with_a_weaker_slave_refuses_a_bound_it_cannot_enforce():
    w = World(slave_force_limit_n=10.0)
    before = w.config
    with pytest.raises(ConfigError, match="tau_max_n"):
        w.handle(cmd.PatchConfig({"safety": {"f_max_n": 15.0}}))
    assert w.config is before
    w.step()  # and the tick is unharmed
    assert w.mode == "following"


def test_a_tick_that_raises_holds_the_robot_and_every_face_says_so(experiments):
    with LoopClient("tests.sim.worlds:faulty_world") as loop, api(loop, experiments) as c:
        c.headers.update(AUTH)
        snap = loop.wait_snapshot(lambda s: s.get("fault") is not None, timeout_s=5.0)
        assert snap["mode"] == "estop"
        assert "tau_max_n" in snap["fault"]["error"]
        tip = snap["slave"]["pose"]["position_m"]
        time.sleep(0.2)
        later = c.get("/api/state").json()
        assert later["time_s"] > snap["time_s"]  # snapshots go on
        assert later["mode"] == "estop" and later["fault"]["error"] == snap["fault"]["error"]
        assert later["slave"]["pose"]["position_m"] == tip  # held
        kinds = [e["kind"] for e in later["safety"]["events"]]
        assert kinds.count("fault") == 1  # one event, not one per tick
        health = c.get("/api/health")
        assert health.status_code == 503 and health.json()["status"] == "fault"
        assert c.post("/api/enable").status_code == 409  # an Enable does not resume a fault
        r = c.post("/api/estop", json={"reason": "test"})
        assert r.status_code == 200 and r.json()["mode"] == "estop"
        assert c.post("/api/reset", json={"home": False}).status_code == 200
        back = loop.wait_snapshot(lambda s: s.get("fault") is None and s["mode"] == "following", 5.0)
        assert back["loop"]["ticks"] > later["loop"]["ticks"]
        assert c.get("/api/health").json()["status"] == "ok"


def test_a_fault_before_any_snapshot_still_gives_readers_a_snapshot():
    w = World(config=default_config())
    w.fault(RuntimeError("boom"))
    w.mapped = None  # the state cannot be read any more
    snap = w.snapshot()
    assert snap["mode"] == "estop" and snap["fault"]["error"] == "RuntimeError: boom"
    assert snap["safety"]["events"][-1]["kind"] == "fault"


def test_a_frozen_loop_is_stale_in_state_and_health_and_recovers(experiments):
    """SIGSTOP of the loop process: snapshots stop, their age grows, health fails; SIGCONT: both recover."""
    import os
    import signal

    with LoopClient() as loop, api(loop, experiments) as c:
        c.headers.update(AUTH)
        state = c.get("/api/state").json()
        assert state["age_ms"] is not None and state["age_ms"] < 200.0
        assert c.get("/api/health").status_code == 200
        pid = loop._proc.pid
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(0.8)
            frozen = c.get("/api/state").json()
            health = c.get("/api/health")
        finally:
            os.kill(pid, signal.SIGCONT)
        assert frozen["age_ms"] > 500.0
        assert health.status_code == 503 and health.json()["status"] == "stale"
        assert health.json()["snapshot_age_ms"] > 500.0
        loop.wait_snapshot(lambda s: s["time_s"] > frozen["time_s"], timeout_s=5.0)
        time.sleep(0.05)
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/state").json()["age_ms"] < 200.0


def test_a_master_target_during_an_estop_is_refused_over_rest(experiments):
    with LoopClient() as loop, api(loop, experiments) as c:
        c.headers.update(AUTH)
        p = c.get("/api/state").json()["master"]["pose"]["position_m"]
        assert c.post("/api/master/target", json={"position_m": p}).status_code == 200
        assert c.post("/api/estop", json={"reason": "test"}).status_code == 200
        loop.wait_snapshot(lambda s: s["mode"] == "estop", 2.0)
        r = c.post("/api/master/target", json={"position_m": [p[0] + 0.005, p[1], p[2]]})
        assert r.status_code == 409 and "e-stop" in r.json()["detail"]
        assert c.post("/api/reset", json={"home": False}).status_code == 200
        assert c.post("/api/master/target", json={"position_m": p}).status_code == 200
