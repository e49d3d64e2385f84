"""The Reconstruction tab in a real headless Chromium over the real loop: a synthetic take of the tissue
runs to the end, its surface is listed, lands on the tissue and is framed; it becomes the tissue; the
default tissue comes back."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from console.api.reconstruction_desk import ReconstructionDesk
from console.api.reconstructions import ReconstructionManager
from console.sim.client import LoopClient
from console.sim.world import default_surface
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI, layout
from tests.e2e.conftest import ARTIFACTS, chromium, open_console

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def world_loop():
    with LoopClient() as client:
        yield client


@pytest.fixture(scope="module")
def console(world_loop):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, world_loop, controllers=CONTROLLERS)
    manager = ReconstructionManager(world_loop, on_surface=ui.show_reconstruction)
    ui.add_reconstructions(ReconstructionDesk(manager)).start()
    yield ui, manager
    ui.stop()
    manager.close()
    server.stop()


def test_the_reconstruction_tab_takes_a_surface_of_the_tissue_uses_it_and_restores_the_default(
    console, world_loop
):
    ui, manager = console
    default = world_loop.snapshot()["tissue"]
    with chromium() as browser:
        page = open_console(browser, ui.server)
        page.get_by_text("Reconstruction", exact=True).click()
        page.get_by_role("button", name="Take a synthetic pair").click()
        page.get_by_text(" done in ", exact=False).wait_for(timeout=120_000)
        (job,) = manager.list()
        assert job["status"] == "done" and job["scene"]["shown"], job
        bar = page.locator("[role=progressbar]").first
        assert float(bar.get_attribute("aria-valuenow") or 0) == 100.0
        # Listed: the Surface dropdown shows it.
        listed = (
            "id => [...document.querySelectorAll('input')].some(i => i.value.startsWith(id + ' · synthetic'))"
        )
        page.wait_for_function(listed, arg=job["id"], timeout=30_000)

        # The surface lands on the tissue (fulcrum frame), and every browser's camera looks at it.
        vertices = np.asarray(manager.surface(job["id"])[0], float)
        d_m = np.abs(default_surface().signed_distance(vertices).distance_m)
        assert np.median(d_m) < 0.5e-3 and np.mean(d_m < 2e-3) > 0.99, np.percentile(d_m, [50, 99])
        T = layout.T_WORLD_FULCRUM
        centre_world = np.median(vertices, axis=0) @ T[:3, :3].T + T[:3, 3]
        (client,) = ui.server.get_clients().values()
        assert np.linalg.norm(np.asarray(client.camera.look_at) - centre_world) < 0.01
        assert np.linalg.norm(np.asarray(client.camera.position) - centre_world) < 0.5

        page.get_by_role("button", name="Use as tissue").click()
        page.get_by_text("The tissue is now", exact=False).wait_for(timeout=30_000)
        snap = world_loop.wait_snapshot(lambda s: s["tissue"].get("kind") == "mesh")
        assert snap["tissue"]["name"] == f"reconstruction {job['id']}"
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "console_reconstruction.png"))

        page.get_by_role("button", name="Restore default tissue").click()
        page.get_by_text("tissue again", exact=False).wait_for(timeout=30_000)
        back = world_loop.wait_snapshot(lambda s: s["tissue"].get("kind") == "bump")["tissue"]
        assert {k: v for k, v in back.items() if k != "revision"} == {
            k: v for k, v in default.items() if k != "revision"
        }
