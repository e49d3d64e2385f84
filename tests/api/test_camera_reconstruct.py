"""``POST /api/camera/reconstruct`` over the real World: two views of the live scope with a known joint step
(the arm steps to the second view and back, or with ``move_arm`` false stays), reconstructed in a worker,
listed with the other reconstructions, shown, and usable as the tissue; bad input is 422 naming the field
and starts nothing."""

from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest
import trimesh
from api_fake_world import AUTH, TOKEN, VIEWER_URL, InlineLoop
from fastapi.testclient import TestClient
from test_reconstructions import wait_done

from console.api import create_app
from console.sim.world import World, default_surface
from tests.ticking import ticking


@pytest.fixture
def scope():
    """An app over the real World whose reconstructions reach it and a recording scene."""
    loop, shown = InlineLoop(World()), []
    app = create_app(
        loop, token=TOKEN, viewer_url=VIEWER_URL, on_surface=lambda name, mesh: shown.append((name, mesh))
    )
    with TestClient(app) as c:
        c.headers.update(AUTH)
        yield c, loop, shown


def test_two_views_of_the_live_scope_are_reconstructed_onto_the_tissue_and_can_become_it(scope):
    client, loop, shown = scope
    # The scope somewhere off its home, through a 30-degree lens: the surface must still land on the tissue.
    off_home = {"joints": {"pan_rad": 0.1, "tilt_rad": -0.05}, "lens_angle_deg": 30}
    r = client.patch("/api/camera", json=off_home)
    assert r.status_code == 200, r.text
    before = loop.run(400)["camera"]
    assert not before["moving"]

    with ticking(loop):  # the arm steps to the second view and back while the world runs
        r = client.post("/api/camera/reconstruct", json={"size": [320, 256]})
        assert r.status_code == 202, r.text
        back = False
        for _ in range(300):
            cam = loop.snapshot()["camera"]
            back = not cam["moving"] and cam["joints"] == before["joints"]
            if back:
                break
            time.sleep(0.01)
        assert back, "the arm did not come back to the first view"
    job = r.json()
    assert job["source"] == "scope" and r.headers["location"] == f"/api/reconstructions/{job['id']}"
    scope_params = job["params"]["scope"]
    assert scope_params["joints"] == before["joints"] and scope_params["arm_moved"]
    assert scope_params["step"]["pan_rad"] == pytest.approx(math.radians(5.0))
    reached = scope_params["joints2"]  # where the arm reported itself at the second view
    assert reached["pan_rad"] == pytest.approx(before["joints"]["pan_rad"] + math.radians(5.0), abs=1e-6)
    assert 0.004 < scope_params["baseline_m"] < 0.007
    done = wait_done(client, job["id"])
    assert done["status"] == "done", done["error"]

    stats = done["stats"]
    assert stats["scale_known"] and stats["scale_source"].startswith("motion given")
    assert stats["density"] > 0.5 and stats["truth"]["depth_mae_m"] < 0.002, stats["truth"]
    assert done["pose"]["source"] == "live scope" and done["mesh"]["frame"] == "fulcrum"
    assert done["pose"]["scope_joints"] == before["joints"]
    assert [j["id"] for j in client.get("/api/reconstructions").json()["data"]] == [job["id"]]
    assert done["scene"]["shown"] and shown[-1][0] == done["scene"]["name"]

    mesh = trimesh.load(io.BytesIO(client.get(done["mesh"]["url"]).content), file_type="ply")
    d_m = np.abs(default_surface().signed_distance(np.asarray(mesh.vertices)).distance_m)
    assert len(d_m) > 5000 and np.median(d_m) < 0.5e-3 and np.mean(d_m < 2e-3) > 0.99, (
        np.median(d_m),
        np.percentile(d_m, [95, 99]),
    )

    r = client.post(f"/api/reconstructions/{job['id']}/tissue")
    assert r.status_code == 200, r.text
    assert r.json()["tissue"]["applied"]
    assert loop.snapshot()["tissue"]["kind"] == "mesh"


