"""The API over a real loop process (LoopClient + the test-double world): changes land in the loop's
snapshots, bad input leaves the loop running at rate, experiments do not disturb it."""

from __future__ import annotations

import time

import pytest
from api_fake_world import AUTH, TOKEN, VIEWER_URL
from fastapi.testclient import TestClient

from console.api import create_app
from console.sim.client import LoopClient

#: On a loaded two-core CI machine the loop may dip briefly; well below 1 kHz would mean it stalled.
MIN_RATE_HZ = 900.0


def at_rate(rate_before_hz: float) -> float:
    """The rate the loop must keep: 900 Hz, or, when other work on the machine already holds it below
    that, most of what it had before the requests (what the API itself must not take away)."""
    return min(MIN_RATE_HZ, 0.7 * rate_before_hz)


@pytest.fixture(scope="module")
def live_loop():
    with LoopClient(factory="api_fake_world:FakeWorld") as loop:
        yield loop


@pytest.fixture
def live(live_loop, experiments):
    import api_fake_world

    app = create_app(
        live_loop,
        token=TOKEN,
        viewer_url=VIEWER_URL,
        experiments=experiments,
        controllers=api_fake_world.CONTROLLERS,
    )
    with TestClient(app) as c:
        c.headers.update(AUTH)
        yield c


def test_state_is_the_loops_snapshot(live):
    a = live.get("/api/state").json()
    time.sleep(0.05)
    b = live.get("/api/state").json()
    assert b["time_s"] > a["time_s"]
    assert b["loop"]["ticks"] > a["loop"]["ticks"]


def test_a_patch_shows_in_the_next_snapshots(live, live_loop):
    cfg = live.patch("/api/config", json={"delay_ms": {"forward": 40}}).json()
    assert cfg["delay_ms"] == {"forward": 40, "backward": 40}
    snap = live_loop.wait_snapshot(lambda s: s["delay_ms"]["forward"] == 40, timeout_s=1.0)
    assert snap["config"]["delay_ms"] == cfg["delay_ms"]
    assert live.get("/api/config").json() == cfg


def test_bad_input_leaves_config_unchanged_and_the_loop_at_rate(live, live_loop):
    before = live.get("/api/config").json()
    rate_before = live_loop.snapshot()["loop"]["rate_hz"]
    bodies = [
        '{"scale": NaN}',
        '{"delay_ms": {"forward": -1}}',
        '{"controller": "nope"}',
        '{"gains": {"kp": 1e12}}',
        '{"safety": {"f_min_n": 50}}',
        '{"broken": ',
    ]
    for _ in range(20):
        for body in bodies:
            r = live.patch("/api/config", content=body, headers={"Content-Type": "application/json"})
            assert r.status_code == 422
    assert live.get("/api/config").json() == before
    ticks = live_loop.snapshot()["loop"]["ticks"]
    snap = live_loop.wait_snapshot(lambda s: s["loop"]["ticks"] > ticks + 100, timeout_s=2.0)
    assert snap["loop"]["rate_hz"] >= at_rate(rate_before)


def test_an_experiment_does_not_disturb_the_live_loop(live, live_loop):
    before = live.get("/api/config").json()
    rate_before = live_loop.snapshot()["loop"]["rate_hz"]
    job = live.post("/api/experiments", json={"task": "reach", "delay_ms": 300}).json()
    deadline = time.monotonic() + 20
    while live.get(f"/api/experiments/{job['id']}").json()["status"] in ("queued", "running"):
        assert time.monotonic() < deadline
        time.sleep(0.02)
    assert live.get("/api/config").json() == before
    assert live_loop.snapshot()["loop"]["rate_hz"] >= at_rate(rate_before)


def test_commands_reach_the_loop(live, live_loop):
    assert live.post("/api/estop", json={"reason": "test"}).status_code == 200
    live_loop.wait_snapshot(lambda s: s["mode"] == "estop", timeout_s=1.0)
    assert live.post("/api/reset").status_code == 200
    live_loop.wait_snapshot(lambda s: s["mode"] == "following", timeout_s=1.0)


def test_the_bench_load_clients_over_real_sockets(live_loop, experiments):
    """The load of ``python -m console bench``'s API rows, scaled down: every request answered 200, the
    PATCHes through ``call_async`` into the loop process, the counts as sent."""
    import api_fake_world

    from console.api import ApiServer
    from console.bench import api as bench_api

    app = create_app(
        live_loop,
        token=bench_api.TOKEN,
        viewer_url=VIEWER_URL,
        experiments=experiments,
        controllers=api_fake_world.CONTROLLERS,
    )
    with ApiServer(app, "127.0.0.1", 0) as server:
        out = bench_api.run_clients(server.port, clients=5, requests=10)
    assert out["errors"] == []
    assert len(out["connect"]) == 5
    assert len(out["state"]) == 5 * 8 and len(out["patch"]) == 5 * 2
    assert live_loop.snapshot()["config"]["tissue"]["stiffness_n_per_m"] in (500.0, 510.0)


def test_the_bench_load_clients_count_refusals_as_errors(live_loop, experiments):
    """A server that refuses the bench's token: every answer is read (body and all), counted as an error."""
    from console.api import ApiServer
    from console.bench import api as bench_api

    app = create_app(live_loop, token="not-the-bench-token", viewer_url=VIEWER_URL, experiments=experiments)
    with ApiServer(app, "127.0.0.1", 0) as server:
        out = bench_api.run_clients(server.port, clients=2, requests=5)
    assert out["errors"] == [401] * (2 * 6)  # the warm-up and the five timed requests of each client
    assert len(out["state"]) == 2 * 4 and len(out["patch"]) == 2 * 1
