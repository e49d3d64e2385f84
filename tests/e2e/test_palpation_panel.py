"""The Palpation tab in a real headless Chromium over the real loop: with a scene set and the tool pressing
over its inclusion, the heat map in the tab changes as the press deepens."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
import viser

from console.sim.client import LoopClient
from console.sim.commands import Enable, SetMasterTarget, SetTissueScene
from console.sim.orientation import R_FULCRUM_MASTER
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI
from tests.e2e.conftest import ARTIFACTS, chromium, open_console, wait_until

pytestmark = pytest.mark.browser

#: The single-inclusion scene's inclusion in the patch frame (x, y, m).
OVER_INCLUSION_M = np.array([0.004, -0.003, 0.0])
DOWN = np.array([0.0, 0.0, -1.0])  # master frame
SLOW_MS = 120_000


def _crop(page, box: dict) -> np.ndarray:
    from PIL import Image

    clip = {k: box[k] for k in ("x", "y", "width", "height")}
    return np.asarray(Image.open(io.BytesIO(page.screenshot(clip=clip))).convert("RGB"), dtype=float)


def _peak(loop) -> float:
    rows = (loop.snapshot().get("tactile") or {}).get("pressure_kpa")
    return float(np.max(rows)) if rows else 0.0


def test_the_heat_map_in_the_tab_changes_while_the_tool_presses():
    with LoopClient() as loop:
        loop.call(SetTissueScene({"scene": "single-inclusion"}))
        snap = loop.snapshot()
        home = np.asarray(snap["master"]["pose"]["position_m"], dtype=float)
        over = home + R_FULCRUM_MASTER.T @ OVER_INCLUSION_M / snap["config"]["scale"]
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        ui = ConsoleUI(server, loop, controllers=CONTROLLERS).start()

        at = [home]

        def press(depth_m: float, least_kpa: float) -> None:
            """The hand there in small steps, then wait for the frames to show the press. A loop starved
            of the CPU (the browser starting) stalls and holds: Enable first."""
            if loop.snapshot()["mode"] == "holding":
                loop.call(Enable())
            goal = over + DOWN * depth_m
            for a in np.linspace(0.0, 1.0, 41)[1:]:
                loop.call(SetMasterTarget(tuple(float(x) for x in at[0] + a * (goal - at[0]))))
                time.sleep(0.025)
            at[0] = goal
            assert wait_until(lambda: _peak(loop) > least_kpa, 30), (_peak(loop), loop.snapshot()["safety"])

        try:
            with chromium() as browser:
                page = open_console(browser, server)
                page.set_default_timeout(SLOW_MS)
                page.get_by_role("tab", name="Palpation").click()
                label = page.get_by_text("Pressure (kPa)", exact=True)
                label.wait_for()
                image = page.locator("xpath=//*[text()='Pressure (kPa)']/following::img[1]")
                press(0.04, 2.0)
                image.scroll_into_view_if_needed()
                time.sleep(1.0)  # a few heat maps reach the page
                box = image.bounding_box()
                assert box is not None and box["width"] > 50 and box["height"] > 50, box
                first = _crop(page, box)
                press(0.055, _peak(loop) + 3.0)
                time.sleep(1.0)
                second = _crop(page, image.bounding_box() or box)
                ARTIFACTS.mkdir(exist_ok=True)
                page.screenshot(path=str(ARTIFACTS / "console_palpation.png"))
                assert first.shape == second.shape
                assert np.abs(first - second).mean() > 2.0, np.abs(first - second).mean()
                assert ui.palpation.frames_drawn > 2
        finally:
            ui.stop()
            server.stop()
