"""The watchdog over real processes: the console's loop process and the emulated slave.

Killing the emulator trips the 30 ms watchdog (within 50 ms of the kill) and the console says so in its
snapshot and events; restarting it (from its state file, as an arm with absolute encoders would be) and
pressing Enable resumes teleoperation without a jump, although the operator moved the master meanwhile.

The emulator runs with ``--realtime`` as a device's servo loop would. On a heavily loaded two-core machine
the loop itself can still miss 30 ms now and then; such a flap is re-enabled (never a jump either) so that
the test checks the behaviour, not the machine.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.client import DEFAULT_WORLD, LoopClient, LoopError
from tests.link.peers import Emulator, udp_port

#: The watchdog is 30 ms; the contract is that the loop notices within 50 ms.
TRIP_WITHIN_MS = 50.0
NO_JUMP_M = 5e-4


def _tip(snap) -> np.ndarray:
    return np.array(snap["slave"]["pose"]["position_m"])


def _target(loop, p) -> None:
    loop.call(cmd.SetMasterTarget(tuple(float(v) for v in p)))


def _following(loop, timeout_s: float = 15.0) -> dict:
    """Link up and teleoperating; a flap of a loaded machine is re-enabled."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        s = loop.snapshot()
        slave = s["link"].get("slave", {})
        if s["link"]["status"] == "ok" and s["mode"] == "following":
            return s
        assert s["mode"] != "estop", s["safety"]["events"]
        if s["link"]["status"] == "ok" and slave.get("device_state") == "enabled":
            loop.call(cmd.Enable())
        time.sleep(0.05)
    raise AssertionError(f"not following: {loop.snapshot()['mode']}, {loop.snapshot()['link']}")


def _drive_until_moved(loop, start_tip, p_from, direction, timeout_s: float = 8.0) -> np.ndarray:
    """Move the master target along ``direction`` in 1 mm steps until the slave tip has moved 2 mm."""
    p = np.array(p_from, dtype=float)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _following(loop)
        if np.linalg.norm(_tip(loop.snapshot()) - start_tip) > 0.002:
            return p
        p = p + 0.001 * np.asarray(direction)
        _target(loop, p)
        time.sleep(0.1)
    raise AssertionError("the slave did not follow the master")


def _watch_tips(loop, seconds: float) -> np.ndarray:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.append(_tip(loop.snapshot()))
        time.sleep(0.01)
    return np.array(out)


@pytest.fixture
def rig(tmp_path):
    port = udp_port()
    state = tmp_path / "slave.json"
    emu = Emulator("--role", "slave", "--port", port, "--state-file", state, "--realtime").start()
    loop = LoopClient(DEFAULT_WORLD, {"slave_link": f"udp://127.0.0.1:{port}"})
    try:
        loop.start()
        yield loop, emu
    finally:
        loop.stop()
        emu.kill()


def test_kill_trips_the_watchdog_and_reenable_resumes_without_a_jump(rig):
    loop, emu = rig
    snap = _following(loop)
    assert snap["link"]["kind"] == "udp"
    home_tip = _tip(snap)
    p = _drive_until_moved(loop, home_tip, snap["master"]["pose"]["position_m"], [1.0, 0.0, 0.0])
    time.sleep(0.5)  # settle: the state file then holds where the arm stands

    fresh = loop.wait_snapshot(
        lambda s: s["mode"] == "following" and s["link"]["slave"]["last_rx_age_ms"] < 5.0, 10.0
    )
    before = _tip(fresh)
    t_kill_ns = time.monotonic_ns()
    emu.kill()
    lost = loop.wait_snapshot(lambda s: s["link"]["status"] == "lost" and s["mode"] == "link_lost", 2.0)
    trip_ms = (lost["link"]["slave"]["lost_since_ns"] - t_kill_ns) * 1e-6
    assert 0.0 < trip_ms <= TRIP_WITHIN_MS, trip_ms  # after the kill (the link was up), within 50 ms
    assert any(e["kind"] == "watchdog" for e in lost["safety"]["events"])
    with pytest.raises(LoopError, match="link is lost"):  # refused, not remembered for later
        loop.call(cmd.Enable())

    _target(loop, p + np.array([0.02, 0.0, 0.0]))  # the operator's hand moves while the link is down
    time.sleep(0.2)
    emu.start()
    try:
        back = loop.wait_snapshot(
            lambda s: s["link"]["status"] == "ok" and s["link"]["slave"]["device_state"] == "enabled", 15.0
        )
    except TimeoutError:
        s = loop.snapshot()
        raise AssertionError(f"{s['mode']} {s['slave']} {s['link']}") from None
    assert back["mode"] == "holding"  # the link is back, but nothing moves before Enable
    assert back["link"]["slave"]["counters"]["peer_restarts"] == 1
    assert np.linalg.norm(_tip(back) - before) < NO_JUMP_M  # the arm restarted where it stood

    loop.call(cmd.Enable())
    tips = _watch_tips(loop, 0.5)
    assert np.max(np.linalg.norm(tips - before, axis=1)) < NO_JUMP_M  # no jump toward the moved master
    # motion resumes from there
    _drive_until_moved(loop, before, p + np.array([0.02, 0.0, 0.0]), [-1.0, 0.0, 0.0])


