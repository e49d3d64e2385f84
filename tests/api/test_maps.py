"""``/api/maps``: a map run by the real CLI in its own process group, its progress, pictures and data; bad
grids refused with the field named and nothing created."""

from __future__ import annotations

import io
import os
import time
import zipfile

import pytest
from api_fake_world import AUTH, TOKEN, VIEWER_URL
from fastapi.testclient import TestClient

from console.api import create_app
from console.api.maps import MapManager

GRID = {"controllers": ["kff", "wave"], "delay_ms": "0:10:5", "stiffness_n_per_m": [500.0, 2000.0],
        "duration_s": 1.0}  # fmt: skip


def _wait(client, map_id: str, until: set[str], timeout_s: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/api/maps/{map_id}").json()
        if job["status"] in until:
            return job
        time.sleep(0.2)
    raise AssertionError(f"map {map_id} still {job['status']} after {timeout_s} s: {job}")


@pytest.fixture
def real(loop, experiments, fake_registry, tmp_path):
    """An app whose maps are run by ``python -m console map`` on one local worker."""
    manager = MapManager(tmp_path / "maps", workers=1)
    app = create_app(loop, token=TOKEN, viewer_url=VIEWER_URL, experiments=experiments,
                     controllers=fake_registry, maps=manager)  # fmt: skip
    with TestClient(app) as c:
        c.headers.update(AUTH)
        yield c, manager
    manager.close()


@pytest.mark.slow
def test_a_map_runs_to_done_with_progress_pictures_and_its_dataset(real):
    client, manager = real
    r = client.post("/api/maps", json=GRID)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["Location"] == f"/api/maps/{job['id']}"
    assert job["cells_total"] == 2 * 3 * 2 and job["grid"]["delay_ms"] == [0.0, 5.0, 10.0]
    assert client.get(f"/api/maps/{job['id']}/plot.png").status_code in (409, 200)
    done = _wait(client, job["id"], {"done", "failed"})
    assert done["status"] == "done", done
    assert done["progress"] == 1.0 and done["cells_done"] == 12
    assert done["summary"]["cells"] == 12 and "disagreements" in done["summary"]
    png = client.get(done["plot_url"])
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    zwidth = client.get(done["plot_url"], params={"metric": "zwidth"})
    assert zwidth.status_code == 200 and zwidth.content != png.content
    data = client.get(done["data_url"])
    assert data.status_code == 200 and data.headers["content-type"] == "application/zip"
    names = zipfile.ZipFile(io.BytesIO(data.content)).namelist()
    assert "map.zarr/.zgroup" in names and any(n.startswith("map.zarr/stable/") for n in names)
    listed = client.get("/api/maps").json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == job["id"]
    # A server started again over the same directory still lists it, done.
    again = MapManager(manager.directory)
    assert again.get(job["id"])["status"] == "done"


@pytest.mark.slow
def test_a_running_map_is_stopped_with_its_process_group(real):
    client, manager = real
    big = {**GRID, "delay_ms": "0:100:1", "stiffness_n_per_m": "100:10000:log30", "duration_s": 4.0}
    job = client.post("/api/maps", json=big).json()
    _wait(client, job["id"], {"running"})
    time.sleep(1.0)
    group = manager.process_group(job["id"])
    assert group is not None
    os.killpg(group, 0)  # there, with its cluster
    r = client.delete(f"/api/maps/{job['id']}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        raise AssertionError("the map's process group outlived its cancellation")
    stopped = client.get(f"/api/maps/{job['id']}").json()
    assert stopped["status"] == "cancelled" and stopped["cells_done"] < stopped["cells_total"]


@pytest.mark.parametrize(
    ("change", "loc", "match"),
    [
        ({"controllers": ["nope"]}, "controllers", "unknown 'nope'"),
        ({"delay_ms": "10:0:5"}, "delay_ms", "reversed"),
        ({"delay_ms": "0:3000:100"}, "delay_ms", "within"),
        ({"stiffness_n_per_m": []}, "stiffness_n_per_m", ""),
        ({"gains": {"bogus": [1.0]}}, "gains", "no controller of the map has a gain 'bogus'"),
        ({"gains": {"kf": "0:20:5"}}, "gains", "outside the allowed range"),
        ({"delay_ms": "0:2000:1", "stiffness_n_per_m": "1:1e4:log300"}, "", "more than 500,000"),
        ({"duration_s": 0.1}, "duration_s", ""),
        ({"delay_ms": [float("nan")]}, "delay_ms", ""),
        ({"delay_ms": "1:inf:1"}, "delay_ms", "finite"),
        ({"delay_ms": "0:1:1e-300"}, "delay_ms", "more than"),
        ({"stiffness_n_per_m": "1:2:log100000000000"}, "stiffness_n_per_m", "more than"),
    ],
)
def test_a_bad_grid_is_422_naming_the_field_and_creates_nothing(client, maps, change, loc, match):
    body = {**GRID, **change}
    r = client.post("/api/maps", content=_json(body), headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(loc in ".".join(map(str, d["loc"])) for d in detail), detail
    assert any(match in d["msg"] for d in detail), detail
    assert client.get("/api/maps").json()["count"] == 0
    assert not maps.directory.exists() or not os.listdir(maps.directory)


def _json(body: dict) -> str:
    import json

    return json.dumps(body, allow_nan=True)


def test_the_grid_of_a_map_that_did_not_finish_resumes_it(client, maps):
    """The stand-in CLI exits without a summary: the map failed; its grid again resumes it, same id."""
    first = client.post("/api/maps", json=GRID).json()
    _wait(client, first["id"], {"failed"}, timeout_s=30)
    again = client.post("/api/maps", json=GRID)
    assert again.status_code == 202
    assert again.json()["id"] == first["id"] and again.json()["resumed"] is True
    other = client.post("/api/maps", json={**GRID, "stiffness_n_per_m": [700.0]}).json()
    assert other["id"] != first["id"] and other["resumed"] is False


def test_an_id_reaches_only_its_own_folder(maps, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "grid.json").write_text("{}")
    assert maps.folder("../outside") is None and maps.folder("outside") is None
    assert maps.folder("0123456789ab") is None


def test_unknown_maps_and_plots_are_404_and_422(client):
    assert client.get("/api/maps/0123456789ab").status_code == 404
    assert client.get("/api/maps/0123456789ab/plot.png").status_code == 404
    assert client.get("/api/maps/0123456789ab/data").status_code == 404
    assert client.delete("/api/maps/0123456789ab").status_code == 404
    assert client.get("/api/maps/0123456789ab/plot.png", params={"metric": "nope"}).status_code == 422
