"""``/api/reconstructions``: surfaces from two images or a synthetic scene, in a worker, into the scene and
the loop; every unusable input answered 413/415/422 with the reason before a job exists."""

from __future__ import annotations

import io
import json
import os
import time

import api_fake_world
import cv2
import numpy as np
import pytest
import trimesh
from api_fake_world import AUTH, TOKEN, VIEWER_URL
from fastapi.testclient import TestClient

from console.api import create_app
from console.api.reconstructions import TISSUE_MAX_TRIANGLES, ReconstructionManager
from console.api.routes.reconstructions import MAX_BODY_BYTES, MAX_IMAGE_BYTES
from console.sim.commands import SetTissueMesh
from console.vision import synthetic_pair
from console.vision.pose import invert_T, transform_points

SIZE = (160, 120)


def png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


@pytest.fixture(scope="module")
def pair():
    return synthetic_pair(0, width_px=SIZE[0], height_px=SIZE[1])


@pytest.fixture(scope="module")
def upload(pair):
    """A complete, valid upload of the synthetic pair: files and fields."""
    files = {"image1": ("left.png", png(pair.image1)), "image2": ("right.png", png(pair.image2))}
    fields = {
        "intrinsics": json.dumps(pair.intrinsics.to_json()),
        "motion": json.dumps(pair.motion.to_json()),
        "pose": json.dumps({"T_fulcrum_cam": pair.view1.T_fulcrum_cam.tolist()}),
    }
    return files, fields


def wait_done(client, rec_id, timeout_s=120.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/api/reconstructions/{rec_id}").json()
        if job["status"] in ("done", "failed"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"reconstruction {rec_id} did not finish: {job}")


class RecordingLoop(api_fake_world.InlineLoop):
    def __init__(self):
        super().__init__()
        self.calls = []

    def call(self, cmd, timeout_s=2.0):
        self.calls.append(cmd)
        return super().call(cmd, timeout_s)


@pytest.fixture
def scene_client(fake_registry):
    """An app whose reconstructions reach a recording loop and a recording scene."""
    loop, shown = RecordingLoop(), []
    app = create_app(
        loop,
        token=TOKEN,
        viewer_url=VIEWER_URL,
        controllers=fake_registry,
        on_surface=lambda name, mesh: shown.append((name, mesh)),
    )
    with TestClient(app) as c:
        c.headers.update(AUTH)
        yield c, loop, shown


# -- end to end --------------------------------------------------------------------------------------------
def test_a_synthetic_scene_is_reconstructed_end_to_end_and_becomes_the_tissue_of_the_real_loop():
    from console.sim.client import LoopClient

    with LoopClient() as loop:
        app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL)
        with TestClient(app) as client:
            client.headers.update(AUTH)
            body = {"synthetic": {"seed": 0, "size": list(SIZE)}, "use_as_tissue": True}
            r = client.post("/api/reconstructions", json=body)
            assert r.status_code == 202, r.text
            job = r.json()
            assert job["status"] in ("queued", "running") and job["source"] == "synthetic"
            assert r.headers["location"] == f"/api/reconstructions/{job['id']}"
            assert client.get(f"/api/reconstructions/{job['id']}/mesh.ply").status_code == 409

            # The REST event loop and the 1 kHz loop both keep going while the worker reconstructs.
            t0 = loop.snapshot()["time_s"]
            start = time.monotonic()
            assert client.get("/api/state").status_code == 200
            assert time.monotonic() - start < 0.5
            done = wait_done(client, job["id"])
            assert done["status"] == "done", done["error"]
            assert loop.snapshot()["time_s"] > t0

            stats = done["stats"]
            assert stats["method"] == "sgbm" and stats["scale_known"] is True
            assert stats["scale_source"].startswith("motion given")
            assert stats["density"] > 0.5 and stats["timing_s"]["total_s"] > 0
            assert stats["truth"]["depth_mae_m"] < 0.002
            assert done["mesh"]["frame"] == "fulcrum" and done["pose"]["source"] == "synthetic scope"

            ply = client.get(done["mesh"]["url"])
            assert ply.status_code == 200 and ply.headers["content-type"] == "application/octet-stream"
            mesh = trimesh.load(io.BytesIO(ply.content), file_type="ply")
            assert len(mesh.vertices) == done["mesh"]["vertices"] > 5000
            assert len(mesh.faces) == done["mesh"]["triangles"]
            assert mesh.visual.vertex_colors.shape == (len(mesh.vertices), 4)
            T_cam_fulcrum = invert_T(np.array(done["pose"]["T_fulcrum_cam"]))
            z_m = transform_points(T_cam_fulcrum, np.asarray(mesh.vertices))[:, 2]
            # The scene lies 60-110 mm from the lens; stereo leaves a few outliers at occlusion edges.
            assert np.mean((z_m > 0.060) & (z_m < 0.110)) > 0.99 and 0.070 < np.median(z_m) < 0.095

            depth = np.load(io.BytesIO(client.get(done["depth"]["url"]).content))
            assert depth.dtype == np.float32 and depth.shape == (SIZE[1], SIZE[0])
            assert np.isnan(depth).any() and 0.05 <= np.nanmin(depth) < np.nanmax(depth) <= 0.15

            tissue = done["tissue"]
            assert tissue["applied"] and 0 < tissue["triangles"] <= TISSUE_MAX_TRIANGLES
            snap = loop.wait_snapshot(lambda s: s["tissue"].get("revision") == tissue["revision"])
            assert snap["tissue"]["kind"] == "mesh" and snap["tissue"]["name"] == tissue["name"]
            assert done["scene"]["shown"] is False and "no 3D scene" in done["scene"]["error"]
            assert [j["id"] for j in client.get("/api/reconstructions").json()["data"]] == [job["id"]]


