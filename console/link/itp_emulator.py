"""ITP peers for the console: an emulated ITP slave (a Raven stand-in) and an emulated ITP master.

:class:`ItpSlaveEmulator` listens like a Raven (port 36000 by default on a Raven), applies each valid
``u_struct``'s increments to its tool-tip target while surgeon_mode is 1 (the console's
:class:`~console.devices.slave_arm.SlaveArm` follows it through its IK and servos) and answers each packet at
once with a ``v_struct`` (zero forces: the emulator has no tissue; runlevel pedal down/up; a flag per
actuator within 1% of its range's end). Pedal up, or no packet for ``WATCHDOG_S`` (the Raven's master
timeout, shortened), holds the arm and re-anchors the target where it stands, as the Raven's
``updateMasterRelativeOrigin`` does, so re-engaging never jumps.

:class:`ItpMasterEmulator` runs the :class:`~console.devices.master_arm.MasterArm` with a simulated hand
(idle, a scripted circle, or the console protocol's HAND_TARGET datagrams sent to its socket) and sends its
handle's increments (master base frame) at 1 kHz to an ITP slave; it renders the slave's v_struct forces
while they keep arriving.
"""

from __future__ import annotations

import numpy as np

from console.config import LOOP_DT_S, WATCHDOG_S
from console.devices.slave_arm import SlaveArm
from console.link import itp, wire
from console.link.emulator import HOME_GRIPPER_M, HOME_TIP_M, EmulatedMaster, run_paced
from console.link.endpoint import Endpoint
from console.link.itp_pose import IncrementReceiver, IncrementSender
from console.link.seq import itp_check
from console.link.wire import DeviceState


class _PacedPeer:
    """What both ITP emulators share: the bound address and the paced 1 kHz serve loop.

    Subclasses set ``endpoint`` and ``dt_s`` and provide ``_receive(now)``, ``_tick(now)`` and ``summary()``.
    """

    @property
    def address(self) -> tuple[str, int]:
        return self.endpoint.address

    def serve(self, stop=None, duration_s=None, report=None, report_every_s: float = 5.0) -> None:
        try:
            run_paced(self.endpoint.sock, self.dt_s, self._receive, self._tick, stop, duration_s,
                      lambda: report(self.summary()) if report else None, report_every_s)  # fmt: skip
        finally:
            self.endpoint.close()


class ItpSlaveEmulator(_PacedPeer):
    def __init__(self, host: str = "127.0.0.1", port: int = 0, dt_s: float = LOOP_DT_S, arm: int = 0):
        self.dt_s, self.arm_index = dt_s, arm
        T = np.eye(4)
        T[:3, 3] = HOME_TIP_M
        self.arm = SlaveArm(dt_s, T, gripper_home_m=HOME_GRIPPER_M)
        self.receiver = IncrementReceiver(T[:3, 3], T[:3, :3], HOME_GRIPPER_M)
        self.endpoint = Endpoint((host, port))
        lim = self.arm.geometry.limits
        self.lower, self.upper = lim.actuator_bounds()
        self.gripper_range = (lim.gripper_opening_min_m, lim.gripper_opening_max_m)
        self.peer = None
        self.u_last = 0
        self.v_sequence = 0
        self.engaged = False
        self._last_rx = -np.inf
        self.counters = {"rx": 0, "tx": 0, "rejected": 0, "dropped": 0, "ticks": 0}

    def _receive(self, now: float) -> None:
        for data, src, _t in self.endpoint.drain(only_peer=False):
            try:
                u = itp.UStruct.unpack(data)
            except ValueError:
                self.counters["rejected"] += 1
                continue
            if not (u.checksum_ok() and u.finite()):
                self.counters["rejected"] += 1
                continue
            if src != self.peer and now - self._last_rx > WATCHDOG_S:
                self.peer, self.u_last = src, 0  # a new master (or the old one back): number from scratch
            elif src != self.peer:
                self.counters["rejected"] += 1
                continue
            verdict, self.u_last = itp_check(self.u_last, u.sequence)
            if verdict not in ("accept", "gap"):
                self.counters["dropped"] += 1
                continue
            self.counters["rx"] += 1
            self._last_rx = now
            self.engaged = u.surgeon_mode == itp.SURGEON_ENGAGED
            if self.engaged:
                self.receiver.apply(u, self.arm_index)
            self._reply(u.sequence)

    def _tick(self, _t_s: float, now: float) -> None:
        a = self.arm
        if self.engaged and now - self._last_rx > WATCHDOG_S:
            self.engaged = False  # the master went quiet: pedal up
        if self.engaged:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = self.receiver.R, self.receiver.position_m
            g = float(np.clip(self.receiver.opening_m, *self.gripper_range))
            if a.solve(T, g) is None:
                a.apply(a.actuators_setpoint)
        else:
            # Pedal up: the target follows the arm's setpoint, so the next increments start from there.
            T = a.T_setpoint
            self.receiver = IncrementReceiver(T[:3, 3], T[:3, :3], a.setpoint.gripper_opening_m)
        a.step()
        self.counters["ticks"] += 1

    def _reply(self, last_sequence: int) -> None:
        self.v_sequence = (self.v_sequence + 1) & 0xFFFFFFFF or 1
        q = np.array(self.arm.actuators_measured)
        margin = 0.01 * (self.upper - self.lower)
        flags = (q <= self.lower + margin) | (q >= self.upper - margin)
        v = itp.VStruct(
            sequence=self.v_sequence, last_sequence=last_sequence,
            runlevel=itp.RL_PEDAL_DN if self.engaged else itp.RL_PEDAL_UP,
            jointflags=sum(1 << i for i, f in enumerate(flags) if f),
        )  # fmt: skip
        if self.endpoint.send(v.pack(), self.peer):
            self.counters["tx"] += 1

    def summary(self) -> dict:
        return dict(
            self.counters, engaged=self.engaged, tip_position_m=[float(v) for v in self.arm.T_measured[:3, 3]]
        )


