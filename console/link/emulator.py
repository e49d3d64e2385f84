"""The simulated devices behind the UDP wire protocol: the reference peer for tests and for driver writers.

A device emulator owns one non-blocking socket and runs its plant at 1 kHz on its own clock (a real
device's servo loop does not wait for the network). It answers every valid command at once with one
telemetry datagram, sent back to the command's source, and follows the device rules of PROTOCOL.md: it
starts disabled, ENABLE makes it track, HOLD or ``WATCHDOG_S`` without a valid command disables it again
(the watchdog fault stays set until the next ENABLE). Bad datagrams are counted, never answered.

:class:`EmulatedSlave` is the :class:`~console.devices.slave_arm.SlaveArm` (servos, lead screws,
hydraulics) at the console's home pose; :class:`EmulatedMaster` is the
:class:`~console.devices.master_arm.MasterArm` with the simulated hand on it, idle, on a scripted
circle, or pulled to the HAND_TARGET the console forwards.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import select
import time

import numpy as np

from console.config import LOOP_DT_S, WATCHDOG_S
from console.devices.master_arm import MasterArm
from console.devices.slave_arm import SlaveArm
from console.kinematics import slave as slave_kin
from console.link import wire
from console.link.client import new_session
from console.link.endpoint import Endpoint
from console.link.seq import SequenceWindow
from console.link.wire import DeviceState, Fault, MsgType
from console.plant import hydraulics, leadscrew, pid

#: The emulated slave's home: the console's (``console.sim.world``: tip 10 cm in, gripper half open).
HOME_TIP_M = (0.0, 0.0, 0.10)
HOME_GRIPPER_M = 0.004
#: How often the slave's state file (an emulated absolute encoder) is rewritten.
STATE_FILE_EVERY_S = 0.05
#: Scripted hand: a circle of this radius and period in the handle's horizontal plane.
CIRCLE_RADIUS_M = 0.01
CIRCLE_PERIOD_S = 4.0


class EmulatedSlave:
    telemetry_type = MsgType.SLAVE_STATE

    def __init__(self, dt_s: float = LOOP_DT_S, state_file: str | None = None):
        self.state_file = state_file
        T = np.eye(4)
        T[:3, 3] = HOME_TIP_M
        self.arm = SlaveArm(dt_s, T, gripper_home_m=HOME_GRIPPER_M)
        saved = _load(state_file)
        if saved is not None:
            j = slave_kin.parallel_forward_kinematics(
                saved["actuators"], None, None, saved["gripper_opening_m"]
            )
            _start_at(self.arm, j)
        lim = self.arm.geometry.limits
        self.lower = np.array([lim.lead_screw_min_m] * 3 + [lim.tool_roll_min_rad, lim.wrist_pitch_min_rad,
                                                             lim.wrist_roll_min_rad])  # fmt: skip
        self.upper = np.array([lim.lead_screw_max_m] * 3 + [lim.tool_roll_max_rad, lim.wrist_pitch_max_rad,
                                                             lim.wrist_roll_max_rad])  # fmt: skip
        self.gripper_range = (lim.gripper_opening_min_m, lim.gripper_opening_max_m)
        self.state, self.faults = DeviceState.DISABLED, 0
        self._saved_s = 0.0
        self.disable()

    def enable(self) -> None:
        self.state, self.faults = DeviceState.ENABLED, 0

    def disable(self, fault: int = 0) -> None:
        self.state = DeviceState.DISABLED
        self.faults |= fault
        self.arm.apply(self.arm.actuators_measured)  # hold where it stands, not where it was heading

    def command(self, d: wire.Datagram) -> None:
        if d.type == MsgType.SLAVE_SETPOINT and self.state == DeviceState.ENABLED:
            q = np.array(d.values[:6])
            clamped = np.clip(q, self.lower, self.upper)
            self.faults = self.faults & ~Fault.LIMIT | (Fault.LIMIT if np.any(clamped != q) else 0)
            self.arm.apply(clamped)
            g = float(np.clip(d.values[6], *self.gripper_range))
            self.arm.setpoint = dataclasses.replace(self.arm.setpoint, gripper_opening_m=g)

    def tick(self, t_s: float) -> None:
        self.arm.step()
        if self.state_file and t_s - self._saved_s >= STATE_FILE_EVERY_S:
            self.save()
            self._saved_s = t_s

    def telemetry(self) -> tuple:
        a = self.arm
        return (*a.actuators_measured, *a.actuator_velocity(), float(a.hydro.position_si[2]), 0.0, 0.0, 0.0,
                self.faults, int(self.state))  # fmt: skip

    def save(self) -> None:
        if not self.state_file:
            return
        doc = {
            "actuators": self.arm.actuators_measured,
            "gripper_opening_m": float(self.arm.hydro.position_si[2]),
        }
        tmp = f"{self.state_file}.tmp"
        with open(tmp, "w") as f:
            json.dump(doc, f)
        os.replace(tmp, self.state_file)  # atomic: a kill never leaves half a file


def _start_at(arm: SlaveArm, j: slave_kin.SlaveJoints) -> None:
    """:meth:`SlaveArm.reset` at a joint state instead of at the IK of a pose: near the straight wrist the
    tool roll and the wrist roll are redundant, and the IK would split them differently than they stood."""
    a = j.actuators
    arm.setpoint = arm.joints = j
    arm.screws = leadscrew.init(arm.screw_params, np.array([a.t_p3_m, a.l1_m, a.l2_m, a.t_p6_rad]))
    arm.servo_state = pid.init(arm.screws.x_load_si)
    arm.hydro = hydraulics.init(
        arm.hydraulic_params, arm.dt_s, np.array([a.t_s5_rad, a.t_s6_rad, j.gripper_opening_m])
    )
    arm.T_setpoint = slave_kin.forward_kinematics(j, arm.geometry)
    arm.T_measured = arm.T_setpoint.copy()
    arm.target = np.array(arm.actuators_setpoint)


def _load(path: str | None) -> dict | None:
    if not path or not os.path.exists(path):
        return None
    with open(path) as f:
        doc = json.load(f)
    return {
        "actuators": [float(v) for v in doc["actuators"]],
        "gripper_opening_m": float(doc["gripper_opening_m"]),
    }


class EmulatedMaster:
    telemetry_type = MsgType.MASTER_STATE

    def __init__(self, dt_s: float = LOOP_DT_S, hand: str = "idle"):
        if hand not in ("idle", "circle"):
            raise ValueError(f"hand must be 'idle' or 'circle', got {hand!r}")
        self.dt_s = dt_s
        self.arm = MasterArm()
        self.hand = hand
        self.p0, self.R0 = self.arm.position_m.copy(), self.arm.rotation.copy()
        self.target_p, self.target_R = self.p0.copy(), self.R0.copy()
        self.force_n, self.roll_nm = np.zeros(3), 0.0
        self.state, self.faults = DeviceState.DISABLED, 0

    def enable(self) -> None:
        self.state, self.faults = DeviceState.ENABLED, 0

    def disable(self, fault: int = 0) -> None:
        self.state = DeviceState.DISABLED
        self.faults |= fault

    def command(self, d: wire.Datagram) -> None:
        if d.type == MsgType.HAND_TARGET:
            w = np.array(d.values[3:7])
            if 0.5 < np.linalg.norm(w) < 2.0:
                from console.kinematics import se3

                self.hand = "target"  # the console drives the hand from now on
                self.target_p = np.array(d.values[:3])
                self.target_R = se3.quaternion_wxyz_to_matrix(w / np.linalg.norm(w))
        elif d.type == MsgType.MASTER_COMMAND and self.state == DeviceState.ENABLED:
            self.force_n, self.roll_nm = np.array(d.values[:3]), float(d.values[3])

    def tick(self, t_s: float) -> None:
        if self.hand == "circle":
            a = 2 * math.pi * t_s / CIRCLE_PERIOD_S
            self.target_p = self.p0 + CIRCLE_RADIUS_M * np.array([math.cos(a) - 1.0, math.sin(a), 0.0])
        on = self.state == DeviceState.ENABLED
        f = self.force_n if on else np.zeros(3)
        self.arm.step(self.target_p, self.target_R, f, self.roll_nm if on else 0.0, self.dt_s)
        sat = bool(np.any(self.arm.saturated))
        self.faults = self.faults & ~Fault.SATURATED | (Fault.SATURATED if sat else 0)

    def telemetry(self) -> tuple:
        a = self.arm
        bits = sum(1 << i for i, s in enumerate(a.saturated) if s)
        return (*a.state.q_si, *a.state.qd_si, *a.hand_force_base_n, self.faults, int(self.state), bits)

    def save(self) -> None:
        pass


class EmulatorServer:
    """The socket side: decode, sequence-check, apply, answer; the plant ticks at ``dt_s`` in between."""

    def __init__(
        self,
        device,
        host: str = "127.0.0.1",
        port: int = 0,
        dt_s: float = LOOP_DT_S,
        key: bytes | None = None,
    ):
        self.device = device
        #: The link's shared key: with one, only datagrams authenticated under it are taken, and every
        #: answer is authenticated (a sender without it cannot take the session over).
        self.key = key
        self.dt_s = dt_s
        self.endpoint = Endpoint((host, port))
        self.session = new_session()
        self.sequence = 0
        self.window = SequenceWindow()
        names = ("rx", "tx", "rejected", "rejected_auth", "dropped", "watchdog_trips", "ticks")
        self.counters = dict.fromkeys(names, 0)
        self._last_cmd_s = -math.inf

    @property
    def address(self) -> tuple[str, int]:
        return self.endpoint.address

    def serve(self, stop=None, duration_s: float | None = None, report=None, report_every_s: float = 5.0):
        """Run until ``stop`` (an Event) is set, ``duration_s`` passes or KeyboardInterrupt."""
        try:
            run_paced(self.endpoint.sock, self.dt_s, self._receive, self._tick, stop, duration_s,
                      lambda: report(self.summary()) if report else None, report_every_s)  # fmt: skip
        finally:
            self.device.save()
            self.endpoint.close()

    def _tick(self, t_s: float, now: float) -> None:
        dev = self.device
        if dev.state == DeviceState.ENABLED and now - self._last_cmd_s > WATCHDOG_S:
            dev.disable(Fault.WATCHDOG)
            self.counters["watchdog_trips"] += 1
        dev.tick(t_s)
        self.counters["ticks"] += 1

    def _receive(self, now: float) -> None:
        for data, src, _t in self.endpoint.drain(only_peer=False):
            try:
                d = wire.decode(data, self.key)
            except wire.WireError as exc:
                self.counters["rejected"] += 1
                self.counters["rejected_auth"] += exc.kind == "auth"
                continue
            if d.type not in wire.COMMANDS:
                self.counters["rejected"] += 1
                continue
            verdict = self.window.check(
                d.session, d.sequence, peer_silent=now - self._last_cmd_s > WATCHDOG_S
            )
            if not verdict.accepted:
                self.counters["dropped"] += 1
                continue
            self.counters["rx"] += 1
            self._last_cmd_s = now
            self._apply(d)
            self._reply(d, src)

    def _apply(self, d: wire.Datagram) -> None:
        dev = self.device
        if d.type == MsgType.ENABLE:
            dev.enable()
        elif d.type == MsgType.HOLD:
            if dev.state == DeviceState.ENABLED:
                dev.disable()
        else:
            dev.command(d)

    def _reply(self, d: wire.Datagram, src) -> None:
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF or 1
        data = wire.encode(
            self.device.telemetry_type, self.session, self.sequence, self.device.telemetry(),
            ack=d.sequence, t_send_ns=time.time_ns(), t_echo_ns=d.t_send_ns, key=self.key,
        )  # fmt: skip
        if self.endpoint.send(data, src):
            self.counters["tx"] += 1

    def summary(self) -> dict:
        return dict(self.counters, state=DeviceState(self.device.state).name.lower(),
                    faults=Fault.names(self.device.faults))  # fmt: skip


def run_paced(
    sock, dt_s, on_readable, on_tick, stop=None, duration_s=None, on_report=None, report_every_s=5.0
):
    """A device's clock: ``on_tick(t_s, now)`` every ``dt_s``, ``on_readable(now)`` as soon as datagrams wait.

    Between ticks it sleeps in ``select`` (never spins: the console's loop may share the CPU), waking at once
    for a datagram so that an answer leaves within microseconds. Falling more than 20 ms behind re-syncs the
    clock instead of running a burst of catch-up ticks.
    """
    t0 = time.monotonic()
    next_tick, next_report = t0, t0 + report_every_s
    while not (stop is not None and stop.is_set()):
        now = time.monotonic()
        if duration_s is not None and now - t0 >= duration_s:
            break
        if now < next_tick:
            readable, _, _ = select.select([sock], [], [], next_tick - now)
            if readable:
                on_readable(time.monotonic())
            continue
        on_readable(now)
        on_tick(now - t0, now)
        next_tick += dt_s
        if now - next_tick > 0.02:
            next_tick = now
        if on_report is not None and now >= next_report:
            on_report()
            next_report += report_every_s
