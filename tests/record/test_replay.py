"""Replay: a recording as the loop's snapshots, and the browser panel that plays, pauses and scrubs it."""

from __future__ import annotations

import shutil
import time

import numpy as np
import pytest
import viser

from console.kinematics import slave
from console.record import ReplaySource, read_recording
from console.sim.samples import columns
from console.sim.snapshot import MODES, check_snapshot
from console.ui.replay import ReplayPanel


@pytest.fixture(scope="module")
def source(session):
    return ReplaySource(read_recording(session.path), name="session.mcap")


def test_snapshots_have_the_live_shape_at_every_time(source):
    for t in np.linspace(-1.0, source.duration_s + 1.0, 23):
        snap = source.snapshot_at(float(t))
        check_snapshot(snap)
        assert snap["mode"] in MODES


def test_snapshots_carry_the_recorded_values(source, session):
    i = 321
    snap = source.snapshot_at(i * source.dt_s)
    row = session.rows[i]
    assert snap["time_s"] == row[0] and snap["replay"]["sample_index"] == i
    assert snap["slave"]["pose"]["position_m"] == columns(session.rows, "slave_position_m")[i].tolist()
    assert snap["forces"]["environment_n"] == columns(session.rows, "environment_force_n")[i].tolist()
    assert snap["master"]["target"]["position_m"] == columns(session.rows, "target_position_m")[i].tolist()
    assert snap["controller"] == session.controller and snap["delay_ms"]["forward"] == session.delay_ms


def test_rebuilt_joints_pose_the_slave_where_it_was(source, session):
    # The serial joints come from inverse kinematics of the measured pose: forward kinematics must agree.
    for i in (0, 150, 400):
        snap = source.snapshot(i)
        s = snap["slave"]
        joints = slave.SlaveJoints(slave.SerialJoints(*s["serial"]), slave.SlaveActuators(*s["actuators"]))
        T = slave.forward_kinematics(joints)
        assert np.allclose(T[:3, 3], columns(session.rows, "slave_position_m")[i], atol=1e-9)


def test_config_and_events_follow_the_timeline(source, session):
    assert source.snapshot(249)["config"]["tissue"]["stiffness_n_per_m"] == 500.0
    assert source.snapshot(250)["config"]["tissue"]["stiffness_n_per_m"] == 900.0
    first = source.recording.events[0]["sample_index"]
    assert source.snapshot(first - 1)["safety"]["events_total"] == 0
    assert source.snapshot(first)["safety"]["events"][-1]["kind"] == session.events[0]["kind"]
    assert source.snapshot(source.n - 1)["safety"]["events_total"] == len(session.events)


def test_index_and_time_agree(source):
    assert source.index_at(0.0) == 0 and source.index_at(1e9) == source.n - 1 and source.index_at(-5) == 0
    assert source.index_at(source.time_of(123)) == 123
    assert source.index_at(float("nan")) == 0


# the panel ------------------------------------------------------------------------------------------
class LiveLoop:
    """The live loop as the panel sees it: a snapshot and a command queue."""

    def __init__(self, snap: dict):
        self.snap = {**snap, "time_s": 99.0}
        self.calls: list = []

    def snapshot(self) -> dict:
        return self.snap

    def call(self, command, timeout_s: float = 2.0):
        self.calls.append(command)
        return {}

    def send(self, command) -> None:
        self.calls.append(command)


@pytest.fixture
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


@pytest.fixture
def recordings(session, tmp_path):
    d = tmp_path / "recordings"
    d.mkdir()
    shutil.copy(session.path, d / "session-1.mcap")
    return d


@pytest.fixture
def panel(server, recordings, source):
    live = LiveLoop(source.snapshot(0))
    p = ReplayPanel(server, recordings, loop=live, recorder=None)
    return p, live


def test_panel_lists_opens_plays_pauses_scrubs_and_goes_live(panel):
    p, live = panel
    assert p.refresh() == ["session-1.mcap"] and p.choice.value == "session-1.mcap"
    assert p.frame() is None and "showing the live loop" in p.status_markdown()  # nothing open
    p.open("session-1.mcap", wait=True)  # no browser given: the default session, drawn nowhere
    s = p.session()
    assert s is not None and s.source is not None and s.clock is not None and not s.playing
    assert s.clock.duration_s == pytest.approx(s.source.duration_s)
    assert p.frame()["replay"]["sample_index"] == 0
    assert "replay: **session-1.mcap**, paused, 0.00 / " in p.status_markdown()
    p.set_speed(2.0)
    p.play()
    time.sleep(0.1)
    t = s.position_s()
    assert 0.1 < t <= s.source.duration_s  # twice the wall time, give or take the scheduler
    p.pause()
    t = s.position_s()
    time.sleep(0.05)
    assert s.position_s() == t
    p.seek(0.25)
    assert p.frame()["replay"]["sample_index"] == 250
    p.play()
    time.sleep(0.7)  # plays to the end and stops there
    assert not s.playing and s.position_s() == pytest.approx(s.source.duration_s)
    p.close()
    assert p.frame() is None and "showing the live loop" in p.status_markdown()
    assert live.calls == []  # replaying sends the live loop nothing


