"""A master device behind the UDP link: a :class:`~console.devices.master_reading.MasterReading` that its
telemetry fills.

``step`` sends the force feedback (handle force in the master base frame and the stylus roll torque) and
takes the measured joints from the telemetry; the local forward kinematics and body Jacobian give the handle
pose and velocity from them, as the in-process model does.

The operator's intended handle pose (the loop's master target) is forwarded as an emulator-only HAND_TARGET
whenever it changes (and every :data:`HAND_REFRESH_NS`), so the emulator's simulated hand follows the
console's gizmo; a real device ignores it, its hand is real. The force output is enabled whenever the link
is up: the loop itself zeroes the force while it holds, so re-enabling cannot kick the handle.
"""

from __future__ import annotations

import time

import numpy as np

from console.devices.master_reading import MasterReading
from console.kinematics import master as master_kin
from console.kinematics.se3 import quat_wxyz
from console.link import wire
from console.link.client import CONNECT_WAIT_S, LinkClient
from console.link.udp_device import UdpDeviceMixin
from console.link.wire import DeviceState, MsgType
from console.plant.master import MasterState

#: The hand target is re-sent this often even when unchanged (a lost datagram must not leave it stale).
HAND_REFRESH_NS = 100_000_000


class UdpMaster(UdpDeviceMixin, MasterReading):
    ROLE = "master"

    kind = "udp"

    def __init__(
        self,
        host: str,
        port: int,
        *,
        bind: tuple[str, int] | None = None,
        connect_wait_s: float = CONNECT_WAIT_S,
        forward_hand: bool = True,
        key: bytes | None = None,
    ):
        super().__init__()
        self.url = f"udp://{host}:{port}"
        self.forward_hand = forward_hand
        self.device_state = DeviceState.DISABLED
        self.device_faults = 0
        self._hold_requested = False
        self._hand_sent: tuple | None = None
        self._hand_sent_ns = 0
        self._link = LinkClient((host, port), MsgType.MASTER_STATE, bind=bind, kind=self.kind, key=key)
        self._link.wait_first(lambda: self._link.send(MsgType.HOLD), connect_wait_s)
        self._adopt(self._link.last)

    def step(self, target_position_m, target_rotation, device_force_base_n, roll_torque_nm, dt_s) -> None:
        self._adopt(self._link.poll())
        link = self._link
        if not link.ok:
            link.send(MsgType.HOLD)  # also the probe that finds the device again
            return
        if self.forward_hand:
            self._send_hand(target_position_m, target_rotation)
        if self._hold_requested:
            link.send(MsgType.HOLD)
        elif self.device_state != DeviceState.ENABLED:
            link.send(MsgType.ENABLE)
        else:
            f = np.asarray(device_force_base_n, dtype=float)
            link.send(MsgType.MASTER_COMMAND, (f[0], f[1], f[2], float(roll_torque_nm)))

    def _send_hand(self, p, R) -> None:
        hand = (*(float(v) for v in p), *(float(v) for v in quat_wxyz(R)))
        now = time.monotonic_ns()
        if hand != self._hand_sent or now - self._hand_sent_ns >= HAND_REFRESH_NS:
            self._link.send(MsgType.HAND_TARGET, hand)
            self._hand_sent, self._hand_sent_ns = hand, now

    def close(self) -> None:
        self._link.close()

    def _adopt(self, d: wire.Datagram | None) -> None:
        if d is None:
            return
        v = d.values
        q, qd = np.array(v[0:6]), np.array(v[6:12])
        self.state = MasterState(q, qd)
        self.T_base_handle, self.J_b = master_kin.forward_kinematics_and_jacobian(q)
        self.hand_force_base_n = np.array(v[12:15])
        self.device_faults, self.device_state = int(v[15]), int(v[16])
        bits = int(v[17])
        self.saturated = np.array([bool(bits >> i & 1) for i in range(6)])
