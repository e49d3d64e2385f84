"""Bearer-token auth: public pages stay public; the rest is 401 without the token, and changes nothing."""

from __future__ import annotations

import secrets

import pytest
from api_fake_world import TOKEN, VIEWER_URL

from console.api import create_app, resolve_token
from console.api.deps import token_matches

PROTECTED = [
    ("GET", "/api/state", None),
    ("GET", "/api/config", None),
    ("PATCH", "/api/config", {"delay_ms": {"forward": 500}}),
    ("GET", "/api/controllers", None),
    ("POST", "/api/master/target", {"position_m": [0.0, 0.0, 0.0]}),
    ("POST", "/api/clutch", {"engaged": False}),
    ("POST", "/api/estop", None),
    ("POST", "/api/reset", None),
    ("POST", "/api/enable", None),
    ("POST", "/api/experiments", {"task": "reach"}),
    ("GET", "/api/experiments", None),
    ("GET", "/api/experiments/tasks", None),
    ("GET", "/api/experiments/abc", None),
    ("DELETE", "/api/experiments/abc", None),
    ("GET", "/api/nonexistent", None),
]

WRONG = [
    {},
    {"Authorization": "Bearer wrong"},
    {"Authorization": f"Bearer {TOKEN}x"},
    {"Authorization": f"Basic {TOKEN}"},
    {"Authorization": TOKEN},
    {"Authorization": "Bearer "},
]


@pytest.mark.parametrize("headers", WRONG, ids=["none", "wrong", "longer", "basic", "bare", "empty"])
@pytest.mark.parametrize(("method", "path", "body"), PROTECTED, ids=[f"{m} {p}" for m, p, _ in PROTECTED])
def test_protected_endpoints_answer_401_without_the_token(anon, loop, method, path, body, headers):
    before = loop.world.snapshot()
    r = anon.request(method, path, json=body, headers=headers)
    assert r.status_code == 401
    assert r.headers["www-authenticate"] == "Bearer"
    assert "token" in r.json()["detail"]
    after = loop.world.snapshot()
    assert after["config"] == before["config"]
    assert after["mode"] == before["mode"]
    assert after["master"]["target"] == before["master"]["target"]


def test_a_bad_token_wins_over_a_bad_body(anon):
    # 401 before the body is even parsed: a stranger learns nothing about the schema.
    r = anon.patch("/api/config", content=b"{not json", headers={"Content-Type": "application/json"})
    assert r.status_code == 401


@pytest.mark.parametrize("path", ["/api/health", "/", "/docs", "/openapi.json", "/static/style.css"])
def test_public_paths_need_no_token(anon, path):
    assert anon.get(path).status_code == 200


def test_the_right_token_is_accepted_with_any_case_of_scheme(anon):
    assert anon.get("/api/state", headers={"Authorization": f"bearer {TOKEN}"}).status_code == 200


def test_openapi_declares_the_bearer_scheme_on_protected_operations(anon):
    spec = anon.get("/openapi.json").json()
    schemes = spec["components"]["securitySchemes"]
    assert any(s["type"] == "http" and s["scheme"] == "bearer" for s in schemes.values())
    for path, method in (("/api/state", "get"), ("/api/config", "get"), ("/api/config", "patch")):
        assert spec["paths"][path][method]["security"], (path, method)
    assert "security" not in spec["paths"]["/api/health"]["get"]


def test_resolve_token_prefers_the_environment():
    assert resolve_token({"CONSOLE_TOKEN": "  from-env  "}) == "from-env"


def test_resolve_token_generates_a_fresh_strong_token_otherwise():
    a, b = resolve_token({}), resolve_token({"CONSOLE_TOKEN": ""})
    assert a != b
    assert len(a) >= 40  # 32 random bytes, URL-safe base64


def test_token_comparison_is_constant_time(monkeypatch):
    seen = []
    real = secrets.compare_digest

    def spy(x, y):
        seen.append((x, y))
        return real(x, y)

    monkeypatch.setattr(secrets, "compare_digest", spy)
    assert token_matches(f"Bearer {TOKEN}", TOKEN)
    assert not token_matches("Bearer nope", TOKEN)
    assert len(seen) == 2


def test_an_empty_token_is_refused_at_creation(loop):
    with pytest.raises(ValueError):
        create_app(loop, token="", viewer_url=VIEWER_URL)


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [("GET", "/api/state", None), ("GET", "/api/config", None), ("PATCH", "/api/config", {"scale": 0.5})],
)
def test_the_self_checking_routes_check_the_token_without_the_middleware(method, path, body):
    from fastapi import FastAPI
    from fastapi.testclient import TestClient

    from console.api.app import SELF_CHECKING_ROUTERS
    from console.api.snapshots import SnapshotEncoder

    class NoLoop:
        alive = True

        def snapshot(self):
            raise AssertionError("an unauthenticated request must not read the loop")

        def call(self, command, timeout_s=2.0):
            raise AssertionError("an unauthenticated request must not reach the loop")

    app = FastAPI()
    app.state.token, app.state.loop, app.state.encoder = TOKEN, NoLoop(), SnapshotEncoder()
    for router in SELF_CHECKING_ROUTERS:
        app.include_router(router, prefix="/api")  # no middleware, no router dependency
    client = TestClient(app)
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": f"Basic {TOKEN}"}):
        r = client.request(method, path, headers=headers, json=body)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
