"""A page whose server went away says its values are stale, in a real headless Chromium."""

from __future__ import annotations

import time

import pytest
import viser

from console.ui import ConsoleUI
from console.ui.theme import STALE_TEXT
from tests.e2e.conftest import ARTIFACTS, chromium, open_console
from tests.ui.fakes import registry

pytestmark = pytest.mark.browser


def test_a_dropped_connection_shows_that_the_values_are_stale(loop):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop, controllers=registry()).start()
    try:
        with chromium() as browser:
            page = open_console(browser, server)
            banner = page.get_by_text(STALE_TEXT, exact=True)
            time.sleep(1.0)
            assert not banner.is_visible()  # connected: hidden
            ui.stop()
            server.stop()
            banner.wait_for(state="visible", timeout=30_000)
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "console_disconnected.png"))
    finally:
        ui.stop()
        server.stop()
