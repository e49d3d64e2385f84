"""``GET/PATCH /api/config``: changes go through the loop; bad input is 422 naming the field."""

from __future__ import annotations

import json

import pytest

from console.api.schemas import ConfigPatch
from console.sim.liveconfig import RANGES, LiveConfig, apply_patch, default_config


def _nested_fields(model) -> dict:
    """``{field: its nested fields or None}`` of a pydantic model, through optional sub-models."""
    out = {}
    for name, info in model.model_fields.items():
        sub = [
            a for a in getattr(info.annotation, "__args__", (info.annotation,)) if hasattr(a, "model_fields")
        ]
        out[name] = _nested_fields(sub[0]) if sub else None
    return out


def test_the_patch_names_exactly_the_live_configs_fields():
    """The live config is declared once (LiveConfig); the REST patch model, which adds descriptions and
    ranges, names the same fields at every level, so a field added to the config without its patch fails."""
    assert _nested_fields(ConfigPatch) == _nested_fields(LiveConfig)


def test_a_patch_of_the_full_config_gives_the_same_config():
    cfg = apply_patch(default_config(), {"delay_ms": {"forward": 40, "backward": 70}, "delay_linked": False})
    assert apply_patch(default_config(), cfg.to_json()) == cfg
    assert LiveConfig.model_validate(cfg.to_json()) == cfg


def test_get_config_has_the_full_shape(client):
    r = client.get("/api/config")
    assert r.status_code == 200
    cfg = r.json()
    assert cfg["controller"] == "kff_rsc"
    assert cfg["gains"] == {"kp": 500.0, "kd": 10.0}
    assert cfg["delay_ms"] == {"forward": 0, "backward": 0}
    assert set(cfg["safety"]) >= {"enabled", "f_min_n", "f_max_n"}
    assert "stiffness_n_per_m" in cfg["tissue"]


def test_patch_returns_the_new_full_config(client, loop):
    r = client.patch(
        "/api/config",
        json={
            "delay_ms": {"forward": 80},
            "jitter_ms": 5,
            "loss": 0.1,
            "scale": 0.5,
            "safety": {"enabled": False, "f_max_n": 8.0},
            "tissue": {"stiffness_n_per_m": 900.0},
        },
    )
    assert r.status_code == 200
    cfg = r.json()
    assert cfg["delay_ms"] == {"forward": 80, "backward": 80}  # linked by default
    assert (cfg["jitter_ms"], cfg["loss"], cfg["scale"]) == (5.0, 0.1, 0.5)
    assert cfg["safety"] == {"enabled": False, "f_min_n": 0.5, "f_max_n": 8.0}
    assert cfg["tissue"]["stiffness_n_per_m"] == 900.0
    assert loop.world.config.to_json() == cfg  # it went through the loop
    assert client.get("/api/config").json() == cfg  # and reads back at once


def test_unlinked_delays_are_set_per_direction(client):
    cfg = client.patch("/api/config", json={"delay_linked": False, "delay_ms": {"forward": 30}}).json()
    assert cfg["delay_ms"] == {"forward": 30, "backward": 0}


def test_a_new_controller_starts_from_its_defaults_then_takes_given_gains(client):
    cfg = client.patch("/api/config", json={"controller": "wave", "gains": {"b": 50}}).json()
    assert cfg["controller"] == "wave"
    assert cfg["gains"] == {"b": 50.0}


def test_null_and_empty_patches_change_nothing(client):
    before = client.get("/api/config").json()
    assert client.patch("/api/config", json={}).json() == before
    assert client.patch("/api/config", json={"delay_ms": None, "controller": None}).json() == before