BAD = {
    "pan step beyond 10 degrees": ({"step": {"pan_rad": 0.5}}, ["body", "step", "pan_rad"], "less than"),
    "no baseline (a roll)": ({"step": {"pan_rad": 0.0, "roll_rad": 0.1}}, ["body", "step"], "lens 0.0 mm"),
    "along the axis (an insertion)": (
        {"step": {"pan_rad": 0.0, "insertion_m": 0.005}},
        ["body", "step"],
        "along its optical axis",
    ),
    "too small": ({"size": [32, 32]}, ["body"], "each side in 64..640"),
    "unknown field": ({"zoom": 2}, ["body", "zoom"], "Extra inputs are not permitted"),
    "a string step": ({"step": {"pan_rad": "0.1"}}, ["body", "step", "pan_rad"], "valid number"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_input_is_422_and_starts_nothing(scope, name):
    client, loop, _ = scope
    body, loc, fragment = BAD[name]
    before = loop.snapshot()["camera"]["target"]
    r = client.post("/api/camera/reconstruct", json=body)
    assert r.status_code == 422, r.text
    assert any(d["loc"] == loc for d in r.json()["detail"]), r.text
    assert fragment in r.text
    assert client.get("/api/reconstructions").json()["count"] == 0
    assert loop.snapshot()["camera"]["target"] == before


def test_with_move_arm_false_the_arm_stays_and_the_second_view_is_rendered(scope):
    client, loop, _ = scope
    before = loop.snapshot()["camera"]
    r = client.post("/api/camera/reconstruct", json={"move_arm": False, "size": [96, 80]})
    assert r.status_code == 202, r.text
    assert not r.json()["params"]["scope"]["arm_moved"]
    assert loop.snapshot()["camera"]["target"] == before["target"]  # no target was ever sent


def test_a_mode_that_drives_the_arm_is_409_and_nothing_moves(scope):
    client, loop, _ = scope
    assert client.patch("/api/camera", json={"mode": "follow"}).status_code == 200
    before = loop.snapshot()["camera"]["target"]
    r = client.post("/api/camera/reconstruct", json={})
    assert r.status_code == 409 and "move_arm false" in r.text, r.text
    assert loop.snapshot()["camera"]["target"] == before
    assert client.get("/api/reconstructions").json()["count"] == 0


def test_a_step_beyond_the_arms_limits_is_422_saying_which_way(scope):
    client, loop, _ = scope
    client.patch("/api/camera", json={"joints": {"pan_rad": 0.68}})
    loop.run(2000)
    r = client.post("/api/camera/reconstruct", json={})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "step", "pan_rad"]
    assert "step the other way" in r.text
    assert client.get("/api/reconstructions").json()["count"] == 0
    with ticking(loop):
        assert client.post("/api/camera/reconstruct", json={"step": {"pan_rad": -0.08}}).status_code == 202


def test_a_console_that_cannot_render_its_tissue_is_409(client):
    """The suite's fake world has no tissue model to render: refused before a job exists."""
    r = client.post("/api/camera/reconstruct")
    assert r.status_code == 409 and "cannot render the current tissue" in r.json()["detail"], r.text
    assert client.get("/api/reconstructions").json()["count"] == 0


def test_a_loop_that_does_not_tick_is_409_at_once_and_the_arm_is_sent_back(scope):
    client, loop, _ = scope
    before = loop.snapshot()["camera"]["target"]
    t0 = time.monotonic()
    r = client.post("/api/camera/reconstruct", json={})  # nothing ticks this loop: the arm cannot move
    assert r.status_code == 409 and "not ticking" in r.text, r.text
    assert time.monotonic() - t0 < 2.0
    assert loop.snapshot()["camera"]["target"] == before  # sent back to the first view
    assert client.get("/api/reconstructions").json()["count"] == 0
