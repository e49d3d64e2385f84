"""``/api/registrations``: a synthetic scene registered end to end, a surface that does not match, bad input
refused before a job exists, DELETE, and who may submit."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
import trimesh
from api_fake_world import TOKEN, VIEWER_URL, InlineLoop
from fastapi.testclient import TestClient

from console.api import create_app
from console.api.routes.registrations import MAX_BODY_BYTES
from console.auth.signin import Authenticator
from console.auth.users import Users
from console.vision.preop import model_scene, synthetic_scene

USERS, OBSERVER = Users().add("olga", "observer", None)
ORGAN = {"reconstruction": "organ"}


class _Scene:
    """Stands in for the 3D scene: what ``on_overlay`` drew, by name."""

    def __init__(self):
        self.drawn: dict = {}

    def __call__(self, name, overlay):
        if overlay is None:
            self.drawn.pop(name, None)
        else:
            self.drawn[name] = overlay


class _Surfaces:
    """A done reconstruction whose surface is ``vertices`` (the manager's view the route reads)."""

    def __init__(self, surfaces: dict[str, np.ndarray]):
        self.surfaces = surfaces

    def get(self, rec_id):
        return {"id": rec_id, "status": "done"} if rec_id in self.surfaces else None

    def surface(self, rec_id):
        v = self.surfaces[rec_id]
        return v, np.zeros((0, 3), int), np.zeros_like(v)

    def current_tissue(self, tissue=None):
        return {}

    def close(self):
        pass


@pytest.fixture
def scene():
    return _Scene()


@pytest.fixture
def surfaces():
    _model, points, _truth = synthetic_scene(seed=3)
    plane = np.c_[np.random.default_rng(0).uniform(-0.08, 0.08, (5000, 2)), np.zeros(5000)]
    return _Surfaces({"organ": points, "plane": plane})


@pytest.fixture
def client(fake_registry, scene, surfaces, maps):
    auth = Authenticator(TOKEN, USERS)
    app = create_app(InlineLoop(), token=TOKEN, viewer_url=VIEWER_URL, controllers=fake_registry, maps=maps,
                     on_overlay=scene, auth=auth, reconstructions=surfaces)  # type: ignore[arg-type]  # fmt: skip
    with TestClient(app) as c:
        c.headers.update({"Authorization": f"Bearer {TOKEN}"})
        yield c


def _finish(client, job_id: str, timeout_s: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/api/registrations/{job_id}").json()
        if job["status"] in ("done", "failed"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"registration {job_id} did not finish: {job}")


def _model_file(mesh_or_scene, name: str = "model.ply") -> dict:
    return {
        "model": (
            name,
            io.BytesIO(mesh_or_scene.export(file_type=name.rsplit(".", 1)[1])),
            "application/octet-stream",
        )
    }


def test_a_synthetic_scene_registers_within_a_millimetre_and_becomes_the_overlay(client, scene):
    r = client.post("/api/registrations", json={"scene": {"name": "synthetic", "seed": 1}})
    assert r.status_code == 202 and r.headers["Location"].endswith(r.json()["id"])
    job = _finish(client, r.json()["id"])
    assert job["status"] == "done" and job["succeeded"] is True, job
    assert job["tre_mm"] < 1.0 and job["fitness"] > 0.9 and job["inlier_rmse_mm"] < 1.0
    assert np.array(job["T_patient_model"]).shape == (4, 4)
    assert job["overlay"]["shown"] and set(scene.drawn) == {job["overlay"]["name"]}
    # Under the console's tissue (its top 112 mm down the fulcrum's z), not around the trocar.
    (drawn,) = scene.drawn.values()
    tumour = np.mean(drawn.targets["tumour"][0], axis=0)
    assert 0.112 < tumour[2] < 0.2 and np.min(drawn.surface[0][:, 2]) > 0.09, tumour
    overlay = client.get("/api/state").json()["overlay"]
    assert overlay["registration"] == job["id"] and set(overlay["targets"]) == {"tumour", "vessel"}

    assert client.delete(f"/api/registrations/{job['id']}").status_code == 200
    assert not scene.drawn and client.get("/api/state").json()["overlay"] is None
    assert client.get(f"/api/registrations/{job['id']}").status_code == 404
    assert client.delete(f"/api/registrations/{job['id']}").status_code == 404


def test_a_model_file_onto_a_reconstruction_that_matches_it_succeeds(client, scene):
    model, _points, _truth = synthetic_scene(seed=3)
    r = client.post("/api/registrations", files=_model_file(model_scene(model), "liver.glb"),
                    data={"reconstruction": "organ"})  # fmt: skip
    assert r.status_code == 202, r.text
    job = _finish(client, r.json()["id"])
    assert job["succeeded"] is True and job["tre_mm"] is None  # a file carries no truth
    assert job["params"]["model"]["filename"] == "liver.glb"


def test_a_scene_at_the_origin_is_where_the_python_function_puts_it(client, scene):
    r = client.post("/api/registrations", json={"scene": {"seed": 1, "placement": "origin"}})
    job = _finish(client, r.json()["id"])
    assert job["succeeded"] and job["tre_mm"] < 1.0
    (drawn,) = scene.drawn.values()
    assert np.linalg.norm(np.mean(drawn.surface[0], axis=0)) < 0.03
    bad = client.post("/api/registrations", json={"scene": {"seed": 1, "placement": "table"}})
    assert bad.status_code == 422 and "placement" in bad.text


def test_a_plane_is_not_the_organ_the_registration_says_it_failed_and_draws_nothing(client, scene):
    r = client.post("/api/registrations", json={"scene": {"seed": 0}, "reconstruction": "plane"})
    job = _finish(client, r.json()["id"])
    assert job["status"] == "done" and job["succeeded"] is False and job["reason"]
    assert job["overlay"] is None and not scene.drawn
    assert client.get("/api/state").json()["overlay"] is None


def test_a_sphere_as_the_model_does_not_register_onto_the_organ(client, scene):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    r = client.post(
        "/api/registrations", files=_model_file(sphere, "ball.stl"), data={"reconstruction": "organ"}
    )
    job = _finish(client, r.json()["id"])
    assert job["succeeded"] is False and not scene.drawn


def _nan_mesh() -> trimesh.Trimesh:
    mesh = trimesh.creation.box()
    vertices = np.array(mesh.vertices)
    vertices[0] = np.nan
    return trimesh.Trimesh(vertices, mesh.faces, process=False)


@pytest.mark.parametrize(
    "files, data, status, says",
    [
        ({"model": ("empty.stl", io.BytesIO(b""), "model/stl")}, ORGAN, 422, "empty"),
        ({"model": ("notes.ply", io.BytesIO(b"not a mesh at all"), "text/plain")}, ORGAN, 422, "not a mesh"),
        ({"model": ("notes.txt", io.BytesIO(b"x"), "text/plain")}, ORGAN, 422, "extension"),
        ("nan", ORGAN, 422, "NaN"),
        ("box", {"reconstruction": "nowhere"}, 422, "no reconstruction"),
        ("box", {}, 422, "needs a reconstruction"),
        ("box", {"reconstruction": "organ", "init": "guess"}, 422, "init"),
    ],
)  # fmt: skip
def test_bad_input_is_refused_and_changes_nothing(client, scene, files, data, status, says):
    if files == "nan":
        files = _model_file(_nan_mesh())
    elif files == "box":
        files = _model_file(trimesh.creation.box(extents=(0.1, 0.1, 0.1)))
    r = client.post("/api/registrations", files=files, data=data)
    assert r.status_code == status and says in r.text, r.text
    assert client.get("/api/registrations").json()["count"] == 0 and not scene.drawn


def test_json_without_a_scene_and_an_upload_over_the_limit_are_refused(client, scene):
    assert client.post("/api/registrations", json={"reconstruction": "organ"}).status_code == 422
    assert client.post("/api/registrations", json={"scene": {"seed": -1}}).status_code == 422
    big = {"model": ("big.stl", io.BytesIO(b"\0" * (MAX_BODY_BYTES + 1)), "model/stl")}
    r = client.post("/api/registrations", files=big, data={"reconstruction": "organ"})
    assert r.status_code == 413 and "MB" in r.json()["detail"]
    assert client.get("/api/registrations").json()["count"] == 0 and not scene.drawn


def test_an_observer_may_read_but_not_register_or_delete(client):
    observer = {"Authorization": f"Bearer {OBSERVER}"}
    r = client.post("/api/registrations", json={"scene": {"seed": 0}}, headers=observer)
    assert r.status_code == 403 and r.json()["role_needed"] == "operator"
    assert client.delete("/api/registrations/x", headers=observer).status_code == 403
    assert client.get("/api/registrations", headers=observer).status_code == 200
    assert client.get("/api/registrations").json()["count"] == 0
