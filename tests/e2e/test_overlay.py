"""A registration's overlay in a real headless Chromium: after a synthetic scene is registered, its tumour is
drawn (translucent) where the registration put it, the residual is in the Reconstruction tab, and the
checkbox hides it again."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
import viser

from console.api.reconstruction_desk import ReconstructionDesk
from console.api.reconstructions import ReconstructionManager
from console.api.registrations import RegistrationManager
from console.ui import ConsoleUI, layout
from console.ui.page import scene_canvas_box, to_pixels
from tests.e2e.conftest import ARTIFACTS, chromium, open_console
from tests.ui.fakes import registry

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def overlay_console(loop):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop, controllers=registry())
    reconstructions = ReconstructionManager(loop, on_surface=ui.show_reconstruction)
    ui.add_reconstructions(ReconstructionDesk(reconstructions)).start()
    registrations = RegistrationManager(on_overlay=ui.show_overlay)
    yield ui, registrations
    registrations.close()
    ui.stop()
    reconstructions.close()
    server.stop()


def _pixels(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB"), dtype=float)


def _patch(image: np.ndarray, xy: tuple[float, float], half: int = 6) -> np.ndarray:
    x, y = round(xy[0]), round(xy[1])
    return image[y - half : y + half + 1, x - half : x + half + 1].reshape(-1, 3)


def _wait_frames(seconds: float = 2.5) -> None:
    time.sleep(seconds)  # software WebGL draws a few frames a second


def test_the_overlay_appears_where_the_registration_put_the_tumour_and_hides(overlay_console):
    ui, registrations = overlay_console
    with chromium() as browser:
        page = open_console(browser, ui.server)
        page.get_by_text("Reconstruction", exact=True).click()
        page.get_by_text("No overlay", exact=False).wait_for(timeout=30_000)
        scene = {"seed": 0, "placement": "tissue"}
        job = registrations.submit({"scene": scene, "init": "global", "nonrigid": False}, {})
        page.get_by_text(f"registration {job['id']}: inlier RMSE", exact=False).wait_for(timeout=120_000)
        done = registrations.get(job["id"])
        assert done is not None and done["status"] == "done" and done["succeeded"], done
        (client,) = ui.server.get_clients().values()
        # Look at the tumour, from where the camera is, so that it is in the middle of the picture.
        layer = ui.overlay
        assert layer is not None
        T = layout.T_WORLD_FULCRUM
        tumour_world = T[:3, :3] @ layer.centroids["tumour"] + T[:3, 3]
        with client.atomic():
            client.camera.position = tuple(tumour_world + np.array([0.25, -0.25, 0.3]))
            client.camera.look_at = tuple(tumour_world)
        _wait_frames()
        box = scene_canvas_box(page)
        xy = to_pixels(client.camera, tumour_world, box)
        assert box["x"] < xy[0] < box["x"] + box["width"] and box["y"] < xy[1] < box["y"] + box["height"]
        shown = _pixels(page)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "console_overlay.png"))

        page.get_by_text("Show the overlay", exact=True).click()
        deadline = time.monotonic() + 30
        # The browser's click reached the server, and its callback hid the layer (two steps: wait for both).
        while (layer.shown.value or layer.visible) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not layer.shown.value and not layer.visible
        _wait_frames()
        hidden = _pixels(page)
        # The tumour is drawn red (255, 80, 60), through the tissue made translucent: redder there with the
        # overlay than without it, and redder than beside it (a tumour's diameter to the side).
        red = lambda px: float(np.mean(px[:, 0] - 0.5 * (px[:, 1] + px[:, 2])))  # noqa: E731
        radius_px = abs(to_pixels(client.camera, tumour_world + T[:3, :3] @ [0.01, 0, 0], box)[0] - xy[0])
        beside = (xy[0] + 3 * radius_px, xy[1])
        at, off, without = red(_patch(shown, xy)), red(_patch(shown, beside)), red(_patch(hidden, xy))
        assert at > without + 12 and at > off + 12, (at, off, without)
