"""A slave behind the Raven II's ITP: the console acts as the ITP master (``--slave itp://HOST:PORT``).

Each tick sends one ``u_struct`` with the increment of the commanded tool-tip pose (the console's fulcrum
frame; a Raven maps the ITP frame to each arm with its own ``fromITP`` rotation) and reads the ``v_struct``
answers: forces, runlevel, joint-limit flags and ``last_sequence``, the u packet the slave last applied.

ITP carries no pose telemetry, so the measured pose is the setpoint of that acknowledged packet: it lags the
command by the round trip, not by the servo error (a Raven's own tracking is not visible through ITP).
The command is the supervisor's output (a held or clamped setpoint is sent as such); while the link is down
the packets are sent disengaged (surgeon_mode 0, zero increments), which a Raven treats as pedal up.

``feedback=none`` in the URL is for a Raven built without ``NET_SEND`` (it sends no v_struct at all): the
link is then reported "ok" on the sending side alone and the measured pose is the one sent; the console's
watchdog cannot see the slave (the Raven keeps its own master timeout).
"""

from __future__ import annotations

import time

import numpy as np

from console.config import WATCHDOG_S
from console.devices.slave_command import SlaveCommand
from console.kinematics import slave as slave_kin
from console.kinematics.limits import WorkspaceError
from console.link import itp
from console.link.client import CONNECT_WAIT_S
from console.link.endpoint import Endpoint, addr_str
from console.link.hold import HoldSwitch
from console.link.itp_pose import IncrementSender
from console.link.seq import itp_intake, itp_sequence
from console.link.stats import RING, LinkStats