def test_an_upload_is_shown_in_the_scene_and_sent_to_the_loop_decimated(scene_client, upload):
    client, loop, shown = scene_client
    files, fields = upload
    r = client.post("/api/reconstructions", files=files, data={**fields, "use_as_tissue": "true"})
    assert r.status_code == 202, r.text
    assert r.json()["params"]["images"]["image1"] == {
        "filename": "left.png",
        "size_bytes": len(files["image1"][1]),
    }
    done = wait_done(client, r.json()["id"])
    assert done["status"] == "done", done["error"]
    assert done["pose"]["source"] == "T_fulcrum_cam" and done["scene"]["shown"] is True
    ((name, mesh),) = shown
    assert name == done["scene"]["name"] == f"reconstruction-{done['id']}"
    assert len(mesh.vertices) == done["mesh"]["vertices"]
    # In the fulcrum frame: the lens sits 120 mm past the fulcrum, the tissue 60-110 mm beyond it.
    assert 0.17 < np.median(mesh.vertices[:, 2]) < 0.24
    (cmd,) = [c for c in loop.calls if isinstance(c, SetTissueMesh)]
    assert len(cmd.faces) == done["tissue"]["triangles"] <= TISSUE_MAX_TRIANGLES < done["mesh"]["triangles"]
    assert np.isfinite(cmd.vertices_m).all() and cmd.name == done["tissue"]["name"]


def test_a_pair_without_parallax_fails_in_the_worker_with_the_reason(client, pair):
    files = {"image1": ("a.png", png(pair.image1)), "image2": ("b.png", png(pair.image1))}
    r = client.post("/api/reconstructions", files=files, data={"fov_deg": "68", "method": "report"})
    assert r.status_code == 202, r.text
    failed = wait_done(client, r.json()["id"])
    assert failed["status"] == "failed" and "parallax" in failed["error"], failed["error"]
    assert failed["stats"] is None and failed["mesh"] is None
    r = client.get(f"/api/reconstructions/{failed['id']}/depth.npy")
    assert r.status_code == 409 and "failed" in r.json()["detail"]


# -- bad input ---------------------------------------------------------------------------------------------
def _post(client, upload, files=None, **fields):
    f, d = upload
    return client.post("/api/reconstructions", files={**f, **(files or {})}, data={**d, **fields})