def test_bad_replay_input_is_refused_and_changes_nothing(panel):
    p, _ = panel
    p.open("session-1.mcap", wait=True)
    s = p.session()
    p.seek(0.3)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="finite"):
            p.seek(bad)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="positive"):
            p.set_speed(bad)
    assert s.position_s() == pytest.approx(0.3) and s.clock.speed == 1.0
    with pytest.raises(ValueError, match="scene root"):
        from console.ui.scene import SceneView

        SceneView(p.server, None, root="replay/")


def test_panel_refuses_what_it_cannot_open_or_delete(panel):
    p, _ = panel
    (p.directory / "broken.mcap").write_bytes(b"nope")
    p.refresh()
    p.open("broken.mcap", wait=True)
    s = p.session()
    assert s.source is None and "not an MCAP file" in s.error and "not an MCAP file" in p.status_markdown()
    assert not p.delete("session-404.mcap")
    assert p.delete("broken.mcap") and p.refresh() == ["session-1.mcap"]


def test_deleting_the_open_recording_sends_its_replay_back_to_live(panel):
    p, _ = panel
    p.open("session-1.mcap", wait=True)
    assert p.delete("session-1.mcap")
    assert p.session().source is None and "was deleted" in p.status_markdown()


def test_a_comparison_says_how_long_it_has_left():
    from console.ui.replay import progress_text

    assert progress_text(0.0, 0.0) == "comparing… 0 %"
    assert progress_text(0.02, 3.0) == "comparing… 2 %"  # too early to tell
    assert progress_text(0.25, 10.0) == "comparing… 25 % (about 30 s left)"
    assert progress_text(0.4, 60.0) == "comparing… 40 % (about 1 min 30 s left)"
    assert progress_text(1.0, 99.0) == "comparing… 100 %"


# replay per browser -----------------------------------------------------------------------------------
@pytest.fixture
def console(server, recordings):
    """A console over the recordings and a fake live loop, with two browsers (raw websockets)."""
    from console.ui import ConsoleUI
    from tests.ui.fakes import InlineLoop, registry
    from tests.ui.wsclient import RawClient

    loop = InlineLoop()
    ui = ConsoleUI(server, loop, controllers=registry(), recordings_dir=recordings)
    with RawClient(server) as a, RawClient(server) as b:
        yield ui, loop, a, b
    ui.stop()


def _received(client, predicate) -> bool:
    return client.wait_for(predicate, timeout_s=5.0)


def _replay_nodes(client) -> set[str]:
    return {m["name"] for m in client.messages() if str(m.get("name", "")).startswith("/replay/")}


def test_a_recording_opened_in_one_browser_replays_there_only(console, monkeypatch):
    from console.ui.replay_session import ReplaySession

    ui, loop, a, b = console
    assert ui.loop is loop  # the publisher always reads the live loop
    replay = ui.replay
    shown: list[str] = []
    set_loading = ReplaySession.set_loading

    def spy(self, text):
        if self.client is a.handle and text:
            shown.append(text)
        set_loading(self, text)

    monkeypatch.setattr(ReplaySession, "set_loading", spy)
    ui.publish(loop.run(10))
    a.clear(), b.clear()
    replay.open("session-1.mcap", wait=True, client=a.handle)
    s = replay.session(a.handle)
    assert s is not None and s.view is not None and replay.replaying() == [a.client_id]
    replay.seek(0.3, client=a.handle)
    assert replay.step(loop.snapshot()) == 1 and s.frames == 1
    time.sleep(0.25)  # the status is rewritten a few times a second
    ui.publish(loop.run(100))  # the live frame goes on for everyone
    live_t = f"t = {loop.snapshot()['time_s']:.1f} s"
    assert _received(a, lambda c: "REPLAY · session-1.mcap" in c.texts() and "t = 0.30 / " in c.texts())
    assert {"/replay/fulcrum", "/replay/master_base", "/replay/marker", "/replay/mode"} <= _replay_nodes(a)
    # The live roots are shadowed by invisible nodes of A's own, so the live machines and gizmo hide in A.
    hidden = {m["name"] for m in a.messages() if m["type"] == "SetSceneNodeVisibilityMessage"
              and m["owner"] == str(a.client_id) and not m["visible"]}  # fmt: skip
    assert {"/fulcrum", "/master_base", "/room/mode"} <= hidden
    # B sees none of it, and both keep the live status.
    assert _received(b, lambda c: live_t in c.texts()) and _received(a, lambda c: live_t in c.texts())
    assert any("% indexed" in t for t in shown)  # the loading progress went to A's Recordings tab...
    assert "REPLAY" not in b.texts() and not _replay_nodes(b) and "indexed" not in b.texts()  # ...not B's
    assert all(m.get("owner") in (None, "") for m in b.messages())
    assert ui.status.markdown.content.startswith("**") and "REPLAY" not in ui.status.markdown.content
    # The banner is above the live status in A's panel.
    assert s.view.folder.order < ui.status.markdown.order
    # A scrub from A's slider moves A's replay only.
    s.view.time.value = 0.25
    assert replay.frame(a.handle)["replay"]["sample_index"] == 250
    # Live: the banner and the drawing go, the live roots show again.
    a.clear()
    replay.close(client=a.handle)
    assert s.view is None and replay.replaying() == []
    gone = {"/fulcrum", "/master_base", "/room/mode", "/replay/fulcrum", "/replay/marker"}
    assert _received(
        a, lambda c: gone <= {m["name"] for m in c.messages() if m["type"] == "RemoveSceneNodeMessage"}
    )
    assert "showing the live loop" in s.status.content
    assert replay.step(loop.snapshot()) == 0


