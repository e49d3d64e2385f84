"""Two pages in a real headless Chromium on one console with a recording: the page that opens it replays it
(a REPLAY banner and the recording's time) while the other keeps the live view and status; Live ends it."""

from __future__ import annotations

import re
import time

import pytest
import viser

from console.ui import ConsoleUI
from tests.e2e.conftest import ARTIFACTS, chromium, open_console
from tests.record.sessions import record_world
from tests.ui.fakes import registry

pytestmark = pytest.mark.browser

#: The live status line's time, "t = 12.3 s" (the banner's "t = 0.00 / 0.30 s" does not match).
LIVE_T = re.compile(r"t = (\d+\.\d) s")
#: The banner's word, in capitals (the tab's own words say "replays").
REPLAY = re.compile("REPLAY")


@pytest.fixture(scope="module")
def console(loop, tmp_path_factory):
    recordings = tmp_path_factory.mktemp("recordings")
    record_world(recordings / "session-1.mcap", ticks=300)  # 0.3 s of the real world, by the real writer
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop, controllers=registry(), recordings_dir=recordings).start()
    yield ui
    ui.stop()
    server.stop()


def _live_t(page) -> float:
    """The live status's loop time as the page shows it."""
    text = page.get_by_text(LIVE_T).first.inner_text(timeout=30_000)
    match = LIVE_T.search(text)
    assert match is not None, text
    return float(match.group(1))


def test_the_page_that_opens_a_recording_replays_it_and_the_other_stays_live(console):
    with chromium() as browser:
        a, b = (open_console(browser, console.server, clients=n) for n in (1, 2))
        a.get_by_role("tab", name="Recordings").click()
        a.get_by_role("button", name="Open", exact=True).click()
        a.get_by_text("REPLAY · session-1.mcap", exact=False).first.wait_for(timeout=60_000)
        a.get_by_text("t = 0.00 / 0.30 s", exact=False).wait_for(timeout=30_000)
        assert console.replay.replaying() == [min(console.server.get_clients())]  # A connected first
        # B: the live status goes on (its t increases) and nothing of the replay shows.
        t0 = _live_t(b)
        time.sleep(1.5)
        assert _live_t(b) > t0
        assert b.get_by_text(REPLAY).count() == 0
        # A keeps the live status too, under its banner.
        assert _live_t(a) > 0.0
        ARTIFACTS.mkdir(exist_ok=True)
        a.screenshot(path=str(ARTIFACTS / "console_replay_per_browser.png"))
        # A goes live: the banner goes.
        a.get_by_role("button", name="Live", exact=True).click()
        a.get_by_text("REPLAY · session-1.mcap", exact=False).first.wait_for(state="detached", timeout=30_000)
        assert console.replay.replaying() == []
        texts = a.get_by_text(REPLAY).all_inner_texts()
        assert texts == [], texts
