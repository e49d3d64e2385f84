"""The master device with the operator's hand on it: joint-space dynamics driven through the body Jacobian.

Each tick: forward kinematics and body Jacobian at the measured joints; the hand (an impedance tracking the
operator's intended handle pose) and the device's motors (the force feedback) each give a handle wrench,
mapped to joint torques by ``J_b^T``; the motors act only on the actuated joints, saturated; the hand's mass
is rigidly coupled to the handle (added inertia ``J^T M_h J``), so a heavy hand cannot make the coupling
unstable.

References: Cavusoglu 1997, section 3.2 (master kinematics); TELEOPERATION.md (``F_h = F_h* - Z_h x_m'``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from console.kinematics import master as master_kin
from console.plant import master as master_plant
from console.plant.master import MasterParams, MasterState


@dataclass(frozen=True)
class HandParams:
    """The operator's hand on the stylus (precision grip; mid-range literature values, see plant.operator)."""

    mass_kg: float = 0.3
    stiffness_n_per_m: float = 300.0
    damping_n_s_per_m: float = 4.0
    inertia_kg_m2: float = 2e-4
    rot_stiffness_nm_per_rad: float = 0.3
    rot_damping_nm_s_per_rad: float = 4e-3


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a 3x3 rotation matrix (axis times angle, angle in [0, pi])."""
    cos = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    angle = math.acos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * w
    if angle > math.pi - 1e-6:
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
        k = int(np.argmax(np.diag(R)))
        axis = R[:, k] + np.eye(3)[k]
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * math.sin(angle)) * w


class MasterArm:
    """Stateful wrapper (owned by the loop) around the pure master plant and kinematics."""

    def __init__(self, params: MasterParams | None = None, hand: HandParams | None = None, q0=None):
        self.params = params or MasterParams()
        self.hand = hand or HandParams()
        self.state: MasterState = master_plant.init(self.params, q0)
        self.limits = np.asarray([lim[1] for lim in master_kin.JOINT_LIMITS])
        self.torque_limit = np.asarray(self.params.torque_limit_si)
        self.hand_inertia = np.diag([self.hand.mass_kg] * 3 + [self.hand.inertia_kg_m2] * 3)
        self.T_base_handle, self.J_b = master_kin.forward_kinematics_and_jacobian(self.state.q_si)
        self.saturated = np.zeros(6, dtype=bool)
        self._motion_cache: tuple | None = None
        self.hand_force_base_n = np.zeros(3)
        # Parameter arrays converted once: the plant's pure step converts them every call (~50 us).
        p = self.params
        self._mask = master_plant.actuated_mask(p.actuated_joints, 6)
        self._inertia = np.diag(np.asarray(p.inertia_si, dtype=float))
        self._damping_dt = np.diag(np.asarray(p.damping_si, dtype=float))
        self._q_min = np.asarray(p.q_min_si, dtype=float)
        self._q_max = np.asarray(p.q_max_si, dtype=float)
        self._k_stop = np.asarray(p.stop_stiffness_si, dtype=float)
        self._b_stop = np.asarray(p.stop_damping_si, dtype=float)
        # Per joint, as floats, for the element-wise part of the step (numpy costs more on 6 elements).
        self._joints = tuple(
            zip(
                self._mask.tolist(), self.torque_limit.tolist(), self._q_min.tolist(), self._q_max.tolist(),
                self._k_stop.tolist(), self._b_stop.tolist(), strict=True,
            )
        )  # fmt: skip

    # measurements ---------------------------------------------------------------------------------------
    @property
    def position_m(self) -> np.ndarray:
        return self.T_base_handle[:3, 3]

    @property
    def rotation(self) -> np.ndarray:
        return self.T_base_handle[:3, :3]

    def twist_body(self) -> np.ndarray:
        return self._motion()[0].copy()

    def velocity_m_per_s(self) -> np.ndarray:
        """Handle linear velocity in the base frame."""
        return self._motion()[1].copy()

    def _motion(self) -> tuple[np.ndarray, np.ndarray]:
        """Body twist and base-frame velocity, computed once per state: the loop reads them several
        times a tick. Keyed on the identity of the state, Jacobian and pose (each step replaces them)."""
        qd, J, T = self.state.qd_si, self.J_b, self.T_base_handle
        cached = self._motion_cache
        if cached is None or cached[0] is not qd or cached[1] is not J or cached[2] is not T:
            twist = J @ qd
            cached = self._motion_cache = (qd, J, T, twist, T[:3, :3] @ twist[:3])
        return cached[3], cached[4]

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
        R = self.rotation
        twist, velocity = self._motion()
        h = self.hand
        f_hand = h.stiffness_n_per_m * (target_position_m - self.position_m) - h.damping_n_s_per_m * velocity
        m_hand_body = h.rot_stiffness_nm_per_rad * log_so3(R.T @ target_rotation) - (
            h.rot_damping_nm_s_per_rad * twist[3:]
        )
        wrench_hand = np.concatenate([R.T @ f_hand, m_hand_body])
        tau_h = self.J_b.T @ wrench_hand
        # The stylus roll m5 turns about the handle's own axis: its motor renders the roll torque directly.
        wrench_dev = np.concatenate([R.T @ device_force_base_n, np.zeros(3)])
        tau_m = self.J_b.T @ wrench_dev
        tau_m[5] += roll_torque_nm
        self.state, self.saturated = self._plant_step(tau_h, tau_m, dt_s)
        self.hand_force_base_n = f_hand

    def _plant_step(self, tau_h: np.ndarray, tau_cmd: np.ndarray, dt_s: float):
        """:func:`console.plant.master.step` with the hand's inertia added, parameters pre-converted.

        Same equations (tests check it against the pure step): gravity-compensated motor torque on the
        actuated joints, saturated; soft stops; semi-implicit Euler with the damping implicit.
        """
        p = self.params
        q, qd = self.state
        tau_g = master_plant.gravity_torque(p.gravity, q)
        gain = p.gravity_compensation_gain
        tau, saturated = [], []
        for (actuated, limit, q_min, q_max, k, b), qi, qdi, th, tc, tg in zip(
            self._joints,
            q.tolist(),
            qd.tolist(),
            tau_h.tolist(),
            tau_cmd.tolist(),
            tau_g.tolist(),
            strict=True,
        ):
            wanted = tc - gain * tg if actuated else 0.0
            a = -limit if wanted < -limit else wanted  # np.clip: NaN passes
            a = limit if a > limit else a
            over, under = qi - q_max, q_min - qi
            stop = (min(-k * over - b * qdi, 0.0) if over > 0 else 0.0) + (
                max(k * under - b * qdi, 0.0) if under > 0 else 0.0
            )
            tau.append(th + a + tg + stop)
            saturated.append(a != wanted and actuated)
        tau = np.array(tau)
        m_full = self._inertia + self.J_b.T @ self.hand_inertia @ self.J_b
        qd_new = np.linalg.solve(m_full + dt_s * self._damping_dt, m_full @ qd + dt_s * tau)
        q_new = q + dt_s * qd_new
        self.T_base_handle, self.J_b = master_kin.forward_kinematics_and_jacobian(q_new)
        return MasterState(q_new, qd_new), np.array(saturated)
