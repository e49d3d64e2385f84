"""``/api/recordings`` and its directory: list, download, delete, and no way out of the directory."""

from __future__ import annotations

import shutil

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from console.api.routes import recordings as routes
from console.record import store


class FakeRecorder:
    """The running session's recorder as the routes see it."""

    def __init__(self, rec_id: str):
        self.id = rec_id
        self.active = True
        self.backlog_s = 0.0
        self.dropped_rows = 0
        self.error = None

    def status(self) -> dict:
        counts = {"rows": 1200, "duration_s": 1.2, "size_bytes": 1, "messages": 3, "dropped_rows": 0}
        more = {"skipped_rows": 0, "gaps": 0, "error": None, "started_at": "now", "backlog_s": 0.0,
                "falling_behind": False}  # fmt: skip
        return {"id": self.id, "path": None, "active": True, "recording": True, **counts, **more}


@pytest.fixture
def recdir(tmp_path, session):
    d = tmp_path / "recordings"
    d.mkdir()
    for name in ("session-a.mcap", "session-b.mcap"):
        shutil.copy(session.path, d / name)
    (d / "notes.txt").write_text("not a recording")
    (tmp_path / "secret.mcap").write_text("outside the directory")
    return d


@pytest.fixture
def client(recdir):
    app = FastAPI()
    app.include_router(routes.router, prefix="/api")
    app.state.recordings_dir = recdir
    app.state.recorder = FakeRecorder("session-b.mcap")
    return TestClient(app)


def test_list_shows_recordings_only_with_the_active_one_marked(client):
    body = client.get("/api/recordings").json()
    assert body["count"] == 2 and {r["id"] for r in body["data"]} == {"session-a.mcap", "session-b.mcap"}
    active = {r["id"]: r["active"] for r in body["data"]}
    assert active == {"session-a.mcap": False, "session-b.mcap": True}
    assert all(r["complete"] and r["size_bytes"] > 0 for r in body["data"])
    assert body["recorder"]["id"] == "session-b.mcap" and body["recorder"]["rows"] == 1200


def test_download_is_the_file(client, recdir):
    r = client.get("/api/recordings/session-a.mcap")
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    assert r.content == (recdir / "session-a.mcap").read_bytes()
    assert "session-a.mcap" in r.headers["content-disposition"]


@pytest.mark.parametrize(
    "rec_id",
    [
        "..%2Fsecret.mcap",
        "..",
        "%2E%2E%2Fsecret.mcap",
        ".hidden.mcap",
        "notes.txt",
        "a%00.mcap",
        "..%5Csecret.mcap",
    ],
)
def test_ids_that_are_not_file_names_never_reach_the_disk(client, rec_id):
    r = client.get(f"/api/recordings/{rec_id}")
    assert r.status_code in (404, 422), r.text
    assert b"outside the directory" not in r.content


def test_unknown_recordings_are_404(client):
    assert client.get("/api/recordings/session-zzz.mcap").status_code == 404
    assert client.delete("/api/recordings/session-zzz.mcap").status_code == 404


def test_delete_removes_and_refuses_the_active_recording(client, recdir):
    assert client.delete("/api/recordings/session-a.mcap").status_code == 204
    assert not (recdir / "session-a.mcap").exists()
    r = client.delete("/api/recordings/session-b.mcap")
    assert r.status_code == 409 and "being recorded" in r.json()["detail"]
    assert (recdir / "session-b.mcap").exists()


def test_no_recordings_directory_lists_nothing(tmp_path):
    app = FastAPI()
    app.include_router(routes.router, prefix="/api")
    c = TestClient(app)
    assert c.get("/api/recordings").json() == {"data": [], "count": 0, "recorder": None}
    assert c.get("/api/recordings/session-a.mcap").status_code == 404


def test_store_refuses_paths_and_symlinks_out(recdir, tmp_path):
    for bad in ("../secret.mcap", "/etc/passwd", "a/b.mcap", "..mcap", ""):
        with pytest.raises(store.BadRecordingId):
            store.resolve(recdir, bad)
    (recdir / "link.mcap").symlink_to(tmp_path / "secret.mcap")
    with pytest.raises(store.BadRecordingId, match="does not lie"):
        store.resolve(recdir, "link.mcap")
    with pytest.raises(store.UnknownRecording):
        store.resolve(recdir, "session-c.mcap")
