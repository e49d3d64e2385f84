"""The console wires the replay panel: a Recordings tab whose replays belong to the browser that opens them;
the publisher always reads the live loop."""

from console.ui import ConsoleUI
from console.ui.replay_session import REPLAY_ROOT
from tests.ui.fakes import InlineLoop, registry


def test_console_with_a_recordings_dir_has_the_replay_panel(server, tmp_path):
    loop = InlineLoop()
    ui = ConsoleUI(server, loop, controllers=registry(), recordings_dir=tmp_path)
    try:
        assert ui.replay is not None
        assert ui.replay.directory == tmp_path
        # No stand-in takes the loop's place: the shared scene and readouts draw the live loop, and
        # commands go to it, whatever a browser replays.
        assert ui.loop is loop
        assert ui.loop.snapshot()["time_s"] == loop.snapshot()["time_s"]
        # A browser's REPLAY banner goes above the live status, which stays.
        assert ui.replay.banner_order is not None and ui.replay.banner_order < ui.status.markdown.order
        assert ui.replay.sessions == {} and ui.replay.step(loop.snapshot()) == 0
    finally:
        ui.stop()


def test_the_replay_drawing_has_its_own_root_and_no_room(server, tmp_path):
    from console.ui.scene import SceneView

    live = SceneView(server, None)
    replay = SceneView(server, None, root=REPLAY_ROOT, room=False)
    assert (live.fulcrum, live.master_base) == ("/fulcrum", "/master_base")
    assert (replay.fulcrum, replay.master_base) == ("/replay/fulcrum", "/replay/master_base")
    replay.remove()


def test_console_without_recordings_has_no_replay_panel(server):
    ui = ConsoleUI(server, InlineLoop(), controllers=registry())
    try:
        assert ui.replay is None
    finally:
        ui.stop()