def test_a_stall_of_the_loop_past_the_watchdog_holds_logs_and_needs_enable(rig):
    """SIGSTOP of the console's loop for 200 ms: the device's own watchdog trips; the console logs the stall,
    holds, and keeps the device held (not re-enabled behind the operator's back) until Enable."""
    import os
    import signal

    loop, _emu = rig
    _following(loop)
    pid = loop._proc.pid
    os.kill(pid, signal.SIGSTOP)
    time.sleep(0.2)
    os.kill(pid, signal.SIGCONT)
    snap = loop.wait_snapshot(lambda s: any(e["kind"] == "loop_stall" for e in s["safety"]["events"]), 5.0)
    stall = next(e for e in snap["safety"]["events"] if e["kind"] == "loop_stall")
    assert stall["values"]["gap_s"] >= 0.19
    time.sleep(0.5)  # long enough for the device to have been re-enabled, were it allowed
    held = loop.snapshot()
    assert held["mode"] == "holding"
    assert held["link"]["slave"]["device_state"] != "enabled"
    loop.call(cmd.Enable())
    after = loop.wait_snapshot(
        lambda s: s["mode"] == "following" and s["link"]["slave"]["device_state"] == "enabled", 10.0
    )
    assert after["link"]["status"] == "ok"


def _pause_past_the_watchdog(loop) -> dict:
    """Pause 200 ms (the device's 30 ms watchdog trips), Start: the snapshot with the stall logged."""
    loop.call(cmd.PatchConfig({"running": False}))
    time.sleep(0.2)
    loop.call(cmd.PatchConfig({"running": True}))
    return loop.wait_snapshot(lambda s: any(e["kind"] == "loop_stall" for e in s["safety"]["events"]), 5.0)


def _enable_and_follow(loop) -> None:
    loop.call(cmd.Enable())
    loop.wait_snapshot(
        lambda s: s["mode"] == "following" and s["link"]["slave"]["device_state"] == "enabled", 10.0
    )


def test_a_pause_past_the_watchdog_with_a_linked_device_holds_on_resume_until_enable(rig):
    """running: false sends the device nothing, so its own watchdog trips; resuming is then a stall (logged,
    holding, the device kept held) until Enable, as after a SIGSTOP."""
    loop, _emu = rig
    _following(loop)
    snap = _pause_past_the_watchdog(loop)
    stall = next(e for e in snap["safety"]["events"] if e["kind"] == "loop_stall")
    assert "was paused" in stall["message"] and stall["values"]["gap_s"] >= 0.19
    time.sleep(0.5)
    held = loop.snapshot()
    assert held["mode"] == "holding" and held["link"]["slave"]["device_state"] != "enabled"
    _enable_and_follow(loop)


def test_a_pause_during_an_estop_keeps_the_device_held_through_the_reset(rig):
    """E-stop, a pause past the watchdog (the device trips), resume: the stall is logged, the device is not
    re-enabled behind the operator's back, and the reset leaves it holding until Enable."""
    loop, _emu = rig
    _following(loop)
    loop.call(cmd.EStop("test"))
    snap = _pause_past_the_watchdog(loop)
    assert snap["mode"] == "estop"
    time.sleep(0.5)
    assert loop.snapshot()["link"]["slave"]["device_state"] != "enabled"
    assert loop.call(cmd.Reset(home=False))["mode"] == "holding"
    time.sleep(0.5)
    held = loop.snapshot()
    assert held["mode"] == "holding" and held["link"]["slave"]["device_state"] != "enabled"
    _enable_and_follow(loop)
