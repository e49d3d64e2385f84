"""Big bodies and long strings are refused at the edge, never echoed, and never reach the loop."""

from __future__ import annotations

import pytest

from console.api.bodylimit import MAX_JSON_BODY_BYTES


@pytest.fixture
def calls(loop, monkeypatch):
    seen = []
    real = loop.call
    monkeypatch.setattr(loop, "call", lambda cmd, **kw: seen.append(cmd) or real(cmd, **kw))
    return seen


@pytest.mark.parametrize("path", ["/api/config", "/api/estop", "/api/master/target", "/api/experiments"])
def test_a_body_over_the_json_limit_is_413_before_anything_is_read(client, calls, path):
    method = client.patch if path == "/api/config" else client.post
    big = b'{"controller": "' + b"x" * (MAX_JSON_BODY_BYTES + 10) + b'"}'
    r = method(path, content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and len(r.content) < 300, r.text[:300]
    assert calls == []


def test_a_chunked_body_over_the_limit_is_413_too(client, calls):
    def chunks():
        yield b'{"reason": "'
        for _ in range(20):
            yield b"y" * 8192
        yield b'"}'

    r = client.post("/api/estop", content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and calls == []


def test_a_long_name_under_the_body_limit_is_422_and_not_echoed(client, calls):
    before = client.get("/api/config").json()  # (read through the loop: one call)
    calls.clear()
    r = client.patch("/api/config", json={"controller": "k" * 50_000})
    assert r.status_code == 422 and len(r.content) < 1000, len(r.content)
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "controller"] and "not echoed" in err["input"]
    r = client.patch("/api/config", json={"gains": {"g" * 40_000: 1.0}})
    assert r.status_code == 422 and len(r.content) < 2000
    assert calls == []
    assert client.get("/api/config").json() == before


def test_normal_commands_still_pass(client):
    assert client.post("/api/estop", json={"reason": "a short reason"}).status_code == 200
    assert client.patch("/api/config", json={"delay_ms": {"forward": 5}}).status_code == 200


def test_the_schema_says_what_the_server_checks(client, calls):
    """f_min_n below f_max_n and a master target within the master's reach are the schema's business too."""
    r = client.patch("/api/config", json={"safety": {"f_min_n": 5.0, "f_max_n": 3.0}})
    assert r.status_code == 422 and "below f_max_n" in r.text
    r = client.post("/api/master/target", json={"position_m": [0.0, 0.5, 0.0]})
    assert r.status_code == 422 and "0.35" in r.text
    assert calls == []
    props = client.get("/openapi.json").json()["components"]["schemas"]["MasterTargetRequest"]["properties"]
    assert "0.35" in props["position_m"]["description"]
