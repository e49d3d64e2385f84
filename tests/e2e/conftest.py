"""A console over a simulated loop, opened in Debian's headless Chromium through Playwright.

Software WebGL renders a few frames a second here: tests wait real time for the scene, keep the viewport
small and never wait for more frames than they need.
"""

import contextlib
import time
from pathlib import Path

import pytest
import viser

from console.sim.client import LoopClient
from console.ui import ConsoleUI
from console.ui.page import CHROMIUM_ARGS, chromium_path, open_page
from tests.ui.fakes import registry

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"


@pytest.fixture(scope="module")
def loop():
    with LoopClient(factory="tests.ui.fakes:FakeWorld") as client:
        yield client


@pytest.fixture(scope="module")
def console(loop):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop, controllers=registry()).start()
    yield ui
    ui.stop()
    server.stop()


@contextlib.contextmanager
def chromium():
    """Debian's Chromium under Playwright, closed after the block (the test is skipped without it)."""
    path = chromium_path()
    if path is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


#: Software WebGL draws a quarter of the pixels at half the device pixel ratio, 2.6x the frames a second
#: (docs/performance.md): input events and screenshots, which wait for a frame, come that much sooner. Page
#: coordinates are CSS pixels either way.
PAGE_QUERY = "?fixedDpr=0.5"


def wait_until(predicate, timeout_s: float, period_s: float = 0.1) -> bool:
    """Poll ``predicate()`` every ``period_s`` until it holds (True) or ``timeout_s`` has passed (False)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(period_s)
    return True


def open_console(browser, server: viser.ViserServer, clients: int = 1):
    """A new page (a context of its own) on the console's viewer, once its panel is there and the server
    counts ``clients`` browsers; the software-WebGL toast dismissed."""
    page = open_page(browser, server.get_port(), PAGE_QUERY, timeout_ms=90_000)
    deadline = time.monotonic() + 60
    while len(server.get_clients()) < clients and time.monotonic() < deadline:
        time.sleep(0.1)
    return page


@pytest.fixture(scope="module")
def page(console):
    with chromium() as browser:
        yield open_console(browser, console.server)
