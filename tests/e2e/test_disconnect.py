"""A page whose server went away says its values are stale, in a real headless Chromium."""

from __future__ import annotations

import shutil
import time

import pytest
import viser

from console.ui import ConsoleUI
from console.ui.theme import STALE_TEXT
from tests.e2e.conftest import ARTIFACTS, CHROMIUM_ARGS, VIEWPORT, dismiss_software_webgl_warning
from tests.ui.fakes import registry

pytestmark = pytest.mark.browser


def test_a_dropped_connection_shows_that_the_values_are_stale(loop):
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop, controllers=registry()).start()
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(f"http://127.0.0.1:{server.get_port()}")
            page.get_by_text("Controller", exact=True).wait_for(timeout=90_000)
            dismiss_software_webgl_warning(page)
            banner = page.get_by_text(STALE_TEXT, exact=True)
            time.sleep(1.0)
            assert not banner.is_visible()  # connected: hidden
            ui.stop()
            server.stop()
            banner.wait_for(state="visible", timeout=30_000)
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "console_disconnected.png"))
            browser.close()
    finally:
        ui.stop()
        server.stop()
