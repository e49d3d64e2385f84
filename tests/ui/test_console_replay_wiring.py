"""The console wires the replay panel: a Recordings tab, and the scene reads replay frames when open."""

from console.ui import ConsoleUI
from tests.ui.fakes import InlineLoop, registry


def test_console_with_a_recordings_dir_has_the_replay_panel(server, tmp_path):
    loop = InlineLoop()
    ui = ConsoleUI(server, loop, controllers=registry(), recordings_dir=tmp_path)
    try:
        assert ui.replay is not None
        assert ui.replay.directory == tmp_path
        # Commands still reach the live loop through the replay wrapper; snapshots come from it as well.
        assert ui.loop.snapshot()["time_s"] == loop.snapshot()["time_s"]
    finally:
        ui.stop()


def test_console_without_recordings_has_no_replay_panel(server):
    ui = ConsoleUI(server, InlineLoop(), controllers=registry())
    try:
        assert ui.replay is None
    finally:
        ui.stop()
