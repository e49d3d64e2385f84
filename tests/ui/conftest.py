"""Fixtures for the console's UI tests: a viser server on a free port and a console over a fake loop.

``InlineLoop`` steps a :class:`~tests.ui.fakes.FakeWorld` in this process when told to, so a test decides
exactly which snapshot the publisher sees; ``publish`` plays one publisher frame.
"""

import pytest
import viser

from console.ui import ConsoleUI
from tests.ui.fakes import InlineLoop, registry


@pytest.fixture
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


@pytest.fixture
def loop():
    return InlineLoop()


@pytest.fixture
def ui(server, loop):
    console = ConsoleUI(server, loop, controllers=registry())
    yield console
    console.stop()


def publish(ui, loop, ticks: int = 10) -> dict:
    """Run the loop ``ticks`` steps, then draw one frame of its snapshot."""
    snap = loop.run(ticks)
    ui.publish(snap)
    return snap
