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
def panel(server, session, source, tmp_path):
    d = tmp_path / "recordings"
    d.mkdir()
    shutil.copy(session.path, d / "session-1.mcap")
    live = LiveLoop(source.snapshot(0))
    p = ReplayPanel(server, d, loop=live, recorder=None)
    return p, live


def test_panel_lists_opens_plays_pauses_scrubs_and_goes_live(panel):
    p, live = panel
    loop = p.wrap(live)
    assert p.refresh() == ["session-1.mcap"] and p.choice.value == "session-1.mcap"
    assert loop.snapshot()["time_s"] == 99.0  # nothing open: the live loop
    p.open("session-1.mcap", wait=True)
    assert (
        p.source is not None and not p.playing and p.time.max == pytest.approx(p.source.duration_s, abs=0.01)
    )
    assert loop.snapshot()["replay"]["sample_index"] == 0
    p.set_speed(2.0)
    p.play()
    time.sleep(0.1)
    t = p.position_s()
    assert 0.1 < t <= p.source.duration_s  # twice the wall time, give or take the scheduler
    p.pause()
    t = p.position_s()
    time.sleep(0.05)
    assert p.position_s() == t
    p.time.value = 0.25  # a scrub from the browser
    assert loop.snapshot()["replay"]["sample_index"] == 250
    p.play()
    time.sleep(0.7)  # plays to the end and stops there
    assert not p.playing and p.position_s() == pytest.approx(p.source.duration_s)
    p.close()
    assert loop.snapshot()["time_s"] == 99.0
    loop.send("cmd")
    assert live.calls == ["cmd"]  # commands always reach the live loop


def test_panel_refuses_what_it_cannot_open_or_delete(panel):
    p, _ = panel
    (p.directory / "broken.mcap").write_bytes(b"nope")
    p.refresh()
    p.open("broken.mcap", wait=True)
    assert p.source is None and "not an MCAP file" in p.error
    assert not p.delete("session-404.mcap")
    assert p.delete("broken.mcap") and p.refresh() == ["session-1.mcap"]


def test_panel_compares_the_open_recording(panel):
    p, _ = panel
    p.open("session-1.mcap", wait=True)
    p.controllers.value, p.delays.value, p.limit.value = "pd,wave", "0", 0.1
    p.start_compare(wait=True)
    assert p.result is not None and [r["controller"] for r in p.result["runs"]] == ["pd", "wave"]
    assert "| recorded |" in p.table.content and p.plot.visible


def test_a_comparison_says_how_long_it_has_left():
    from console.ui.replay import progress_text

    assert progress_text(0.0, 0.0) == "comparing… 0 %"
    assert progress_text(0.02, 3.0) == "comparing… 2 %"  # too early to tell
    assert progress_text(0.25, 10.0) == "comparing… 25 % (about 30 s left)"
    assert progress_text(0.4, 60.0) == "comparing… 40 % (about 1 min 30 s left)"
    assert progress_text(1.0, 99.0) == "comparing… 100 %"


def test_the_console_scene_draws_replay_snapshots(server, panel):
    from console.ui import ConsoleUI

    p, live = panel
    p.open("session-1.mcap", wait=True)
    p.seek(0.3)
    ui = ConsoleUI(server, p.wrap(live))  # the publisher reads the wrapped loop
    try:
        ui.publish(ui.loop.snapshot())
        assert ui.errors == 0 and ui.frames >= 2
    finally:
        ui.stop()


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
