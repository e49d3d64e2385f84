"""Fixtures of the API tests: apps over an in-process fake world, and over a real loop process."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# Spawned children (loop process, experiment workers) import the test doubles by module name; spawn
# passes the parent's sys.path on.
HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:
    sys.path.insert(0, HERE)

import api_fake_world  # noqa: E402
from api_fake_world import AUTH, FAKE_RUNNER, TOKEN, VIEWER_URL  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from console.api import ExperimentManager, create_app  # noqa: E402
from console.api.maps import MapManager  # noqa: E402
from console.sim import liveconfig  # noqa: E402


@pytest.fixture
def fake_registry(monkeypatch):
    monkeypatch.setattr(liveconfig, "controller_specs", api_fake_world.fake_specs)
    return api_fake_world.CONTROLLERS


@pytest.fixture
def loop(fake_registry):
    return api_fake_world.InlineLoop()


@pytest.fixture(scope="session")
def experiments():
    """One manager (one worker process) for the whole session: spawning a worker costs ~1 s."""
    manager = ExperimentManager(FAKE_RUNNER, max_pending=4, history=50)
    yield manager
    manager.close()


#: Stands in for the map CLI where a test only exercises the API around it: exits at once, writes nothing.
FAKE_MAP_COMMAND = [sys.executable, "-c", "pass"]


@pytest.fixture
def maps(tmp_path):
    manager = MapManager(tmp_path / "maps", workers=1, command=FAKE_MAP_COMMAND)
    yield manager
    manager.close()


@pytest.fixture
def app(loop, experiments, fake_registry, maps):
    return create_app(
        loop,
        token=TOKEN,
        viewer_url=VIEWER_URL,
        experiments=experiments,
        controllers=fake_registry,
        maps=maps,
    )


@pytest.fixture
def client(app):
    with TestClient(app) as c:
        c.headers.update(AUTH)
        yield c


@pytest.fixture
def anon(app):
    with TestClient(app) as c:
        yield c


@pytest.fixture
def world_loop():
    """The loop client's methods over the real World, in this process (no loop process)."""
    from console.sim.world import World

    return api_fake_world.InlineLoop(World())


@pytest.fixture
def world_client(world_loop):
    """A client with the console's token of an app over :func:`world_loop`."""
    app = create_app(world_loop, token=TOKEN, viewer_url=VIEWER_URL)
    with TestClient(app) as c:
        c.headers.update(AUTH)
        yield c
