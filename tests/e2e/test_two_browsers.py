"""Two pages in a real headless Chromium: one drives the master at a time, the other is told who drives and
its drag moves nothing; every page lists the browsers connected."""

from __future__ import annotations

import time

import pytest

from console.sim.commands import PatchConfig, Reset
from console.ui.page import gizmo_up_arrow_px, pull, scene_canvas_box
from tests.e2e.conftest import ARTIFACTS, chromium, open_console, wait_until
from tests.ui.fakes import MASTER_HOME_M

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def pages(console):
    with chromium() as browser:
        yield [open_console(browser, console.server, clients=n) for n in (1, 2)]


def _grab_point(console, page) -> tuple[float, float]:
    """Page pixels of the gizmo's vertical arrow near its tip (both pages share the default camera)."""
    camera = next(iter(console.server.get_clients().values())).camera
    return gizmo_up_arrow_px(camera, console.gizmo.controls.position, scene_canvas_box(page))


def test_one_browser_drives_and_the_other_is_told(pages, console, loop):
    a, b = pages
    loop.call(Reset())
    loop.call(PatchConfig({"delay_ms": {"forward": 0}}))
    time.sleep(1.5)  # the gizmo settles at home in both pages
    for page in pages:
        page.get_by_text("driving the master", exact=False).wait_for(timeout=30_000)
    home_z = loop.snapshot()["master"]["target"]["position_m"][2]
    # A grabs the arrow and pulls up, holding on. A software-rendered page may draw the gizmo a few frames
    # late, so a grab that lands beside it is made again, as a hand would.
    for attempt in range(3):
        pull(a, *_grab_point(console, a), -3, 7, release=False)
        try:
            loop.wait_snapshot(lambda s: s["master"]["target"]["position_m"][2] > home_z + 0.005, 5.0)
            break
        except TimeoutError:
            a.mouse.up()
            if attempt == 2:
                raise
            time.sleep(1.0)
    driver = console.gizmo.driver
    assert driver is not None
    # B grabs the same arrow while A holds it and pulls down: nothing of it reaches the loop.
    refused = console.gizmo.refused
    pull(b, *_grab_point(console, b), 4, 9)
    b.get_by_text("Another browser drives", exact=False).wait_for(timeout=15_000)
    assert console.gizmo.refused > refused and console.gizmo.driver == driver
    time.sleep(0.5)
    assert loop.snapshot()["master"]["target"]["position_m"][2] > home_z + 0.005  # still where A put it
    for page in pages:
        page.get_by_text(f"driving the master: #{driver}", exact=False).wait_for(timeout=15_000)
    ARTIFACTS.mkdir(exist_ok=True)
    b.screenshot(path=str(ARTIFACTS / "console_two_browsers.png"))
    a.mouse.up()
    # A let go: B's next grab makes B the driver, and A is told. On a loaded host B's page may draw the
    # gizmo where A left it a few frames late, so a grab that lands beside it is made again, as a hand would.
    for attempt in range(3):
        time.sleep(1.5)
        pull(b, *_grab_point(console, b), 4, 9, release=False)
        if wait_until(lambda: console.gizmo.driver not in (None, driver), 3.0, period_s=0.05):
            break
        b.mouse.up()
        assert attempt < 2, f"B never took the gizmo: driver #{driver}, {console.gizmo.refused} refused"
    a.get_by_text("drives now", exact=False).wait_for(timeout=15_000)
    b.mouse.up()
    assert console.gizmo.driver not in (None, driver)
    snap = loop.wait_snapshot(
        lambda s: s["master"]["target"]["position_m"][2] < home_z - 0.002, timeout_s=10.0
    )
    assert snap["master"]["target"]["position_m"][2] < MASTER_HOME_M[2]
