"""``/api/tissue`` and ``/api/tactile`` over the real World, in this process: a scene is set and read back,
the master's taxel frame and the stiffness map are served, and bad input is 422 naming the field with
nothing changed."""

from __future__ import annotations

import io

import numpy as np
import pytest
from api_fake_world import AUTH, TOKEN, VIEWER_URL, InlineLoop
from fastapi.testclient import TestClient
from PIL import Image

from console.api import create_app
from console.api.tactile_schemas import TactileFramePublic, TactileMapPublic, TissuePublic


@pytest.fixture
def api(world_client):
    return world_client


def _press(loop: InlineLoop, ticks: int = 2500) -> None:
    """The hand goes down onto the patch (as tests/sim/test_palpation_loop.py does)."""
    w = loop.world
    home = w.master.position_m.copy()
    with loop._lock:
        for k in range(ticks):
            w.set_target(home + np.array([0.0, 0.0, -min(0.025e-3 * k, 0.05)]))
            w.step()
        loop._snap = loop._publish()


def test_the_default_tissue_reads_back_without_a_scene(api):
    r = api.get("/api/tissue")
    assert r.status_code == 200, r.text
    body = TissuePublic.model_validate(r.json())
    assert body.scene == "default" and body.inclusions is None and body.stiffness_n_per_m == 500.0
    assert api.get("/api/tactile").status_code == 404
    assert "PATCH /api/tissue" in api.get("/api/tactile/map").json()["detail"]
    assert api.get("/api/tactile/map.png").status_code == 404


def test_a_scene_is_set_pressed_and_its_frame_and_map_are_served(api, world_loop):
    r = api.patch("/api/tissue", json={"scene": "single-inclusion", "stiffness_n_per_m": 400})
    assert r.status_code == 200, r.text
    body = TissuePublic.model_validate(r.json())
    assert body.scene == "single-inclusion" and body.stiffness_n_per_m == 400.0
    assert body.inclusions == [{"center_m": [0.004, -0.003, 0.005], "radii_m": [0.004] * 3,
                                "stiffness_ratio": 4.0}]  # fmt: skip
    assert api.get("/api/config").json()["tissue"]["stiffness_n_per_m"] == 400.0
    assert api.patch("/api/config", json={"delay_ms": {"forward": 10, "backward": 30}}).status_code == 200

    _press(world_loop)
    frame = TactileFramePublic.model_validate(api.get("/api/tactile").json())
    assert np.array(frame.pressure_kpa).shape == (frame.rows, frame.cols) == (8, 8)
    assert np.max(frame.pressure_kpa) > 1.0
    assert frame.age_ms is not None and frame.age_ms >= 30.0 - 1e-6
    assert frame.time_s == pytest.approx(world_loop.world.t_s - 0.030, abs=1e-9)
    state = api.get("/api/state").json()
    assert state["tactile"]["pressure_kpa"] == frame.pressure_kpa

    m = TactileMapPublic.model_validate(api.get("/api/tactile/map").json())
    assert len(m.x_m) == len(m.stiffness_ratio) == 41 and m.cells_pressed > 0
    png = api.get("/api/tactile/map.png")
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(png.content)).size == (41 * 8, 41 * 8)


def test_a_random_scene_is_hidden_until_revealed(api):
    body = api.patch("/api/tissue", json={"scene": "random", "seed": 11}).json()
    assert body["inclusions"] is None and body["reveal"] is False and body["seed"] is None
    assert api.get("/api/state").json()["tissue"]["palpation"]["inclusions"] is None
    body = api.patch("/api/tissue", json={"reveal": True}).json()
    assert len(body["inclusions"]) == 1 and body["seed"] == 11


def test_custom_inclusions_and_the_default_back(api):
    inc = {"center_m": [0.0, 0.005, 0.008], "radii_m": [0.003, 0.003, 0.002], "stiffness_ratio": 3}
    body = api.patch("/api/tissue", json={"inclusions": [inc]}).json()
    assert body["scene"] == "custom" and body["inclusions"][0]["stiffness_ratio"] == 3.0
    assert api.post("/api/tissue/default").status_code == 200
    assert api.get("/api/tissue").json()["scene"] == "default"
    assert api.patch("/api/tissue", json={"scene": "vessel"}).json()["scene"] == "vessel"
    assert api.patch("/api/tissue", json={"scene": "default"}).json()["scene"] == "default"


