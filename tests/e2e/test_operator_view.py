"""The operator's view in a real headless Chromium over the real loop: the browser that chooses it looks
through the robot-held scope, one video delay late; the other keeps the lab view."""

from __future__ import annotations

import time

import numpy as np
import pytest
import viser

from console.sim.client import LoopClient
from console.sim.commands import PatchConfig
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI
from console.ui.operator_view import scope_camera
from tests.e2e.conftest import ARTIFACTS, chromium, open_console

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console():
    with LoopClient() as loop:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        ui = ConsoleUI(server, loop, controllers=CONTROLLERS).start()
        yield ui, loop
        ui.stop()
        server.stop()


def _camera_of(server, page_index: int):
    return list(server.get_clients().values())[page_index].camera


def test_one_browser_looks_through_the_scope_a_video_delay_late(console):
    ui, loop = console
    loop.call(PatchConfig({"delay_ms": {"forward": 100, "backward": 100}}))
    with chromium() as browser:
        a = open_console(browser, ui.server)
        open_console(browser, ui.server, clients=2)  # B watches in the lab view
        lab = np.asarray(_camera_of(ui.server, 1).position).copy()
        a.get_by_text("Operator's", exact=True).click()
        scope, *_ = scope_camera(loop.snapshot())
        deadline = time.monotonic() + 30
        while np.linalg.norm(np.asarray(_camera_of(ui.server, 0).position) - scope) > 1e-3:
            assert time.monotonic() < deadline, "the operator's camera never reached the scope"
            time.sleep(0.2)
        view = next(iter(ui.operator.views.values()))
        age_s = loop.snapshot()["time_s"] - view.shown_time_s
        assert 0.1 - 0.005 < age_s < 0.1 + 0.5  # a video delay old (plus the time to read it here)
        assert np.allclose(_camera_of(ui.server, 1).position, lab)  # B keeps its lab view
        # A sees through the scope's circle (its mask on its camera); the lab sees the ghost of A's picture.
        assert view.mask.visible and np.allclose(view.mask.position, scope, atol=1e-3)
        assert ui.ghost.frame.visible and ui.ghost.shown_time_s < loop.snapshot()["time_s"] - 0.09
        ARTIFACTS.mkdir(exist_ok=True)
        a.screenshot(path=str(ARTIFACTS / "console_operator_view.png"))
        a.get_by_text("Lab", exact=True).click()
        deadline = time.monotonic() + 15
        while ui.operator.views:
            assert time.monotonic() < deadline
            time.sleep(0.1)