def _error(r, status_code, field, text):
    assert r.status_code == status_code, r.text
    detail = r.json()["detail"]
    if status_code == 422:
        (err,) = detail
        loc = ["body", *filter(None, field.split("."))]
        assert err["loc"][: len(loc)] == loc, err
        detail = err["msg"]
    assert text in detail, detail


FLAT = png(np.full((SIZE[1], SIZE[0], 3), 128, np.uint8))
SMALL = png(np.zeros((60, 80, 3), np.uint8))
ROT = np.eye(3).tolist()


def motion(R=ROT, t_m=(0.01, 0, 0)):
    return {"motion": json.dumps({"R": R, "t_m": list(t_m)})}


def pose(**pose):
    return {"pose": json.dumps(pose)}


K_100x80 = json.dumps({"K": [[100, 0, 50], [0, 100, 40], [0, 0, 1]], "width": 100, "height": 80})
BAD_UPLOADS = {
    "unreadable file": ({"image1": ("x.png", b"this is not an image")}, {}, "image1", "cannot read"),
    "empty file": ({"image2": ("x.png", b"")}, {}, "image2", "empty"),
    "different sizes": ({"image2": ("s.png", SMALL)}, {}, "image2", "differ"),
    "no texture": ({"image1": ("f.png", FLAT), "image2": ("f.png", FLAT)}, {}, "image1", "no texture"),
    "pure rotation": ({}, motion(t_m=(0, 0, 0)), "motion", "no baseline"),
    "along the optical axis": ({}, motion(t_m=(0, 0, 0.01)), "motion", "optical axis"),
    "not a rotation": ({}, motion(R=[[2, 0, 0], [0, 1, 0], [0, 0, 1]]), "motion", "not a rotation"),
    "malformed JSON": ({}, {"motion": '{"R": [[1, 0'}, "motion", "JSON"),
    "motion without t_m": ({}, {"motion": json.dumps({"R": ROT})}, "motion.t_m", "required"),
    "camera twice": ({}, {"fov_deg": "68"}, "fov_deg", "not both"),
    "no camera": ({}, {"intrinsics": ""}, "fov_deg", "give the camera"),
    "field of view out of range": ({}, {"intrinsics": "", "fov_deg": "200"}, "fov_deg", "less than"),
    "intrinsics for another size": ({}, {"intrinsics": K_100x80}, "intrinsics", "100x80"),
    "a pose that is not rigid": (
        {},
        pose(T_fulcrum_cam=(2 * np.eye(4)).tolist()),
        "pose.T_fulcrum_cam",
        "rigid",
    ),
    "joints beyond the holder": (
        {},
        pose(scope_joints={"pan_rad": 2.0}),
        "pose.scope_joints.pan_rad",
        "less",
    ),
    "two poses": ({}, pose(T_fulcrum_cam=np.eye(4).tolist(), scope_joints={}), "pose", "exactly one"),
    "tissue without a pose": ({}, {"pose": "", "use_as_tissue": "true"}, "use_as_tissue", "pose"),
    "tissue without scale": ({}, {"motion": "", "use_as_tissue": "1"}, "use_as_tissue", "metric"),
    "unknown method": ({}, {"method": "magic"}, "method", "sgbm"),
    "a misspelt field": ({}, {"fov": "68"}, "fov", "Extra inputs"),
    "a text field for an image": ({}, {"image1": "left.png"}, "image1", "uploaded file"),
}


@pytest.mark.parametrize(("files", "fields", "field", "text"), BAD_UPLOADS.values(), ids=BAD_UPLOADS.keys())
def test_an_unusable_upload_is_422_with_the_field_and_the_reason(client, upload, files, fields, field, text):
    if field == "image1" and "image1" in fields:
        upload = ({"image2": upload[0]["image2"]}, upload[1])
    _error(_post(client, upload, files, **fields), 422, field, text)
    assert client.get("/api/reconstructions").json()["count"] == 0  # no job was made


def test_a_missing_image_is_422(client, upload):
    files, fields = upload
    r = client.post("/api/reconstructions", files={"image1": files["image1"]}, data=fields)
    _error(r, 422, "image2", "missing")


