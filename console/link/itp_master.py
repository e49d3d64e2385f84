"""A master behind the Raven II's ITP: the console acts as the ITP slave (``--master itp://HOST:PORT``).

The console listens on ``HOST:PORT`` (a Raven listens on 36000) for the ``u_struct`` packets of any ITP
master (a surgeon console, a haptic device driver) and integrates their increments into the handle pose, in
the master base frame, while surgeon_mode is 1 (pedal down; pedal up freezes the handle, as a Raven ignores
motion then). The joints the loop records come from a damped least-squares inverse kinematics of the
console's own master, seeded each tick; the handle pose itself is the integrated one, exactly.

Each tick that brought a packet is answered with one ``v_struct`` to its sender: the loop's feedback force
(millinewtons, master base frame), the runlevel (pedal down/up) and a flag per master joint at a limit.
Packets from a second address are ignored while the current master is alive. ITP has no echo, so no round
trip is measured on this side: only loss (sequence gaps) and the watchdog (no packet for ``WATCHDOG_S``).
"""

from __future__ import annotations

import time

import numpy as np

from console.config import WATCHDOG_S
from console.devices.master_reading import MasterReading
from console.kinematics import master as master_kin
from console.kinematics.se3 import log_so3
from console.link import itp
from console.link.client import CONNECT_WAIT_S
from console.link.endpoint import Endpoint, addr_str
from console.link.hold import HoldSwitch
from console.link.itp_pose import IncrementReceiver
from console.link.seq import itp_intake, itp_sequence
from console.link.stats import LinkStats
from console.plant.master import MasterState

_Q_LO = np.array([lo for lo, _ in master_kin.JOINT_LIMITS])
_Q_HI = np.array([hi for _, hi in master_kin.JOINT_LIMITS])
#: Velocity estimate's time constant: packets arrive in bunches (two in one tick, none the next).
VELOCITY_FILTER_S = 0.005


def master_ik(T_target: np.ndarray, q0: np.ndarray, iterations: int = 4, damping: float = 1e-6) -> np.ndarray:
    """Joints of the console's master that put the handle at ``T_target`` (nearest within the joint limits),
    by damped least-squares Newton steps on the body Jacobian from ``q0``."""
    q = np.array(q0, dtype=float)
    for _ in range(iterations):
        T, J = master_kin.forward_kinematics_and_jacobian(q)
        R = T[:3, :3]
        err = np.concatenate([R.T @ (T_target[:3, 3] - T[:3, 3]), log_so3(R.T @ T_target[:3, :3])])
        if float(err @ err) < 1e-18:
            break
        q = np.clip(q + np.linalg.solve(J.T @ J + damping * np.eye(6), J.T @ err), _Q_LO, _Q_HI)
    return q


