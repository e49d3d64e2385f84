"""The master device with the operator's hand on it: joint-space dynamics driven through the body Jacobian.

Each tick: forward kinematics and body Jacobian at the measured joints; the hand (an impedance tracking the
operator's intended handle pose) and the device's motors (the force feedback) each give a handle wrench,
mapped to joint torques by ``J_b^T``; the motors act only on the actuated joints, saturated; the hand's mass
is rigidly coupled to the handle (added inertia ``J^T M_h J``), so a heavy hand cannot make the coupling
unstable.

The step is one compiled kernel (:mod:`console.devices.master_kernel`) on one float array holding the whole
measured state: on 3- and 6-element vectors each numpy call costs more than the arithmetic it does. The
state is published as read-only views of that array (``state``, ``T_base_handle``, ``J_b``, ...), which a
step replaces with a new one; an assigned array (a device link's measurement) is copied into a new state.

References: Cavusoglu 1997, section 3.2 (master kinematics); TELEOPERATION.md (``F_h = F_h* - Z_h x_m'``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from console._jit import kernel_array
from console.devices import master_kernel as mk
from console.devices.master_reading import MasterReading
from console.kinematics import master as master_kin
from console.plant import master as master_plant
from console.plant.master import MasterParams


@dataclass(frozen=True)
class HandParams:
    """The operator's hand on the stylus (precision grip; mid-range literature values, see plant.operator)."""

    mass_kg: float = 0.3
    stiffness_n_per_m: float = 300.0
    damping_n_s_per_m: float = 4.0
    inertia_kg_m2: float = 2e-4
    rot_stiffness_nm_per_rad: float = 0.3
    rot_damping_nm_s_per_rad: float = 4e-3


class MasterArm(MasterReading):
    """The simulated master: :class:`~console.devices.master_reading.MasterReading` advanced by the master's
    kernel (:mod:`console.devices.master_kernel`), each step replacing the state array with a new one."""

    def __init__(self, params: MasterParams | None = None, hand: HandParams | None = None, q0=None):
        self.params = params or MasterParams()
        self.hand = hand or HandParams()
        self.limits = np.asarray([lim[1] for lim in master_kin.JOINT_LIMITS])
        self.torque_limit = np.asarray(self.params.torque_limit_si)
        # The hand's inertia at the handle, for inspection: the step takes its mass and inertia from ``hand``.
        self.hand_inertia = np.diag([self.hand.mass_kg] * 3 + [self.hand.inertia_kg_m2] * 3)
        super().__init__(master_plant.init(self.params, q0).q_si)
        # Parameters converted once: the plant's pure step converts them every call (~50 us).
        p = self.params
        consts = self._consts
        consts[mk.ACTUATED : mk.HAND] = np.array(  # the table's rows in the order of their offsets
            [master_plant.actuated_mask(p.actuated_joints, 6), self.torque_limit, p.q_min_si, p.q_max_si,
             p.stop_stiffness_si, p.stop_damping_si, p.inertia_si, p.damping_si],
            dtype=float,
        ).ravel()  # fmt: skip
        if p.gravity is not None:
            g = p.gravity
            consts[mk.GRAVITY : mk.GRAVITY + 6] = (*g.gravity_m_per_s2, g.arm_moment_kg_m, g.slider_mass_kg,
                                                   g.slider_com_m)  # fmt: skip
        consts[mk.GAIN] = p.gravity_compensation_gain
        # Compiled (or loaded from the cache) now, not in the loop's first tick.
        mk.step(self._x, np.zeros(3), np.eye(3), np.zeros(3), 0.0, 1e-3, self._hand_consts())

    # dynamics -------------------------------------------------------------------------------------------
    def step(
        self,
        target_position_m: np.ndarray,
        target_rotation: np.ndarray,
        device_force_base_n: np.ndarray,
        roll_torque_nm: float,
        dt_s: float,
    ) -> None:
        """Advance one sample: hand wrench toward the target, motor wrench = the force feedback."""
        x = mk.step(
            self._x, kernel_array(target_position_m, (3,), "target_position_m"),
            kernel_array(target_rotation, (3, 3), "target_rotation"),
            kernel_array(device_force_base_n, (3,), "device_force_base_n"), float(roll_torque_nm),
            float(dt_s), self._hand_consts(),
        )  # fmt: skip
        self._finish(x, float(dt_s))

    def _plant_step(self, tau_h: np.ndarray, tau_cmd: np.ndarray, dt_s: float):
        """The joint-space part of :meth:`step` from joint torques: returns the new state and the saturation
        flags (and leaves the arm there)."""
        th = tuple(float(v) for v in np.asarray(tau_h, dtype=float))
        tc = tuple(float(v) for v in np.asarray(tau_cmd, dtype=float))
        self._finish(mk.dynamics(self._x, th, tc, float(dt_s), self._hand_consts()), float(dt_s))
        return self.state, self.saturated

    def _finish(self, x: np.ndarray, dt_s: float) -> None:
        """Take the kernel's new state, or solve what it could not / raise before anything changes."""
        if x[mk.STATUS] == mk.NOT_POSITIVE_DEFINITE:  # a massless joint: the general solver decides
            qd_new = self._solve_general(x[mk.LHS : mk.RHS], x[mk.RHS : mk.STATUS])  # or raises
            # This rare path runs the kernel's Python source (it calls the compiled kinematics): compiling a
            # signature of its own here would stall the loop for a second.
            getattr(mk.advance, "py_func", mk.advance)(x, tuple(qd_new.tolist()), dt_s, self._consts)
        if x[mk.STATUS] == mk.NOT_FINITE:
            master_kin.pose_and_jacobian_floats(x[mk.RHS : mk.STATUS].tolist())  # raises, naming the joint
        self._x, self._views = x, {}

    def _hand_consts(self) -> np.ndarray:
        """The constants, the hand's impedance and inertia written again only when ``hand`` is replaced."""
        h = self.hand
        if getattr(self, "_hand_src", None) is not h:
            self._hand_src = h
            self._consts[mk.HAND : mk.HAND + 6] = (
                h.stiffness_n_per_m, h.damping_n_s_per_m, h.rot_stiffness_nm_per_rad,
                h.rot_damping_nm_s_per_rad, h.mass_kg, h.inertia_kg_m2,
            )  # fmt: skip
        return self._consts

    @staticmethod
    def _solve_general(lower: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        A = np.zeros((6, 6))
        A[np.tril_indices(6)] = lower
        A = A + np.tril(A, -1).T
        return np.linalg.solve(A, rhs)