class ItpSlave(HoldSwitch, SlaveCommand):
    kind = "itp"

    def __init__(
        self,
        host: str,
        port: int,
        *,
        dt_s: float,
        T_home: np.ndarray,
        gripper_home_m: float = 0.004,
        arm: int = 0,
        bind: tuple[str, int] | None = None,
        feedback: bool = True,
        connect_wait_s: float = CONNECT_WAIT_S,
    ):
        SlaveCommand.__init__(self, dt_s, T_home, gripper_home_m)
        if arm not in (0, 1):
            raise ValueError(f"ITP carries arms 0 and 1, got {arm}")
        self.url = f"itp://{host}:{port}"
        self.arm_index = arm
        self.feedback = feedback
        local = "127.0.0.1" if host in ("127.0.0.1", "localhost") else "0.0.0.0"
        self.endpoint = Endpoint(bind or (local, 0), (host, port))
        self.stats = LinkStats()
        self.watchdog_ns = int(WATCHDOG_S * 1e9)
        self.sender = IncrementSender(T_home[:3, 3], T_home[:3, :3], gripper_home_m)
        self.sequence = 0
        self.v_last = 0
        self.runlevel: int | None = None
        self.jointflags = 0
        self.force_measured_n = np.zeros(3)
        self._hold_requested = False
        self._last_rx_ns: int | None = None
        self._unanswered_since_ns: int | None = None
        self._was_ok = False
        self._lost_since_ns: int | None = None
        # The setpoint each u packet carried, by sequence: what a v_struct's last_sequence acknowledges.
        self._ring_seq = np.full(RING, -1, dtype=np.int64)
        self._ring_T = np.zeros((RING, 4, 4))
        self._ring_act = np.zeros((RING, 6))
        self._ring_joints: list = [None] * RING
        self._meas = np.array(self.actuators_setpoint)
        self._meas_v = np.zeros(6)
        self._meas_seq = -1  # sequence of the setpoint _meas holds
        if feedback:
            deadline = time.monotonic() + connect_wait_s
            while time.monotonic() < deadline and self._last_rx_ns is None:
                self._send(self.setpoint, self.T_setpoint, engaged=False)
                time.sleep(0.002)
                self._receive()

    # the loop's interface -----------------------------------------------------------------------------
    @property
    def actuators_measured(self) -> list[float]:
        return [float(v) for v in self._meas]

    def actuator_velocity(self) -> np.ndarray:
        return self._meas_v.copy()

    def step(self) -> None:
        self._receive()
        joints, T = self._commanded()
        self._send(joints, T, engaged=self.ok and not self._hold_requested)
        if not self.feedback:
            self._adopt(self.sequence)

    def _commanded(self):
        """The pose of the supervisor's output: the IK setpoint when it passed unchanged, else (clamped,
        rate-limited or held) the forward kinematics of the actuators it let through."""
        target = np.asarray(self.target, dtype=float)[:6]
        if np.allclose(target, self.setpoint.actuators, atol=1e-12, rtol=0.0):
            return self.setpoint, self.T_setpoint
        last = self._ring_joints[self.sequence % RING] or self.setpoint
        try:
            j = slave_kin.parallel_forward_kinematics(
                target, self.geometry, last, self.setpoint.gripper_opening_m
            )
            return j, slave_kin.forward_kinematics(j, self.geometry)
        except WorkspaceError:
            return last, self._ring_T[self.sequence % RING].copy() if self.sequence else self.T_setpoint

    @property
    def ok(self) -> bool:
        if not self.feedback:
            return True
        # As the UDP link's watchdog: lost when no answer came for 30 ms while a packet waited that long.
        if self._last_rx_ns is None:
            return False
        now = time.monotonic_ns()
        waiting = self._unanswered_since_ns
        return (
            now - self._last_rx_ns <= self.watchdog_ns or waiting is None or now - waiting <= self.watchdog_ns
        )

    def link_health(self) -> dict:
        if self.feedback:
            self._receive()  # judge the link by what has arrived, not by when the loop last read
        ok = self.ok
        if self._was_ok and not ok:
            self.stats.bump("watchdog_trips")
            self._lost_since_ns = time.monotonic_ns()
        self._was_ok = ok
        h = self.stats.summary(time.time_ns(), round_trip=self.feedback)
        age = None if self._last_rx_ns is None else (time.monotonic_ns() - self._last_rx_ns) * 1e-6
        h.update(status="ok" if ok else "lost", kind=self.kind, role="slave", url=self.url,
                 peer=addr_str(self.endpoint.peer), arm=self.arm_index, feedback=self.feedback,
                 runlevel=self.runlevel, jointflags=self.jointflags, last_rx_age_ms=age,
                 lost_since_ns=self._lost_since_ns, watchdog_ms=self.watchdog_ns * 1e-6)  # fmt: skip
        return h

    def close(self) -> None:
        self.endpoint.close()

    # traffic ------------------------------------------------------------------------------------------
    def _send(self, joints, T, engaged: bool) -> None:
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF or 1
        u = itp.UStruct(sequence=self.sequence)
        self.sender.fill(u, self.arm_index, T[:3, 3], T[:3, :3], joints.gripper_opening_m, engaged)
        i = self.sequence % RING
        if engaged or self._ring_seq[(self.sequence - 1) % RING] < 0:
            self._ring_T[i] = T
            self._ring_act[i] = joints.actuators
            self._ring_joints[i] = joints
        else:  # disengaged: the slave stays where the previous packet left it
            j = (self.sequence - 1) % RING
            self._ring_T[i], self._ring_act[i], self._ring_joints[i] = (
                self._ring_T[j], self._ring_act[j], self._ring_joints[j],
            )  # fmt: skip
        self._ring_seq[i] = self.sequence
        t = time.time_ns()
        self.stats.on_send(self.sequence, t)
        if self._unanswered_since_ns is None:
            self._unanswered_since_ns = time.monotonic_ns()
        if not self.endpoint.send(u.pack()):
            self.stats.bump("tx_errors")

    def _receive(self) -> None:
        st = self.stats
        newest = None
        for data, _src, t_rx in self.endpoint.drain():
            v = itp_intake(st, data, itp.VStruct)
            if v is None:
                continue
            taken, self.v_last = itp_sequence(st, self.v_last, v.sequence)
            if not taken:
                continue
            st.on_receive(v.sequence, t_rx)
            st.on_reply(v.last_sequence, st.sent_time_ns(v.last_sequence), t_rx)
            newest = v
        foreign = self.endpoint.foreign
        if foreign:
            st.bump("rejected_foreign", foreign)
            self.endpoint.foreign = 0
        if newest is None:
            return
        self._last_rx_ns = time.monotonic_ns()
        self._unanswered_since_ns = None
        a = self.arm_index
        self.force_measured_n = np.array([newest.fx[a], newest.fy[a], newest.fz[a]]) / itp.MN_PER_N
        self.runlevel, self.jointflags = newest.runlevel, newest.jointflags
        self._adopt(newest.last_sequence)

    def _adopt(self, sequence: int) -> None:
        i = sequence % RING
        if self._ring_seq[i] != sequence:
            return  # acknowledges a packet older than the ring: nothing to show
        act = self._ring_act[i]
        # One u packet per loop tick: the setpoints it acknowledges are dt_s apart in the loop's own time,
        # whenever they were sent. (Dividing by the wall-clock gap between sends would turn a loop catching
        # up after a stall, two packets microseconds apart, into a velocity spike and a monitor e-stop.)
        ticks = sequence - self._meas_seq
        if self._meas_seq >= 0 and ticks > 0:
            self._meas_v = (act - self._meas) / (ticks * self.dt_s)
        self._meas, self._meas_seq = act.copy(), sequence
        self.joints = self._ring_joints[i]
        self.T_measured = self._ring_T[i].copy()
