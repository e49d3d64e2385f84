"""The Supervisory tab in a real headless Chromium over the real loop: three clicks on the tissue pick
waypoints, Run starts the plan and its progress shows in the tab, Abort aborts it.

Widgets are clicked with the mouse at their boxes, and a click whose effect does not arrive is tried once
more: the status lines above the panel change height while the loop runs, so on a busy machine a box read
one slow frame earlier may have moved. The scene gets mouse clicks at the points' projections.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable

import numpy as np
import pytest
import viser

from console.sim.client import LoopClient
from console.sim.commands import Enable, PatchConfig
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI, layout
from console.ui.page import scene_canvas_box, to_pixels
from tests.e2e.conftest import chromium, open_console, wait_until

pytestmark = pytest.mark.browser

#: Points on the default tissue (a bump whose top is 112 mm below the fulcrum), fulcrum frame (m).
ON_TISSUE = ([0.0, 0.0, 0.112], [0.006, 0.0, 0.1118], [0.006, 0.006, 0.1115])
#: Software WebGL on a shared machine: a page may take this long to answer anything (ms).
SLOW_MS = 120_000


def _click(page, locator, arrived: Callable[[], bool]) -> bool:
    """Click the middle of ``locator``'s box (scrolled into the panel's view) until ``arrived()`` (twice at
    most); whether it did."""
    for _ in range(2):
        locator.scroll_into_view_if_needed(timeout=SLOW_MS)
        box = locator.bounding_box(timeout=SLOW_MS)
        assert box is not None, locator
        page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        if wait_until(arrived, 30):
            return True
    return False


def _plan_state(loop) -> str | None:
    return (loop.snapshot().get("plan") or {}).get("state")


def test_clicks_pick_waypoints_run_shows_progress_and_abort_stops_the_plan():
    with LoopClient() as loop:
        loop.call(PatchConfig({"mode": "supervisory"}))
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        ui = ConsoleUI(server, loop, controllers=CONTROLLERS).start()
        sup = ui.supervisory
        try:
            with chromium() as browser:
                page = open_console(browser, server)
                page.set_default_timeout(SLOW_MS)
                pick = page.locator("label", has_text="Pick waypoints")
                tab = page.get_by_role("tab", name="Supervisory")
                assert _click(page, tab, lambda: pick.count() > 0), "the Supervisory tab never opened"
                assert _click(page, pick, lambda: sup._click is not None), "Pick waypoints never ticked"
                (client,) = server.get_clients().values()
                T = layout.T_WORLD_FULCRUM
                world = [T[:3, :3] @ np.asarray(p) + T[:3, 3] for p in ON_TISSUE]
                with client.atomic():  # from above the tissue, the points in the middle of the picture
                    client.camera.position = tuple(world[0] + np.array([0.05, -0.05, 0.12]))
                    client.camera.look_at = tuple(world[0])
                wait_until(lambda: np.allclose(client.camera.look_at, world[0], atol=1e-4), 30)
                time.sleep(1.0)  # the browser draws with its new camera
                box = scene_canvas_box(page)
                for i, p in enumerate(world):
                    page.mouse.click(*to_pixels(client.camera, p, box))
                    assert wait_until(lambda i=i: len(sup.points) > i, 60), f"click {i} picked no waypoint"
                picked = np.asarray(sup.points)
                assert np.all(np.linalg.norm(picked - np.asarray(ON_TISSUE), axis=1) < 3e-3), picked

                # A loop that stood still (a busy machine) holds the robot until an Enable, and a plan is
                # refused while it holds.
                sup.settings["hold_s"].value = 8.0  # long enough to abort in, on a slow page
                run = page.get_by_role("button", name="Run", exact=True)
                for _attempt in range(3):  # the plan is refused while the robot holds: Enable, Run again
                    loop.call(Enable())
                    sup.refusal = None
                    _click(page, run, lambda: _plan_state(loop) is not None or sup.refusal is not None)
                    if _plan_state(loop) is not None:
                        break
                ran = _plan_state(loop) is not None
                assert ran, (sup.refusal, ui.bindings.last_error, loop.snapshot()["mode"])
                # The tab's progress line (case-sensitive: not the event log's "plan 1: abort requested").
                progress = page.get_by_text(re.compile(r"Plan 1: ")).first
                assert wait_until(lambda: "running" in progress.inner_text(), 120), progress.inner_text()
                page.get_by_text("0 reached", exact=False).wait_for()  # the progress moves on
                abort = page.get_by_role("button", name="Abort", exact=True)
                assert _click(page, abort, lambda: _plan_state(loop) == "aborted"), _plan_state(loop)
                assert wait_until(lambda: "aborted" in progress.inner_text(), 120), progress.inner_text()
        finally:
            ui.stop()
            server.stop()