def test_oversized_uploads_are_413_with_the_limit(client, upload):
    big = b"\x89PNG" + os.urandom(MAX_IMAGE_BYTES)
    _error(_post(client, upload, {"image2": ("big.png", big)}), 413, "", "at most 20 MB")
    wide = png(np.zeros((8, 4100, 3), np.uint8))  # a few hundred bytes, but too many pixels to decode
    _error(_post(client, upload, {"image1": ("wide.png", wide)}), 413, "", "4100x8 px")
    huge = {"image1": ("a.png", big), "image2": ("b.png", big + big)}
    _error(_post(client, upload, huge), 413, "", f"at most {MAX_BODY_BYTES >> 20} MB")


def test_an_oversized_chunked_upload_is_cut_off_at_the_limit(client):
    def chunks():
        for _ in range(MAX_BODY_BYTES // 2**20 + 8):
            yield b"x" * 2**20

    headers = {"Content-Type": "multipart/form-data; boundary=zzz"}
    r = client.post("/api/reconstructions", content=chunks(), headers=headers)
    _error(r, 413, "", "more than")


BAD_JSON = {
    "size too small": ({"synthetic": {"size": [10, 10]}}, "synthetic", "each side"),
    "size too large": ({"synthetic": {"size": [4096, 4096]}}, "synthetic", "each side"),
    "size as text": ({"synthetic": {"size": "640x480"}}, "synthetic.size", "list"),
    "no scene": ({"method": "sgbm"}, "synthetic", "required"),
    "unknown field": ({"synthetic": {}, "fov_deg": 68}, "fov_deg", "Extra inputs"),
    "seed as text": ({"synthetic": {"seed": "1"}}, "synthetic.seed", "integer"),
}


@pytest.mark.parametrize(("body", "field", "text"), BAD_JSON.values(), ids=BAD_JSON.keys())
def test_an_unusable_synthetic_request_is_422(client, body, field, text):
    _error(client.post("/api/reconstructions", json=body), 422, field, text)


def test_malformed_json_and_other_media_types_are_refused(client):
    headers = {"Content-Type": "application/json"}
    r = client.post("/api/reconstructions", content=b'{"synthetic": ', headers=headers)
    assert r.status_code == 422 and r.json()["detail"][0]["type"] == "json_invalid"
    r = client.post("/api/reconstructions", content=b"hello", headers={"Content-Type": "text/plain"})
    assert r.status_code == 415 and "multipart/form-data" in r.json()["detail"]
    r = client.post(
        "/api/reconstructions", content=b"--x\r\n", headers={"Content-Type": "multipart/form-data"}
    )
    _error(r, 422, "", "multipart")


@pytest.mark.parametrize("path", ["", "/mesh.ply", "/depth.npy"])
def test_an_unknown_id_is_404(client, path):
    r = client.get(f"/api/reconstructions/0123456789ab{path}")
    assert r.status_code == 404 and "0123456789ab" in r.json()["detail"]


# -- auth --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("method", "path"),
    [("POST", ""), ("GET", ""), ("GET", "/abc"), ("GET", "/abc/mesh.ply"), ("GET", "/abc/depth.npy")],
)
def test_every_reconstruction_endpoint_needs_the_token(anon, method, path):
    r = anon.request(method, f"/api/reconstructions{path}", json={"synthetic": {}})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"


def test_a_strangers_oversized_upload_is_401_not_413(anon):
    r = anon.post("/api/reconstructions", files={"image1": ("a.png", b"x" * (MAX_BODY_BYTES + 1))})
    assert r.status_code == 401


