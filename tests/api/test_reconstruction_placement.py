"""A synthetic reconstruction of the tissue lands on the tissue; it can become the tissue (where the master
reaches it), a reset keeps it, and the default tissue comes back exactly, over REST and in the world."""

from __future__ import annotations

import io
import time

import cv2
import numpy as np
import pytest
import trimesh
from api_fake_world import AUTH, TOKEN, VIEWER_URL
from fastapi.testclient import TestClient
from test_reconstructions import wait_done

from console.api import create_app
from console.api.reconstruction_desk import ReconstructionDesk, Refused
from console.api.reconstructions import ReconstructionManager, run_reconstruction
from console.plant import tissue as tissue_mod
from console.sim.commands import RestoreDefaultTissue, SetTissueMesh
from console.sim.world import P_FULCRUM_TIP_HOME, World, default_surface
from console.sim.world_snapshot import tissue_json
from console.vision import synthetic_pair
from console.vision.tissue_scene import DEFAULT_SCOPE_JOINTS, tissue_scene

SIZE = [320, 240]
#: The tissue under the resting tool: its top, 12 mm below the tip.
DEFAULT_GAP_M = 0.012


def without_revision(tissue: dict) -> dict:
    return {k: v for k, v in tissue.items() if k != "revision"}


@pytest.fixture(scope="module")
def loop():
    from console.sim.client import LoopClient

    with LoopClient() as client:
        yield client


@pytest.fixture(scope="module")
def client(loop):
    app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL)
    with TestClient(app) as c:
        c.headers.update(AUTH)
        yield c


def test_a_synthetic_take_lands_on_the_tissue_becomes_it_survives_a_reset_and_the_default_comes_back(
    client, loop
):
    default = loop.snapshot()["tissue"]
    r = client.post("/api/reconstructions", json={"synthetic": {"seed": 0, "size": SIZE}})
    assert r.status_code == 202, r.text
    done = wait_done(client, r.json()["id"])
    assert done["status"] == "done", done["error"]
    assert done["params"]["synthetic"]["scene"] == "tissue" and done["mesh"]["frame"] == "fulcrum"

    mesh = trimesh.load(io.BytesIO(client.get(done["mesh"]["url"]).content), file_type="ply")
    d_m = np.abs(default_surface().signed_distance(np.asarray(mesh.vertices)).distance_m)
    # Registered with the scope pose it was seen from, the surface lies on the tissue model.
    assert len(d_m) > 5000 and np.median(d_m) < 0.5e-3 and np.mean(d_m < 2e-3) > 0.99, (
        np.median(d_m),
        np.percentile(d_m, [95, 99]),
    )

    r = client.post(f"/api/reconstructions/{done['id']}/tissue")
    assert r.status_code == 200, r.text
    tissue = r.json()["tissue"]
    assert tissue["applied"] and tissue["name"] == f"reconstruction {done['id']}"
    snap = loop.wait_snapshot(lambda s: s["tissue"].get("revision") == tissue["revision"])
    assert snap["tissue"]["kind"] == "mesh"
    # The new tissue is where the old one was: under the resting tool, as far below it as before.
    gap_m = snap["safety"]["distance_m"]
    assert abs(gap_m - DEFAULT_GAP_M) < 2e-3, gap_m

    # A reset homes the robot and keeps the environment: the reconstructed tissue stays.
    assert client.post("/api/reset", json={"home": True}).status_code == 200
    assert loop.wait_snapshot(lambda s: s["mode"] == "following")["tissue"]["kind"] == "mesh"

    r = client.post("/api/tissue/default")
    assert r.status_code == 200 and r.json()["command"] == "tissue_default", r.text
    back = loop.wait_snapshot(lambda s: s["tissue"]["revision"] > tissue["revision"])["tissue"]
    assert without_revision(back) == without_revision(default)