def test_two_browsers_replay_on_their_own_clocks(console):
    ui, loop, a, b = console
    replay = ui.replay
    replay.open("session-1.mcap", wait=True, client=a.handle)
    replay.open("session-1.mcap", wait=True, client=b.handle)
    replay.seek(0.1, client=a.handle)
    replay.seek(0.4, client=b.handle)
    replay.play(client=b.handle)
    assert replay.step(loop.snapshot()) == 2
    assert replay.frame(a.handle)["replay"]["sample_index"] == 100
    assert replay.frame(b.handle)["replay"]["sample_index"] >= 400
    assert replay.session(a.handle).playing is False and replay.session(b.handle).playing is True
    assert replay.frame() is None  # the default session has nothing open


def test_a_browser_that_leaves_ends_its_replay(console):
    ui, loop, a, _ = console
    replay = ui.replay
    replay.open("session-1.mcap", wait=True, client=a.handle)
    a.close()
    deadline = time.monotonic() + 5
    while replay.sessions and time.monotonic() < deadline:
        time.sleep(0.05)
    assert replay.sessions == {} and replay.step(loop.snapshot()) == 0


def test_a_replay_frame_that_fails_ends_that_replay_and_not_the_others(console, monkeypatch):
    ui, loop, a, b = console
    replay = ui.replay
    replay.open("session-1.mcap", wait=True, client=a.handle)
    replay.open("session-1.mcap", wait=True, client=b.handle)
    broken = replay.session(a.handle)
    replay.seek(0.2, client=a.handle)
    monkeypatch.setattr(broken.source, "snapshot_at", lambda t: 1 / 0)
    assert replay.step(loop.snapshot()) == 1  # B drew; A's failure ended A's replay
    assert broken.source is None and "ZeroDivisionError" in broken.error
    assert replay.replaying() == [b.client_id]
    ui.start()  # and the publisher thread runs on with B replaying
    time.sleep(0.3)
    ui.stop()
    assert ui.errors == 0 and ui.frames >= 2


def test_a_browser_compares_its_open_recording(console):
    ui, _, a, b = console
    replay = ui.replay
    replay.start_compare(wait=True, client=a.handle)  # nothing open yet
    assert replay.session(a.handle) is None
    replay.open("session-1.mcap", wait=True, client=a.handle)
    s = replay.session(a.handle)
    replay.controllers.value, replay.delays.value, replay.limit.value = "pd,wave", "0", 0.1
    b.clear()
    replay.start_compare(wait=True, client=a.handle)
    assert s.result is not None and [r["controller"] for r in s.result["runs"]] == ["pd", "wave"]
    assert "| recorded |" in s.compare_text and "| recorded |" in s.table.content and s.plot.visible
    assert _received(a, lambda c: "| recorded |" in c.texts())
    assert "| recorded |" not in b.texts()


def test_a_recording_with_a_partial_config_replays_as_snapshots(tmp_path):
    """An older or partial recording's config lacks fields: the replay fills them from the defaults, what
    was recorded wins, and every snapshot has the snapshot's shape."""
    from console.record import Recorder, ReplaySource, read_recording
    from console.sim.samples import WIDTH

    r = Recorder(path=tmp_path / "p.mcap", config={"controller": "pd", "gains": {}, "delay_ms": {}}).start()
    rows = np.zeros((10, WIDTH))
    rows[:, 0] = np.arange(1, 11) * 1e-3
    r.sink({"rows": rows, "events": [], "config_changes": []})
    r.close()
    snap = ReplaySource(read_recording(tmp_path / "p.mcap")).snapshot_at(0.005)
    check_snapshot(snap)
    config = snap["config"]
    assert config["controller"] == "pd" and config["delay_ms"] == {"forward": 0, "backward": 0}
