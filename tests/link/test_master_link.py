"""A master device behind the UDP link: the emulated arm and hand in their own process."""

from __future__ import annotations

import numpy as np

from console.kinematics import master as master_kin
from console.worlds import console_world as World
from tests.link.peers import Emulator, step_realtime, tip, udp_port, without_flaps

MOVE_M = np.array([0.01, 0.0, 0.005])


def _run():
    port = udp_port()
    with Emulator("--role", "master", "--port", port, "--realtime"):
        w = World(master_link=f"udp://127.0.0.1:{port}")
        try:
            home, home_tip = w.master.position_m.copy(), tip(w)
            w.set_target(home + MOVE_M)  # forwarded as HAND_TARGET: the emulated hand pulls the handle
            step_realtime(w, 1.5)
            health = w.link_health()
            return (w, health, home, home_tip), health["master"]["counters"]["watchdog_trips"]
        finally:
            w.close()


def test_a_linked_master_follows_the_hand_as_the_in_process_one_does():
    w, health, home, home_tip = without_flaps(_run)
    assert health["status"] == "ok" and health["kind"] == "udp"
    assert health["master"]["device_state"] == "enabled" and health["master"]["rtt_ms_p50"] is not None
    assert w.mode == "following", [e.kind for e in w.events.latest(8)]
    sim = World()
    sim.set_target(sim.master.position_m + MOVE_M)
    for _ in range(w.tick):
        sim.step()
    assert np.linalg.norm(w.master.position_m - home) > 0.008
    assert np.linalg.norm(w.master.position_m - sim.master.position_m) < 5e-4
    # The pose is the local forward kinematics of the joints the device measured.
    T, _ = master_kin.forward_kinematics_and_jacobian(w.master.state.q_si)
    assert np.allclose(T, w.master.T_base_handle)
    assert np.linalg.norm(tip(w) - home_tip) > 0.002  # and the slave followed the linked master
