"""Teleoperation through the UDP link, console and emulated device in separate processes (loopback)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from console.sim import commands as cmd
from console.worlds import console_world as World
from tests.link.peers import Emulator, step_realtime, tip, udp_port, without_flaps

MOVE_M = np.array([0.01, 0.0, -0.01])


@pytest.fixture
def slave_emulator():
    port = udp_port()
    with Emulator("--role", "slave", "--port", port, "--realtime") as emu:
        emu.port = port
        yield emu


def _linked_run():
    port = udp_port()
    with Emulator("--role", "slave", "--port", port, "--realtime"):
        linked = World(slave_link=f"udp://127.0.0.1:{port}")
        try:
            assert linked.link_health()["status"] == "ok"
            home_tip = tip(linked)
            linked.set_target(linked.master.position_m + MOVE_M)
            step_realtime(linked, 1.5)
            health = linked.link_health()
            return (linked, health, home_tip, tip(linked)), health["slave"]["counters"]["watchdog_trips"]
        finally:
            linked.close()


def test_teleoperation_through_the_link_matches_the_sim():
    linked, health, home_tip, linked_tip = without_flaps(_linked_run)
    sim = World()  # the same ticks in-process (headless: the models do not need the wall clock)
    sim.set_target(sim.master.position_m + MOVE_M)
    for _ in range(linked.tick):
        sim.step()
    assert linked.mode == "following", [e.kind for e in linked.events.latest(8)]
    assert health["status"] == "ok" and health["kind"] == "udp"
    slave = health["slave"]
    assert slave["device_state"] == "enabled" and slave["captured"]
    assert slave["counters"]["rx"] > 1000 and slave["rtt_ms_p50"] is not None
    moved = np.linalg.norm(linked_tip - home_tip)
    assert moved > 0.003  # the emulated robot moved (its telemetry is the only source of this pose)
    assert np.linalg.norm(linked_tip - tip(sim)) < 3e-4  # and it ended where the in-process one did


def test_a_device_restarted_elsewhere_is_held_not_jumped(slave_emulator):
    """Killed, then restarted at its home (no state file) while the console holds an old pose: the console
    never enables it, so it does not jump to the old setpoint, not even after Enable."""
    w = World(slave_link=f"udp://127.0.0.1:{slave_emulator.port}")
    try:
        home_tip = tip(w)
        w.set_target(w.master.position_m + MOVE_M)
        step_realtime(w, 1.0)
        moved_tip = tip(w)
        assert np.linalg.norm(moved_tip - home_tip) > 0.003
        slave_emulator.kill()
        step_realtime(w, 0.1)
        assert w.mode == "link_lost" and w.link_health()["status"] == "lost"
        slave_emulator.start()
        deadline = time.monotonic() + 10.0
        while w.link_health()["status"] != "ok" and time.monotonic() < deadline:
            step_realtime(w, 0.05)
        step_realtime(w, 0.1)
        health = w.link_health()["slave"]
        assert health["status"] == "ok" and not health["captured"]
        assert health["device_state"] == "disabled"
        w.handle(cmd.Enable())
        step_realtime(w, 0.5)
        assert np.linalg.norm(tip(w) - home_tip) < 5e-4  # it stayed where it restarted
        assert not w.link_health()["slave"]["captured"]
    finally:
        w.close()