class ItpMasterEmulator(_PacedPeer):
    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = itp.RAVEN_PORT,
        dt_s: float = LOOP_DT_S,
        hand: str = "idle",
        arm: int = 0,
        pedal_down: bool = True,
    ):
        self.dt_s, self.arm_index, self.pedal_down = dt_s, arm, pedal_down
        self.device = EmulatedMaster(dt_s, hand)
        local = "127.0.0.1" if host in ("127.0.0.1", "localhost") else "0.0.0.0"
        self.endpoint = Endpoint((local, 0), (host, port))
        a = self.device.arm
        self.sender = IncrementSender(a.position_m, a.rotation)
        self.sequence = 0
        self.v_last = 0
        self._last_v = -np.inf
        self.counters = {"tx": 0, "rx": 0, "rejected": 0, "dropped": 0, "ticks": 0}

    def _receive(self, now: float) -> None:
        for data, src, _t in self.endpoint.drain(only_peer=False):
            if data[:2] == wire.MAGIC:  # the console protocol's HAND_TARGET, from a test or a script
                try:
                    d = wire.decode(data)
                except wire.WireError:
                    self.counters["rejected"] += 1
                    continue
                self.device.command(d)
                continue
            if src != self.endpoint.peer:
                self.counters["rejected"] += 1
                continue
            try:
                v = itp.VStruct.unpack(data)
            except ValueError:
                self.counters["rejected"] += 1
                continue
            if not v.checksum_ok():
                self.counters["rejected"] += 1
                continue
            verdict, self.v_last = itp_check(self.v_last, v.sequence)
            if verdict not in ("accept", "gap"):
                self.counters["dropped"] += 1
                continue
            self.counters["rx"] += 1
            self._last_v = now
            a = self.arm_index
            self.device.force_n = np.array([v.fx[a], v.fy[a], v.fz[a]]) / itp.MN_PER_N

    def _tick(self, t_s: float, now: float) -> None:
        dev = self.device
        # Render the slave's forces only while they are fresh; a silent slave leaves the handle free.
        dev.state = DeviceState.ENABLED if now - self._last_v <= WATCHDOG_S else DeviceState.DISABLED
        dev.tick(t_s)
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF or 1
        u = itp.UStruct(sequence=self.sequence)
        a = dev.arm
        self.sender.fill(u, self.arm_index, a.position_m, a.rotation, 0.0, self.pedal_down)
        if self.endpoint.send(u.pack()):
            self.counters["tx"] += 1
        self.counters["ticks"] += 1

    def summary(self) -> dict:
        return dict(self.counters, handle_position_m=[float(v) for v in self.device.arm.position_m])
