"""The console as an ITP master and as an ITP slave (Raven II's protocol), over loopback.

As a master it drives the emulated ITP slave (its own process); as a slave it is driven by hand-built
u_struct packets (exact increments, checksum, sequence rule and v_struct answers checked byte for byte
through the codec) and by the emulated ITP master (its own process, its hand pulled by a HAND_TARGET).
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from console.kinematics import master as master_kin
from console.kinematics.se3 import quat_wxyz
from console.link import itp, wire
from console.worlds import console_world as World
from tests.link.peers import Emulator, step_realtime, tip, udp_port, without_flaps


def _itp_master_run():
    port = udp_port()
    emu = Emulator("--role", "slave", "--protocol", "itp", "--port", port, "--realtime", "--stats").start()
    try:
        w = World(slave_link=f"itp://127.0.0.1:{port}")
        try:
            home_tip = tip(w)
            w.set_target(w.master.position_m + np.array([0.01, 0.0, -0.01]))
            step_realtime(w, 1.5)
            health = w.link_health()
        finally:
            w.close()
        time.sleep(0.3)  # the emulated slave settles on the last command
    finally:
        code, out, _ = emu.stop()
    remote = np.array(emu.last_stats(out)["tip_position_m"])
    return (w, health, home_tip, remote, code), health["slave"]["counters"]["watchdog_trips"]


def test_console_as_itp_master_drives_the_emulated_slave():
    w, health, home_tip, remote, code = without_flaps(_itp_master_run)
    slave = health["slave"]
    assert health["status"] == "ok" and health["kind"] == "itp"
    assert slave["runlevel"] == itp.RL_PEDAL_DN and slave["rtt_ms_p50"] is not None
    assert w.mode == "following", [e.kind for e in w.events.latest(8)]
    commanded = w.slave.T_setpoint[:3, 3]
    assert np.linalg.norm(tip(w) - home_tip) > 0.003  # the acknowledged pose moved
    assert code == 0 and np.linalg.norm(remote - commanded) < 5e-4  # and the remote arm went there


@pytest.fixture
def itp_slave_world():
    port = udp_port()
    w = World(master_link=f"itp://127.0.0.1:{port}")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(1.0)
    try:
        yield w, sock, ("127.0.0.1", port)
    finally:
        w.close()
        sock.close()


def _u(seq: int, dx_um: int = 0, mode: int = itp.SURGEON_ENGAGED) -> itp.UStruct:
    return itp.UStruct(sequence=seq, delx=[dx_um, 0], surgeon_mode=mode)


def _dx(m: float) -> np.ndarray:
    return np.array([m, 0.0, 0.0])


def _replies(sock) -> list[itp.VStruct]:
    out = []
    sock.settimeout(0.0)
    try:
        while True:
            out.append(itp.VStruct.unpack(sock.recv(256)))
    except BlockingIOError:
        pass
    finally:
        sock.settimeout(1.0)
    return out


def test_console_as_itp_slave_applies_exact_increments_and_answers(itp_slave_world):
    w, sock, addr = itp_slave_world
    p0 = w.master.position_m.copy()
    for seq in range(1, 21):
        sock.sendto(_u(seq, 500).pack(), addr)
        time.sleep(0.001)
        w.step()
    assert w.master.position_m == pytest.approx(p0 + _dx(0.010), abs=1e-12)  # 20 x 500 um
    T, _ = master_kin.forward_kinematics_and_jacobian(w.master.state.q_si)
    assert np.linalg.norm(T[:3, 3] - w.master.position_m) < 1e-4  # the joints are its inverse kinematics
    replies = _replies(sock)
    assert replies and all(v.checksum_ok() for v in replies)
    assert replies[-1].last_sequence == 20 and replies[-1].runlevel == itp.RL_PEDAL_DN
    assert [v.sequence for v in replies] == list(range(1, len(replies) + 1))
    assert w.link_health()["master"]["status"] == "ok"

    bad = bytearray(_u(21, 1000).pack())
    bad[120] ^= 0x01  # checksum
    for data in (bytes(bad), _u(20, 1000).pack(), _u(19, 1000).pack(), b"\x00" * 60):
        sock.sendto(data, addr)  # bad checksum, duplicate, out of order, wrong size: none moves it
    time.sleep(0.002)
    w.step()
    assert w.master.position_m == pytest.approx(p0 + _dx(0.010), abs=1e-12)
    c = w.link_health()["master"]["counters"]
    kinds = ("rejected_checksum", "dropped_duplicate", "dropped_out_of_order", "rejected_length")
    assert [c[k] for k in kinds] == [1, 1, 1, 1]

    sock.sendto(_u(22, 1000, itp.SURGEON_DISENGAGED).pack(), addr)  # pedal up: motion ignored
    unpacked = _u(23, 100).pack()
    sock.sendto(unpacked[:36] + b"\x00" * 4 + unpacked[36:], addr)  # the older, unpacked layout
    time.sleep(0.002)
    w.step()
    assert w.master.position_m == pytest.approx(p0 + _dx(0.0101), abs=1e-12)


def _local_port(banner: str) -> int:
    return int(banner.split("(local ")[1].split(",")[0].rsplit(":", 1)[1])


def _remote_master_run():
    port = udp_port()
    emu = Emulator("--role", "master", "--protocol", "itp", "--port", port, "--realtime", "--stats").start()
    hand = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        w = World(master_link=f"itp://127.0.0.1:{port}")
        try:
            home, home_tip = w.master.position_m.copy(), tip(w)
            # Pull the emulated master's hand 1 cm along x (the console protocol's HAND_TARGET, which the
            # ITP master emulator accepts on its socket for scripts and tests).
            goal = home + _dx(0.01)
            msg = wire.encode(wire.MsgType.HAND_TARGET, 1, 1, (*goal, *quat_wxyz(w.master.rotation)))
            hand.sendto(msg, ("127.0.0.1", _local_port(emu.banner)))
            step_realtime(w, 1.5)
            health = w.link_health()
        finally:
            w.close()
    finally:
        hand.close()
        code, out, _ = emu.stop()
    result = (w, health, home_tip, goal, code, emu.last_stats(out))
    return result, health["master"]["counters"]["watchdog_trips"]


def test_emulated_itp_master_moves_the_console():
    w, health, home_tip, goal, code, stats = without_flaps(_remote_master_run)
    assert health["status"] == "ok" and health["kind"] == "itp"
    assert health["master"]["loss"] is not None and health["master"]["surgeon_mode"] == itp.SURGEON_ENGAGED
    assert w.mode == "following", [e.kind for e in w.events.latest(8)]
    assert np.linalg.norm(w.master.position_m - goal) < 0.002  # the remote handle's motion, through ITP
    assert np.linalg.norm(tip(w) - home_tip) > 0.002  # the slave followed
    assert code == 0 and stats["rx"] > 500  # the console's v_structs reached the remote master


def test_itp_slave_velocity_is_per_loop_tick_however_fast_the_packets_went():
    from console.link.itp_slave import ItpSlave

    T_home = np.eye(4)
    T_home[:3, 3] = [0.0, 0.0, 0.10]
    s = ItpSlave("127.0.0.1", udp_port(), dt_s=1e-3, T_home=T_home, feedback=False)
    try:
        acts = []
        for dz in (0.0, 1e-4, 3e-4):  # three ticks sent back to back, microseconds apart
            T = T_home.copy()
            T[2, 3] += dz
            assert s.solve(T, 0.004) is None
            s.apply(s.actuators_setpoint)
            s.step()
            acts.append(np.array(s.actuators_measured))
        assert np.allclose(s.actuator_velocity(), (acts[2] - acts[1]) / 1e-3, rtol=1e-9, atol=1e-12)
        assert np.max(np.abs(s.actuator_velocity())) < 1.0  # 0.2 mm per tick: 0.2 m/s at most, no spike
    finally:
        s.close()
