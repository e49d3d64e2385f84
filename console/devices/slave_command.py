"""The slave's command side, which every slave device shares: the tool-tip setpoint through the closed-form
inverse kinematics to actuator setpoints, the supervisor's actuator targets, and the measured pose.

The simulated arm (:class:`console.devices.slave_arm.SlaveArm`) adds its servos, lead screws, hydraulic lines
and sensing below this; a device behind a link (:mod:`console.link`) adds its wire protocol instead. Neither
is the other: a linked slave has no simulated plant in it.

A setpoint outside the workspace is not applied: the last reachable setpoint is held and the violated limit
is reported (the monitor turns it into an event).

References: Cavusoglu 1997, chapter 3 (kinematics).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from console._jit import kernel_array
from console.kinematics import slave as slave_kin
from console.kinematics.limits import WorkspaceError


@dataclass
class SlaveCommand:
    """The command side of a slave: ``setpoint`` (IK of the tool-tip setpoint), ``target`` (the supervisor's
    actuators, what the device tracks), ``joints`` and ``T_measured`` (what the device measures; at home
    after :meth:`reset`, the device's own step updates them)."""

    dt_s: float
    T_home: np.ndarray
    gripper_home_m: float = 0.004
    geometry: slave_kin.SlaveGeometry = field(default_factory=slave_kin.default_slave_geometry)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Setpoint, targets and measured pose at home."""
        j = slave_kin.inverse_kinematics(self.T_home, self.geometry, self.gripper_home_m)
        self.setpoint = j
        self.joints = j
        self.T_setpoint = np.array(self.T_home, dtype=float)
        self.T_measured = slave_kin.forward_kinematics(j, self.geometry)
        self.limit: str | None = None
        self.target = np.array(self.actuators_setpoint)

    def solve(self, T_setpoint: np.ndarray, gripper_m: float) -> str | None:
        """Inverse kinematics of a tool-tip setpoint into :attr:`setpoint`; the violated limit's name (and the
        old setpoint kept) if it is unreachable."""
        try:
            self.setpoint = slave_kin.inverse_kinematics(T_setpoint, self.geometry, gripper_m, self.setpoint)
            self.T_setpoint = T_setpoint
            self.limit = None
        except WorkspaceError as exc:
            self.limit = exc.limit
        return self.limit

    def apply(self, actuators_setpoint: np.ndarray | Sequence[float]) -> None:
        """The actuator targets the device tracks (the safety monitor's, maybe clamped or held): six values,
        as :attr:`actuators_setpoint`; anything else is refused and the targets stay."""
        self.target = six_actuators(actuators_setpoint)

    @property
    def actuators_setpoint(self) -> list[float]:
        return list(map(float, self.setpoint.actuators))


def six_actuators(values) -> np.ndarray:
    """Six actuator values as the servo kernel takes them (:func:`console._jit.kernel_array`)."""
    return kernel_array(values, (6,), "actuator targets: six values (t_p3, l1, l2, t_p6, t_s5, t_s6)")
