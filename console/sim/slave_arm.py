"""The slave robot below its Cartesian setpoint: inverse kinematics, joint servos, actuators, sensing.

Each tick the commanded tool-tip pose goes through the closed-form inverse kinematics to actuator setpoints;
the gross stage's lead screws and the tool roll are servoed by PID loops with anti-windup and a dead-band
against backlash (section 4.2), measured on the load side; the wrist and gripper go through the hydraulic
lines (delay of eq. 4.1 and the tube-bladder lag). The measured actuator values give the measured pose by
the numerical parallel-stage forward kinematics, seeded from the previous solution.

A setpoint outside the workspace is not applied: the last reachable setpoint is held and the violated limit
is reported (the monitor turns it into an event).

References: Cavusoglu 1997, chapter 3 (kinematics) and chapter 4 (low-level control).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from console.kinematics import slave as slave_kin
from console.kinematics.limits import WorkspaceError
from console.plant import hydraulics, leadscrew, pid
from console.plant.leadscrew import LeadScrewInputs, LeadScrewParams
from console.plant.pid import PIDParams

_R = 2e-3 / (2 * math.pi)  # m of carriage per motor rad (2 mm lead)


def default_servo() -> PIDParams:
    """Lead-screw and roll servos: ~15 Hz closed loop on the ~100 kg reflected motor inertia.

    Gains are motor torque per unit load error (N m/m for the screws, N m/rad for the roll); the dead-band
    of 40 um (a little under half the 0.1 mm backlash) stops the hunting inside the gap.
    """
    return PIDParams(
        kp=(300.0, 300.0, 300.0, 0.2),
        ki=(1500.0, 1500.0, 1500.0, 0.5),
        kd=(4.5, 4.5, 4.5, 0.01),
        derivative_filter_s=0.002,
        output_min_si=-0.1,
        output_max_si=0.1,
        integrator_limit_si=0.05,
        deadband_si=(4e-5, 4e-5, 4e-5, math.radians(0.2)),
    )


@dataclass
class SlaveArm:
    dt_s: float
    T_home: np.ndarray
    gripper_home_m: float = 0.004
    geometry: slave_kin.SlaveGeometry = field(default_factory=slave_kin.default_slave_geometry)
    screw_params: LeadScrewParams = field(default_factory=LeadScrewParams)
    servo: PIDParams = field(default_factory=default_servo)
    hydraulic_params: hydraulics.HydraulicParams = field(default_factory=hydraulics.HydraulicParams)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        j = slave_kin.inverse_kinematics(self.T_home, self.geometry, self.gripper_home_m)
        self.setpoint = j
        self.joints = j
        a = j.actuators
        self.screws = leadscrew.init(self.screw_params, np.array([a.t_p3_m, a.l1_m, a.l2_m, a.t_p6_rad]))
        self.servo_state = pid.init(self.screws.x_load_si)
        self.hydro = hydraulics.init(
            self.hydraulic_params, self.dt_s, np.array([a.t_s5_rad, a.t_s6_rad, j.gripper_opening_m])
        )
        self.T_setpoint = np.array(self.T_home, dtype=float)
        self.T_measured = slave_kin.forward_kinematics(j, self.geometry)
        self.limit: str | None = None
        self.target = np.array(self.actuators_setpoint)
        self._hydro_rate = np.zeros(2)
        self._no_load = np.zeros(4)  # no external force on the screws' loads (read only, shared by ticks)
        self._no_load.flags.writeable = False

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

    def apply(self, actuators_setpoint: np.ndarray) -> None:
        """The actuator targets the servos track (the safety monitor's, possibly clamped or held)."""
        self.target = np.asarray(actuators_setpoint, dtype=float)

    def actuator_velocity(self) -> np.ndarray:
        return np.concatenate((self.screws.v_load_si, self._hydro_rate))

    def step(self) -> None:
        target = self.target
        self.servo_state, out = pid.step(
            self.servo, self.servo_state, target[:4], self.screws.x_load_si, self.dt_s
        )
        self.screws, _ = leadscrew.step(
            self.screw_params, self.screws, LeadScrewInputs(out.u_si, self._no_load), self.dt_s
        )
        wrist_cmd = np.array([target[4], target[5], self.setpoint.gripper_opening_m])
        before = self.hydro.position_si
        self.hydro, hout = hydraulics.step(self.hydraulic_params, self.hydro, wrist_cmd, self.dt_s)
        self._hydro_rate = (hout.position_si[:2] - before[:2]) / self.dt_s
        x = self.screws.x_load_si.tolist()
        y = hout.position_si.tolist()
        try:
            self.joints = slave_kin.parallel_forward_kinematics(
                (x[0], x[1], x[2], x[3], y[0], y[1]), self.geometry, self.joints, y[2]
            )
            self.T_measured = slave_kin.forward_kinematics(self.joints, self.geometry)
        except WorkspaceError:
            pass  # a transient outside the modelled range keeps the last measured pose

    @property
    def actuators_measured(self) -> list[float]:
        return self.screws.x_load_si.tolist() + self.hydro.position_si[:2].tolist()

    @property
    def actuators_setpoint(self) -> list[float]:
        return [float(v) for v in self.setpoint.actuators]