class ItpMaster(HoldSwitch, MasterReading):
    kind = "itp"

    def __init__(
        self,
        host: str,
        port: int,
        *,
        dt_s: float = 1e-3,
        arm: int = 0,
        connect_wait_s: float = CONNECT_WAIT_S,
    ):
        super().__init__()
        if arm not in (0, 1):
            raise ValueError(f"ITP carries arms 0 and 1, got {arm}")
        self.url = f"itp://{host}:{port}"
        self.dt_s = dt_s
        self.arm_index = arm
        self.endpoint = Endpoint((host, port))
        self.stats = LinkStats()
        self.watchdog_ns = int(WATCHDOG_S * 1e9)
        self.receiver = IncrementReceiver(self.position_m, self.rotation)
        self.peer: tuple | None = None
        self.u_last = 0
        self.v_sequence = 0
        self.surgeon_mode = itp.SURGEON_DISENGAGED
        self.buttons = [0, 0]
        self._v_lin = np.zeros(3)
        self._hold_requested = False
        self._last_rx_ns: int | None = None
        self._was_ok = False
        self._lost_since_ns: int | None = None
        self._pending = False
        # A listening device cannot probe: wait briefly for a master that is already sending.
        deadline = time.monotonic() + connect_wait_s
        while time.monotonic() < deadline and not self._receive():
            time.sleep(0.001)

    @property
    def ok(self) -> bool:
        return self._last_rx_ns is not None and time.monotonic_ns() - self._last_rx_ns <= self.watchdog_ns

    @property
    def grasp_opening_m(self) -> float:
        return self.receiver.opening_m

    def velocity_m_per_s(self) -> np.ndarray:
        return self._v_lin.copy()

    def mapping_floats(self) -> tuple[np.ndarray, int, int]:
        """As the device's: the pose's top rows, then the filtered velocity (ITP carries no joint rates)."""
        return np.concatenate([self.T_base_handle[:3].ravel(), self._v_lin]), 0, 12

    def step(self, target_position_m, target_rotation, device_force_base_n, roll_torque_nm, dt_s) -> None:
        self._receive()
        got, self._pending = self._pending, False
        p_now = self.receiver.position_m
        alpha = dt_s / (dt_s + VELOCITY_FILTER_S)
        self._v_lin += alpha * ((p_now - self.T_base_handle[:3, 3]) / dt_s - self._v_lin)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.receiver.R, p_now
        q_prev = self.state.q_si
        q = master_ik(T, q_prev) if got else q_prev
        qd = self.state.qd_si + alpha * ((q - q_prev) / dt_s - self.state.qd_si)
        self.state = MasterState(q, qd)
        _, self.J_b = master_kin.forward_kinematics_and_jacobian(q)
        self.T_base_handle = T
        if got:
            self._reply(device_force_base_n, q)

    def _receive(self) -> bool:
        st = self.stats
        got = False
        silent = not self.ok
        for data, src, t_rx in self.endpoint.drain(only_peer=False):
            u = itp_intake(st, data, itp.UStruct, finite=True)
            if u is None:
                continue
            if src != self.peer:
                if self.peer is not None and not silent:
                    st.bump("rejected_foreign")
                    continue
                if self.peer is not None:
                    st.bump("peer_restarts")
                self.peer, self.u_last, silent = src, 0, False
                st.restart_receive()
            taken, self.u_last = itp_sequence(st, self.u_last, u.sequence)
            if not taken:
                continue
            st.on_receive(u.sequence, t_rx)
            self.surgeon_mode = u.surgeon_mode if not self._hold_requested else itp.SURGEON_DISENGAGED
            self.buttons = list(u.buttonstate)
            if not self._hold_requested:
                self.receiver.apply(u, self.arm_index)
            got = True
        if got:
            self._last_rx_ns = time.monotonic_ns()
            self._pending = True  # the next step answers it
        return got

    def _reply(self, force_base_n, q) -> None:
        self.v_sequence = (self.v_sequence + 1) & 0xFFFFFFFF or 1
        v = itp.VStruct(sequence=self.v_sequence, last_sequence=self.u_last)
        f = itp.force_mn(force_base_n)
        a = self.arm_index
        v.fx[a], v.fy[a], v.fz[a] = f
        engaged = self.surgeon_mode == itp.SURGEON_ENGAGED
        v.runlevel = itp.RL_PEDAL_DN if engaged else itp.RL_PEDAL_UP
        at_limit = (q <= _Q_LO + 1e-6) | (q >= _Q_HI - 1e-6)
        v.jointflags = sum(1 << i for i, flag in enumerate(at_limit) if flag)
        if self.endpoint.send(v.pack(), self.peer):
            self.stats.bump("tx")
        else:
            self.stats.bump("tx_errors")

    def link_health(self) -> dict:
        self._receive()  # judge the link by what has arrived, not by when the loop last read
        ok = self.ok
        if self._was_ok and not ok:
            self.stats.bump("watchdog_trips")
            self._lost_since_ns = time.monotonic_ns()
        self._was_ok = ok
        h = self.stats.summary(time.time_ns(), round_trip=False)
        age = None if self._last_rx_ns is None else (time.monotonic_ns() - self._last_rx_ns) * 1e-6
        h.update(status="ok" if ok else "lost", kind=self.kind, role="master", url=self.url,
                 local=addr_str(self.endpoint.address), peer=addr_str(self.peer),
                 arm=self.arm_index, surgeon_mode=self.surgeon_mode, last_rx_age_ms=age,
                 lost_since_ns=self._lost_since_ns, watchdog_ms=self.watchdog_ns * 1e-6)  # fmt: skip
        return h

    def close(self) -> None:
        self.endpoint.close()