def test_using_an_unknown_or_unfinished_reconstruction_as_tissue_is_refused_and_changes_nothing(client, loop):
    before = loop.snapshot()["tissue"]
    r = client.post("/api/reconstructions/nope/tissue")
    assert r.status_code == 404 and "no reconstruction" in r.json()["detail"]
    job = client.post("/api/reconstructions", json={"synthetic": {"size": [64, 64]}}).json()
    r = client.post(f"/api/reconstructions/{job['id']}/tissue")
    assert r.status_code in (200, 409)  # 200 only if the tiny job finished already
    if r.status_code == 409:
        assert "poll it until its status is done" in r.json()["detail"]
        assert loop.snapshot()["tissue"]["revision"] == before["revision"]
    wait_done(client, job["id"])
    client.post("/api/tissue/default")


def test_the_world_restores_its_default_tissue_exactly_after_a_mesh():
    w = World()
    before = tissue_json(w)
    v = np.array([[-0.1, -0.1, 0.11], [0.1, -0.1, 0.11], [0.0, 0.1, 0.11]])
    w.handle(SetTissueMesh(v, np.array([[0, 2, 1]]), "a triangle"))
    assert tissue_json(w)["kind"] == "mesh"
    out = w.handle(RestoreDefaultTissue())
    assert out == {"tissue": "default", "revision": before["revision"] + 2}
    after = tissue_json(w)
    assert without_revision(after) == without_revision(before)
    p = np.array([[0.0, 0.0, 0.10], [0.01, -0.02, 0.115]])
    got, want = w.surface.signed_distance(p), default_surface().signed_distance(p)
    assert np.array_equal(got.distance_m, want.distance_m) and np.array_equal(got.normal, want.normal)
    assert tissue_mod.gap_m(w.surface, P_FULCRUM_TIP_HOME) == pytest.approx(DEFAULT_GAP_M)


def test_a_synthetic_jobs_progress_moves_through_the_render():
    """The render is most of a synthetic job's time: its progress moves inside it, not at one value."""
    seen: list[tuple[float, str]] = []
    spec = {"source": "synthetic", "seed": 0, "size": [160, 120], "baseline_m": 0.01, "scene": "tissue",
            "tissue": tissue_json(World()), "method": "sgbm", "measure": "report", "depth_range_m": None,
            "use_as_tissue": False}  # fmt: skip
    run_reconstruction(spec, lambda f, stage: seen.append((f, stage)))
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] >= 0.9
    render = [f for f, stage in seen if stage == "rendering the synthetic scene"]
    assert len(set(render)) >= 10 and max(render) - min(render) > 0.6, render


def test_the_tabs_upload_of_a_pair_about_the_default_pose_lands_on_the_tissue_and_junk_is_refused(loop):
    scene = tissue_scene(loop.snapshot()["tissue"], seed=3)
    lens_m = DEFAULT_SCOPE_JOINTS.insertion_m
    pair = synthetic_pair(3, width_px=SIZE[0], height_px=SIZE[1], insertion_m=lens_m, scene=scene)
    png = [cv2.imencode(".png", im)[1].tobytes() for im in (pair.image1, pair.image2)]
    manager = ReconstructionManager(loop)
    desk = ReconstructionDesk(manager)
    try:
        with pytest.raises(Refused, match=r"image1.*not an image file"):
            desk.upload(("left.png", b"not a png"), ("right.png", png[1]), 0.010)
        with pytest.raises(Refused, match="baseline_m"):
            desk.upload(("left.png", png[0]), ("right.png", png[1]), 0.5)
        assert manager.list() == []  # refused: no job
        job = desk.upload(("left.png", png[0]), ("right.png", png[1]), pair.motion.baseline_m)
        deadline = time.monotonic() + 120
        while manager.get(job["id"])["status"] not in ("done", "failed"):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        done = manager.get(job["id"])
        assert done["status"] == "done", done["error"]
        vertices = np.asarray(manager.surface(job["id"])[0], float)
        d_m = np.abs(default_surface().signed_distance(vertices).distance_m)
        assert np.median(d_m) < 0.5e-3 and np.mean(d_m < 2e-3) > 0.99, np.percentile(d_m, [50, 99])
    finally:
        manager.close()
