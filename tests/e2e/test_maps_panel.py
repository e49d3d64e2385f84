"""The Maps tab in a real headless Chromium: a finished map's status and picture, a new map appearing."""

from __future__ import annotations

import json
import time

import pytest
import viser

from console.cli import main
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI
from tests.e2e.conftest import ARTIFACTS

pytestmark = pytest.mark.browser

MAP_ID = "0123456789ab"


@pytest.fixture(scope="module")
def maps_dir(tmp_path_factory):
    """A maps directory with one finished map, as ``POST /api/maps`` leaves it."""
    root = tmp_path_factory.mktemp("maps")
    folder = root / MAP_ID
    folder.mkdir()
    grid = {"controllers": ["kff", "wave"], "delay_ms": [0.0, 5.0, 10.0],
            "stiffness_n_per_m": [500.0, 2000.0], "gains": {}, "duration_s": 1.0}  # fmt: skip
    (folder / "grid.json").write_text(json.dumps(grid))
    files = ["--out", str(folder / "map.zarr"), "--plot", str(folder / "plots"),
             "--summary", str(folder / "summary.json")]  # fmt: skip
    code = main(["map", "--grid", str(folder / "grid.json"), "--workers", "0", *files, "--json"])
    assert code == 0
    return root


@pytest.fixture(scope="module")
def console(loop, maps_dir):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS).add_maps(maps_dir).start()
    yield ui
    ui.stop()
    server.stop()


def test_the_maps_tab_shows_a_finished_map_and_finds_a_new_one(page, console, maps_dir):
    page.get_by_text("Maps", exact=True).click()
    page.get_by_text("12 of 12 cells", exact=False).wait_for(timeout=30_000)
    assert page.get_by_text("done", exact=True).count() >= 1
    image = page.locator("img").last
    image.wait_for(state="visible", timeout=30_000)
    box = image.bounding_box()
    assert box is not None and box["width"] > 100 and box["height"] > 50
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "console_maps.png"))
    # A map submitted meanwhile (its folder appears) is listed without a click, with its progress.
    new = maps_dir / "fedcba987654"
    new.mkdir()
    grid = {"controllers": ["pd"], "delay_ms": [0.0], "stiffness_n_per_m": [500.0], "gains": {}}
    (new / "grid.json").write_text(json.dumps(grid))
    (new / "state.json").write_text(json.dumps({"status": "running"}))
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any(
        o.startswith("fedcba987654") for o in console.maps.choice.options
    ):
        time.sleep(0.2)
    assert any(o.startswith("fedcba987654") for o in console.maps.choice.options)
