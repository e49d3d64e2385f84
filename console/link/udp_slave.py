"""A slave device behind the UDP link: a :class:`~console.devices.slave_command.SlaveCommand` whose device is
remote.

The inverse kinematics stays local (``solve``); ``step`` sends the supervisor's actuator setpoint and takes
the measured actuators from the telemetry, from which the local parallel-stage forward kinematics gives the
measured pose, exactly as the in-process model does with its own sensors.

Engagement never makes the tool jump. The device starts disabled (holding where it stands), and disables
itself when commands stop for the watchdog period; the console sends ENABLE only while the link is up and
the setpoint it would send puts the tool tip where the device measures it (:data:`CAPTURE_TIP_M`,
:data:`CAPTURE_ROT_RAD`) with the lead screws and the wrist pitch close (:data:`CAPTURE_TOL`). The two
rolls are compared through the tip's orientation only: near the straight wrist the tool roll and the wrist
roll are redundant, and the inverse kinematics may split them differently than the arm stands. Whatever
difference the capture tolerates is then taken up at :data:`RAMP_RATE`, never as a step: the setpoint sent
starts at the measured actuators and slews to the loop's. Otherwise the console keeps sending HOLD, and
``link_health()`` says so (``captured`` false, the errors in ``capture_error``).
"""

from __future__ import annotations

import numpy as np

from console.devices.slave_command import SlaveCommand
from console.kinematics import slave as slave_kin
from console.kinematics.limits import WorkspaceError
from console.kinematics.se3 import log_so3
from console.link import wire
from console.link.client import CONNECT_WAIT_S, LinkClient
from console.link.udp_device import UdpDeviceMixin
from console.link.wire import DeviceState, MsgType

#: Largest setpoint-to-measured differences at which the console enables the device: lead screws (m), tool
#: roll (not compared), wrist pitch, wrist roll (not compared; rad). A servo's tracking error is well
#: inside; a device that restarted elsewhere, or a setpoint that moved while the link was down, is not.
CAPTURE_TOL = np.array([0.002, 0.002, 0.002, np.inf, 0.1, np.inf])
#: ... and between the tool tip the setpoint gives and the measured one.
CAPTURE_TIP_M = 0.002
CAPTURE_ROT_RAD = 0.1
#: After an ENABLE the setpoint slews from the measured actuators to the loop's at most this fast (m/s for
#: the lead screws, rad/s for the rolls and the pitch): well below the speed limits the supervisor enforces.
RAMP_RATE = np.array([0.01, 0.01, 0.01, 1.0, 1.0, 1.0])


class UdpSlave(UdpDeviceMixin, SlaveCommand):
    ROLE = "slave"

    kind = "udp"

    def __init__(
        self,
        host: str,
        port: int,
        *,
        dt_s: float,
        T_home: np.ndarray,
        gripper_home_m: float = 0.004,
        bind: tuple[str, int] | None = None,
        connect_wait_s: float = CONNECT_WAIT_S,
        key: bytes | None = None,
    ):
        SlaveCommand.__init__(self, dt_s, T_home, gripper_home_m)
        self.url = f"udp://{host}:{port}"
        self._link = LinkClient((host, port), MsgType.SLAVE_STATE, bind=bind, kind=self.kind, key=key)
        self._hold_requested = False
        self._link.wait_first(lambda: self._link.send(MsgType.HOLD), connect_wait_s)
        self._adopt(self._link.last)

    def reset(self) -> None:
        super().reset()
        self._meas = np.array(self.actuators_setpoint)
        self._meas_v = np.zeros(6)
        self.device_state = DeviceState.DISABLED
        self.device_faults = 0
        self.force_measured_n = np.zeros(3)
        self.captured = False
        self.capture_error: dict = {}
        self._ramp: np.ndarray | None = None

    # the loop's interface -----------------------------------------------------------------------------
    @property
    def actuators_measured(self) -> list[float]:
        return [float(v) for v in self._meas]

    def actuator_velocity(self) -> np.ndarray:
        return self._meas_v.copy()

    def step(self) -> None:
        self._adopt(self._link.poll())
        link = self._link
        if not link.ok:
            link.send(MsgType.HOLD)  # also the probe that finds the device again
            return
        if self._hold_requested:
            link.send(MsgType.HOLD)
        elif self.device_state != DeviceState.ENABLED:
            if self._capture():
                self._ramp = self._meas.copy()
                link.send(MsgType.ENABLE)
            else:
                link.send(MsgType.HOLD)
        else:
            self.captured = True
            link.send(MsgType.SLAVE_SETPOINT, (*self._setpoint_to_send(), self.setpoint.gripper_opening_m))

    def _setpoint_to_send(self) -> np.ndarray:
        target = np.asarray(self.target, dtype=float)[:6]
        if self._ramp is None:
            return target
        step = RAMP_RATE * self.dt_s
        self._ramp = self._ramp + np.clip(target - self._ramp, -step, step)
        if np.all(np.abs(self._ramp - target) <= 1e-12):
            self._ramp = None
        return target if self._ramp is None else self._ramp

    def _capture(self) -> bool:
        """Would the setpoint leave the tool where the device has it? (Only while it is not enabled.)"""
        target = np.asarray(self.target, dtype=float)[:6]
        err = np.abs(target - self._meas)
        try:
            j = slave_kin.parallel_forward_kinematics(
                target, self.geometry, self.joints, self.joints.gripper_opening_m
            )
            T = slave_kin.forward_kinematics(j, self.geometry)
            tip_m = float(np.linalg.norm(T[:3, 3] - self.T_measured[:3, 3]))
            rot_rad = float(np.linalg.norm(log_so3(self.T_measured[:3, :3].T @ T[:3, :3])))
        except WorkspaceError:
            tip_m = rot_rad = float("inf")
        self.capture_error = {"actuators": [float(v) for v in err], "tip_m": tip_m, "rotation_rad": rot_rad}
        self.captured = bool(
            np.all(err <= CAPTURE_TOL) and tip_m <= CAPTURE_TIP_M and rot_rad <= CAPTURE_ROT_RAD
        )
        return self.captured

    def _health_extra(self) -> dict:
        return {
            "captured": self.captured,
            "capture_error": self.capture_error,
            "ramping": self._ramp is not None,
        }

    def close(self) -> None:
        self._link.close()

    # telemetry ----------------------------------------------------------------------------------------
    def _adopt(self, d: wire.Datagram | None) -> None:
        if d is None:
            return
        v = d.values
        self._meas = np.array(v[0:6])
        self._meas_v = np.array(v[6:12])
        gripper = float(v[12])
        self.force_measured_n = np.array(v[13:16])
        self.device_faults, self.device_state = int(v[16]), int(v[17])
        try:
            self.joints = slave_kin.parallel_forward_kinematics(
                self._meas, self.geometry, self.joints, gripper
            )
            self.T_measured = slave_kin.forward_kinematics(self.joints, self.geometry)
        except WorkspaceError:
            pass  # outside the modelled range: keep the last measured pose, as the in-process model does