INC = {"center_m": [0.0, 0.0, 0.006], "radii_m": [0.003, 0.003, 0.003], "stiffness_ratio": 2.0}
BAD = {
    "outside the patch": ({"inclusions": [{**INC, "center_m": [0.03, 0.0, 0.006]}]},
                          ["body", "inclusions", 0, "center_m"], "outside the patch"),
    "negative radius": ({"inclusions": [{**INC, "radii_m": [-0.003, 0.003, 0.003]}]},
                        ["body", "inclusions", 0, "radii_m", 0], "greater than 0"),
    "ratio below one": ({"inclusions": [{**INC, "stiffness_ratio": 0.5}]},
                        ["body", "inclusions", 0, "stiffness_ratio"], "greater than or equal to 1"),
    "nan centre": ('{"inclusions": [{"center_m": [0, NaN, 0.006], "radii_m": [0.003, 0.003, 0.003], '
                   '"stiffness_ratio": 2}]}', ["body", "inclusions", 0, "center_m", 1], "finite"),
    "not buried": ({"inclusions": [{**INC, "center_m": [0.0, 0.0, 0.002]}]},
                   ["body", "inclusions", 0, "center_m"], "buried"),
    "unknown scene": ({"scene": "tumour"}, ["body", "scene"], "default"),
    "scene and inclusions": ({"scene": "vessel", "inclusions": [INC]}, ["body", "inclusions"], "custom"),
    "stiffness": ({"stiffness_n_per_m": 1e9}, ["body", "stiffness_n_per_m"], "less than or equal"),
    "reveal with no scene": ({"reveal": True}, ["body", "reveal"], "no palpation scene"),
    "unknown field": ({"depth_m": 0.01}, ["body", "depth_m"], "Extra inputs"),
    "good scene, bad stiffness": ({"scene": "vessel", "stiffness_n_per_m": -5},
                                  ["body", "stiffness_n_per_m"], "greater than or equal"),
}  # fmt: skip


@pytest.mark.parametrize("name", BAD)
def test_bad_input_is_422_naming_the_field_and_changes_nothing(api, world_loop, name):
    body, loc, words = BAD[name]
    w = world_loop.world
    before = (api.get("/api/tissue").json(), w.config.to_json(), w.surface, w.palpation)
    if isinstance(body, str):
        r = api.patch("/api/tissue", content=body, headers={"content-type": "application/json"})
    else:
        r = api.patch("/api/tissue", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(d["loc"] == loc and words in d["msg"] for d in detail), detail
    assert (api.get("/api/tissue").json(), w.config.to_json(), w.surface, w.palpation) == before


def test_bad_input_over_a_scene_leaves_the_scene(api, world_loop):
    api.patch("/api/tissue", json={"scene": "two-inclusions"})
    rig = world_loop.world.palpation
    r = api.patch("/api/tissue", json={"inclusions": [{**INC, "center_m": [0.0, 0.05, 0.006]}]})
    assert r.status_code == 422 and world_loop.world.palpation is rig


def test_only_an_instructor_sets_the_scene():
    from console.api.access import route_role

    assert route_role("PATCH", "/api/tissue") == "instructor"
    for path in ("/api/tissue", "/api/tactile", "/api/tactile/map", "/api/tactile/map.png"):
        assert route_role("GET", path) == "observer"


def test_over_the_loop_process_the_frames_arrive_one_backward_delay_old():
    from console.sim.client import LoopClient

    with LoopClient() as loop:
        app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL)
        with TestClient(app) as c:
            c.headers.update(AUTH)
            assert (
                c.patch("/api/config", json={"delay_ms": {"forward": 20, "backward": 40}}).status_code == 200
            )
            r = c.patch("/api/tissue", json={"scene": "two-inclusions"})
            assert r.status_code == 200 and r.json()["scene"] == "two-inclusions", r.text
            snap = loop.wait_snapshot(lambda s: (s.get("tactile") or {}).get("time_s") is not None, 5.0)
            assert snap["tactile"]["age_ms"] == pytest.approx(40.0, abs=1e-6)
            frame = c.get("/api/tactile").json()
            assert frame["scene"] == "two-inclusions" and frame["age_ms"] >= 40.0 - 1e-6
            assert c.get("/api/tactile/map").status_code == 200
            assert c.patch("/api/tissue", json={"scene": "default"}).json()["scene"] == "default"
            loop.wait_snapshot(lambda s: "tactile" not in s, 5.0)
            assert c.get("/api/tactile").status_code == 404


def test_the_tactile_array_over_rest(api):
    assert api.patch("/api/tissue", json={"tactile": {"rate_hz": 100}}).status_code == 422  # no scene
    api.patch("/api/tissue", json={"scene": "uniform"})
    r = api.patch("/api/tissue", json={"tactile": {"rows": 4, "size_m": [0.008, 0.012], "rate_hz": 250}})
    assert r.status_code == 200, r.text
    assert r.json()["tactile"] | {"noise_kpa": None} == {"rows": 4, "cols": 8, "size_m": [0.008, 0.012],
                                                         "noise_kpa": None, "saturation_kpa": 100.0,
                                                         "rate_hz": 250.0}  # fmt: skip
    for bad, loc in (({"rate_hz": 0}, "rate_hz"), ({"rows": 0}, "rows"), ({"size_m": [0.01, -1]}, "size_m"),
                     ({"noise_kpa": -1}, "noise_kpa"), ({"taxels": 3}, "taxels")):  # fmt: skip
        r = api.patch("/api/tissue", json={"tactile": bad})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"][:3] == ["body", "tactile", loc], r.text
    assert api.get("/api/tissue").json()["tactile"]["rate_hz"] == 250.0
