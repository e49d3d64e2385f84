"""``GET /api/state`` and ``/api/health``: the snapshot contract, served as the loop published it."""

from __future__ import annotations

import pytest
from api_fake_world import AUTH, TOKEN, VIEWER_URL
from fastapi.testclient import TestClient

from console import __version__
from console.api import create_app
from console.api import schemas as s
from console.sim.snapshot import MODES, Snapshot, check_snapshot


def test_health_reports_ok_and_version(anon):
    r = anon.get("/api/health")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "version": __version__, "loop_alive": True, "fault": None,
                        "snapshot_age_ms": None}  # fmt: skip


def test_state_has_every_documented_field(client):
    r = client.get("/api/state")
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/json"
    state = r.json()
    check_snapshot(state)
    assert state["mode"] in MODES
    assert state["link"]["status"] in ("ok", "lost")
    assert len(state["master"]["pose"]["position_m"]) == 3
    assert len(state["slave"]["pose"]["wxyz"]) == 4
    assert len(state["forces"]["environment_n"]) == 3
    assert len(state["forces"]["feedback_n"]) == 3
    assert set(state["delay_ms"]) == {"forward", "backward"}
    assert state["loop"]["rate_hz"] == 1000.0


def test_state_follows_config_changes(client):
    client.patch("/api/config", json={"delay_ms": {"forward": 120}, "controller": "pd"})
    state = client.get("/api/state").json()
    assert state["delay_ms"] == {"forward": 120, "backward": 120}
    assert state["controller"] == "pd"


def test_fields_the_loop_adds_pass_through(client, loop):
    snap = dict(loop.snapshot())
    snap["new_field_s"] = 1.5
    loop._snap = snap
    assert client.get("/api/state").json()["new_field_s"] == 1.5


def test_one_encoding_per_snapshot(client, loop, monkeypatch):
    calls = []
    real = s.StatePublic.model_validate
    monkeypatch.setattr(s.StatePublic, "model_validate", lambda snap: calls.append(1) or real(snap))
    client.get("/api/state")
    client.get("/api/state")
    assert len(calls) == 1
    client.post("/api/clutch", json={"engaged": False})  # a new snapshot
    client.get("/api/state")
    assert len(calls) == 2


class _NotStarted:
    alive = True

    def snapshot(self):
        raise RuntimeError("the loop has not published a snapshot yet")

    def send(self, cmd):
        pass

    def call(self, cmd, timeout_s=2.0):
        return None


@pytest.mark.parametrize("alive", [True, False])
def test_no_snapshot_is_503(experiments, fake_registry, alive):
    loop = _NotStarted()
    loop.alive = alive
    app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL, experiments=experiments)
    with TestClient(app) as c:
        r = c.get("/api/state", headers=AUTH)
        assert r.status_code == 503
        assert r.json()["detail"]
        assert c.get("/api/health").json()["loop_alive"] is alive


def test_the_state_schema_is_the_snapshot_plus_the_apis_own_fields():
    """One declaration: the REST model is the snapshot's (console.sim.snapshot) with the API's own recorder,
    age_ms and overlay (a registration's: the scene's, not the loop's)."""
    assert issubclass(s.StatePublic, Snapshot)
    assert set(s.StatePublic.model_fields) - set(Snapshot.model_fields) == {"recorder", "age_ms", "overlay"}


def _asgi_get(app_call, path="/api/state", headers=AUTH, method="GET"):
    """One request straight through an ASGI callable: (status, headers, body)."""
    import asyncio

    scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": method, "scheme": "http",
        "path": path, "raw_path": path.encode(), "query_string": b"", "root_path": "",
        "headers": [(b"host", b"test"), *((k.lower().encode(), v.encode()) for k, v in headers.items())],
        "client": ("127.0.0.1", 1), "server": ("127.0.0.1", 8000),
    }  # fmt: skip
    sent: list[dict] = []

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        sent.append(message)

    asyncio.run(app_call(scope, receive, send))
    start = sent[0]
    body = b"".join(m.get("body", b"") for m in sent[1:])
    return start["status"], dict(start["headers"]), body


def test_the_fast_path_sends_what_the_route_sends(client, loop):
    """The app answers the state poll before routing; the route (the framework's path) gives the same."""
    from fastapi import FastAPI

    app = client.app
    fast = _asgi_get(app)
    routed = _asgi_get(lambda *a: FastAPI.__call__(app, *a))
    assert fast[0] == routed[0] == 200
    expected = (
        app.state.encoder.encode(loop.snapshot())[:-1] + b',"age_ms":null,"overlay":null}'
    )  # a stand-in loop: no clock; no registration: no overlay
    assert fast[2] == routed[2] == expected
    assert fast[1][b"content-type"] == routed[1][b"content-type"] == b"application/json"
    assert fast[1][b"content-length"] == routed[1][b"content-length"] == str(len(fast[2])).encode()


def test_the_fast_path_skips_the_framework(client, monkeypatch):
    """A good poll never reaches Starlette; the others all do (and get the framework's answers)."""
    from fastapi import FastAPI

    app = client.app
    framework = []
    real = FastAPI.__call__

    async def spy(self, scope, receive, send):
        framework.append(scope["path"])
        await real(self, scope, receive, send)

    monkeypatch.setattr(FastAPI, "__call__", spy)
    assert _asgi_get(app)[0] == 200
    assert framework == []
    status, headers, _ = _asgi_get(app, headers={"Authorization": "Bearer wrong"})
    assert status == 401 and headers[b"www-authenticate"] == b"Bearer"
    assert _asgi_get(app, headers={})[0] == 401
    assert _asgi_get(app, method="POST")[0] == 405
    assert _asgi_get(app, path="/api/state/")[0] in (307, 404)
    assert len(framework) == 4


def test_the_fast_path_leaves_a_dead_loop_to_the_route(experiments, fake_registry):
    loop = _NotStarted()
    loop.alive = False
    app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL, experiments=experiments)
    status, _headers, body = _asgi_get(app)
    assert status == 503
    assert b"stopped" in body