# (body, loc, fragment of the message or of ctx that names the allowed values)
BAD = {
    "nan": ('{"scale": NaN}', ["body", "scale"], "finite"),
    "inf": ('{"delay_ms": {"forward": Infinity}}', ["body", "delay_ms", "forward"], "finite"),
    "-inf": ('{"jitter_ms": -Infinity}', ["body", "jitter_ms"], "finite"),
    "negative delay": (
        {"delay_ms": {"forward": -5}},
        ["body", "delay_ms", "forward"],
        "greater than or equal",
    ),
    "huge delay": ({"delay_ms": {"backward": 1e9}}, ["body", "delay_ms", "backward"], "less than or equal"),
    "loss > max": ({"loss": 0.9}, ["body", "loss"], "0.5"),
    "scale 0": ({"scale": 0}, ["body", "scale"], "0.01"),
    "string number": ({"scale": "0.5"}, ["body", "scale"], "valid number"),
    "bool number": ({"loss": True}, ["body", "loss"], "valid number"),
    "unknown field": ({"speed": 3}, ["body", "speed"], "Extra inputs"),
    "unknown nested": ({"safety": {"f_mid_n": 1}}, ["body", "safety", "f_mid_n"], "Extra inputs"),
    "unknown controller": ({"controller": "magic"}, ["body", "controller"], "kff_rsc, pd, wave"),
    "gain out of schema": ({"gains": {"kp": 1e6}}, ["body", "gains", "kp"], "[0, 5000] N/m"),
    "gain of another controller": ({"gains": {"b": 1}}, ["body", "gains", "b"], "allowed: kd, kp"),
    "gain nan": ('{"gains": {"kp": NaN}}', ["body", "gains", "kp"], "finite"),
    "f_min above f_max": ({"safety": {"f_min_n": 10.0}}, ["body", "safety", "f_min_n"], "below f_max_n"),
    "stiffness too low": (
        {"tissue": {"stiffness_n_per_m": 1}},
        ["body", "tissue", "stiffness_n_per_m"],
        "10",
    ),
    "malformed json": ('{"scale": 0.5', ["body"], "JSON"),
    "array body": ("[1, 2]", ["body"], "dictionary"),
    "bad encoding": (b"\xff\xfe{", ["body"], ""),
}


@pytest.mark.parametrize(("body", "loc", "fragment"), BAD.values(), ids=BAD.keys())
def test_bad_input_is_422_with_the_field_and_changes_nothing(client, loop, body, loc, fragment):
    before = client.get("/api/config").json()
    patches = loop.world.patches
    content = body if isinstance(body, bytes) else (body if isinstance(body, str) else json.dumps(body))
    r = client.patch("/api/config", content=content, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    errors = r.json()["detail"]
    assert any(e["loc"][: len(loc)] == loc for e in errors), errors
    assert any(fragment in e["msg"] + json.dumps(e.get("ctx", {})) for e in errors), errors
    assert client.get("/api/config").json() == before
    assert loop.world.patches <= patches + 1  # the empty patch of the GET above; the bad one applied nothing


def test_range_errors_carry_the_allowed_range(client):
    lo, hi, unit = RANGES["f_max_n"]
    detail = client.patch("/api/config", json={"safety": {"f_max_n": 0.01}}).json()["detail"][0]
    assert detail["ctx"] == {"ge": lo}
    assert f"{lo:g}, {hi:g}] {unit}" in client.get("/openapi.json").text


def test_loop_side_rejections_carry_the_allowed_range_too(client):
    detail = client.patch("/api/config", json={"safety": {"f_min_n": 9.0}}).json()["detail"][0]
    assert detail["type"] == "config_error"
    assert detail["ctx"]["unit"] == "N"


def test_a_loop_that_does_not_answer_is_503(client, loop):
    loop.timeout = True
    r = client.patch("/api/config", json={"scale": 0.5})
    assert r.status_code == 503
    assert "not answering" in r.json()["detail"]
    assert client.get("/api/config").status_code == 503


def test_a_loop_that_stopped_while_asked_is_503(client, loop):
    loop.stopped = True
    patched = client.patch("/api/config", json={"scale": 0.5})
    clutched = client.post("/api/clutch", json={"engaged": True})
    for r in (patched, clutched):
        assert r.status_code == 503
        assert "stopped" in r.json()["detail"]