# -- the manager: bounded queue, dead and stuck workers --------------------------------------------------
def test_a_full_queue_is_429_and_dead_or_stuck_workers_fail_their_jobs(fake_registry):
    manager = ReconstructionManager(
        runner="stand_in_runners:hanging_or_dying", max_pending=1, job_timeout_s=2.0
    )
    app = create_app(api_fake_world.InlineLoop(), token=TOKEN, viewer_url=VIEWER_URL, reconstructions=manager)
    try:
        with TestClient(app) as client:
            client.headers.update(AUTH)
            # The fake world describes no tissue to render: the generated scene (the runner renders nothing).
            body = lambda seed: {"synthetic": {"seed": seed, "scene": "generated"}}  # noqa: E731
            post = lambda seed: client.post("/api/reconstructions", json=body(seed))  # noqa: E731
            stuck = post(1).json()
            deadline = time.monotonic() + 90  # a spawned worker imports the vision stack first
            while (job := client.get(f"/api/reconstructions/{stuck['id']}").json())["stage"] != "pretending":
                assert job["status"] == "running" and time.monotonic() < deadline, job
                time.sleep(0.05)
            crash = post(2)
            assert crash.status_code == 202
            full = post(3)
            assert full.status_code == 429 and "limit 1" in full.json()["detail"]
            stuck = wait_done(client, stuck["id"])
            assert stuck["status"] == "failed" and "no result within 2 s" in stuck["error"]
            crash = wait_done(client, crash.json()["id"])
            assert crash["status"] == "failed" and "died (exit code 3)" in crash["error"]
    finally:
        manager.close()


def test_the_next_job_runs_in_a_spare_worker_started_ahead_and_close_leaves_none():
    manager = ReconstructionManager(runner="stand_in_runners:says_its_pid", job_timeout_s=30.0, spare=True)

    def run_one() -> int:
        job_id = manager.submit("synthetic", {"seed": 0}, {})["id"]
        deadline = time.monotonic() + 90
        while (job := manager.get(job_id))["status"] not in ("done", "failed"):
            assert time.monotonic() < deadline, job
            time.sleep(0.05)
        assert job["status"] == "failed" and job["error"].startswith("worker pid "), job
        return int(job["error"].split()[-1])

    try:
        first = run_one()
        deadline = time.monotonic() + 10
        while manager._spare is None:  # started as the first job was handed out
            assert time.monotonic() < deadline
            time.sleep(0.05)
        spare = manager._spare[0]
        assert spare.pid != first and spare.is_alive()
        assert run_one() == spare.pid  # the second job ran in it
        newer = manager._spare
    finally:
        manager.close()
    assert manager._spare is None
    assert newer is None or not newer[0].is_alive()


def test_a_stereo_rig_upload_gives_metric_depth_on_the_motorcycle_pair(scene_client):
    """Two cameras whose principal points differ by Middlebury's doffs: intrinsics2 and the motion between
    them; the depth map served is within 2 % of the ground truth."""
    skdata = pytest.importorskip("skimage.data")
    from console.vision.stereo_calib import StereoCalibration
    from tests.vision.motorcycle import CALIB_TXT, DEPTH_RANGE_M, depth_truth

    client, _, _ = scene_client
    left, right, disp = skdata.stereo_motorcycle()
    rig = StereoCalibration.from_middlebury(CALIB_TXT)
    files = {"image1": ("im0.png", png(left[..., ::-1])), "image2": ("im1.png", png(right[..., ::-1]))}
    fields = {
        "intrinsics": json.dumps(rig.intrinsics1.to_json()),
        "intrinsics2": json.dumps(rig.intrinsics2.to_json()),
        "motion": json.dumps(rig.motion.to_json()),
        "depth_range_m": json.dumps(list(DEPTH_RANGE_M)),
    }
    no_motion = {k: v for k, v in fields.items() if k != "motion"}
    bad = client.post("/api/reconstructions", files=files, data=no_motion)
    assert bad.status_code == 422 and "needs the first's intrinsics and the motion" in bad.text
    r = client.post("/api/reconstructions", files=files, data=fields)
    assert r.status_code == 202, r.text
    done = wait_done(client, r.json()["id"])
    assert done["status"] == "done", done["error"]
    depth = np.load(io.BytesIO(client.get(done["depth"]["url"]).content))
    gt = depth_truth(disp)
    both = np.isfinite(depth) & np.isfinite(gt)
    assert np.abs(depth - gt)[both].mean() / gt[both].mean() < 0.02
