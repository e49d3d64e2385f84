"""A slave device behind the UDP link: the loop's :class:`~console.sim.slave_arm.SlaveArm`, remote.

The inverse kinematics stays local (``solve``); ``step`` sends the supervisor's actuator setpoint and takes
the measured actuators from the telemetry, from which the local parallel-stage forward kinematics gives the
measured pose, exactly as the in-process model does with its own sensors.

Engagement never makes the robot jump. The device starts disabled (holding where it stands), and disables
itself when commands stop for the watchdog period; the console sends ENABLE only while the link is up and
the setpoint it would send is within :data:`CAPTURE_TOL` of what the device measures. Otherwise it keeps
sending HOLD, and ``link_health()`` says so (``captured`` false, the distance in ``capture_error``).
"""

from __future__ import annotations

import numpy as np

from console.kinematics import slave as slave_kin
from console.kinematics.limits import WorkspaceError
from console.link import wire
from console.link.client import CONNECT_WAIT_S, LinkClient
from console.link.wire import DeviceState, Fault, MsgType
from console.sim.slave_arm import SlaveArm

#: Largest setpoint-to-measured distance at which the console enables the device: lead screws (m), tool
#: roll, wrist pitch and roll (rad). A servo's tracking error is well inside; a device that restarted
#: elsewhere, or a setpoint that moved while the link was down, is not.
CAPTURE_TOL = np.array([0.002, 0.002, 0.002, 0.1, 0.1, 0.1])


class UdpSlave(SlaveArm):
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
    ):
        SlaveArm.__init__(self, dt_s, T_home, gripper_home_m)
        self.url = f"udp://{host}:{port}"
        self._link = LinkClient((host, port), MsgType.SLAVE_STATE, bind=bind, kind=self.kind)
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
        self.capture_error = np.zeros(6)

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
        self.capture_error = np.abs(np.asarray(self.target, dtype=float)[:6] - self._meas)
        if self._hold_requested:
            link.send(MsgType.HOLD)
        elif self.device_state != DeviceState.ENABLED:
            link.send(MsgType.ENABLE if self.captured else MsgType.HOLD)
        else:
            link.send(MsgType.SLAVE_SETPOINT, (*self.target[:6], self.setpoint.gripper_opening_m))

    @property
    def captured(self) -> bool:
        return bool(np.all(self.capture_error <= CAPTURE_TOL))

    def enable(self) -> None:
        """Allow the device to be enabled again (it still waits for the link and the capture)."""
        self._hold_requested = False

    def hold(self) -> None:
        """Keep the device holding until :meth:`enable`."""
        self._hold_requested = True

    def link_health(self) -> dict:
        return self._link.health(
            {
                "role": "slave",
                "url": self.url,
                "device_state": DeviceState(self.device_state).name.lower(),
                "device_faults": Fault.names(self.device_faults),
                "captured": self.captured,
                "capture_error": [float(v) for v in self.capture_error],
            }
        )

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
