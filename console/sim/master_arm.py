"""The master device with the operator's hand on it: joint-space dynamics driven through the body Jacobian.

Each tick: forward kinematics and body Jacobian at the measured joints; the hand (an impedance tracking the
operator's intended handle pose) and the device's motors (the force feedback) each give a handle wrench,
mapped to joint torques by ``J_b^T``; the motors act only on the actuated joints, saturated; the hand's mass
is rigidly coupled to the handle (added inertia ``J^T M_h J``), so a heavy hand cannot make the coupling
unstable.

The step runs on Python floats: on 3- and 6-element vectors each numpy call costs more than the arithmetic
it does. The measured state is still published as arrays (``state``, ``T_base_handle``, ``J_b``, ...),
built from the floats when first read; an assigned array (a device link's measurement) is read back into
floats by the next step.

References: Cavusoglu 1997, section 3.2 (master kinematics); TELEOPERATION.md (``F_h = F_h* - Z_h x_m'``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from console.kinematics import master as master_kin
from console.kinematics.master_jacobian import (
    body_twist_floats,
    joint_torque_floats,
    reflected_inertia_floats,
)
from console.plant import master as master_plant
from console.plant._spd6 import solve_spd6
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
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"log_so3: shape should be (3, 3), got {R.shape}")
    return np.array(log_so3_floats(*R.ravel().tolist()))


def log_so3_floats(r00, r01, r02, r10, r11, r12, r20, r21, r22) -> tuple[float, float, float]:
    """:func:`log_so3` of a rotation given row-major as nine floats."""
    cos = max(-1.0, min(1.0, 0.5 * (r00 + r11 + r22 - 1.0)))
    angle = math.acos(cos)
    if angle < 1e-6:
        return 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    if angle > math.pi - 1e-6:
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part, the column of
        # R + I with the largest diagonal entry (the first of equals, as np.argmax).
        if r00 >= r11 and r00 >= r22:
            x, y, z = r00 + 1.0, r10, r20
        elif r11 >= r22:
            x, y, z = r01, r11 + 1.0, r21
        else:
            x, y, z = r02, r12, r22 + 1.0
        norm = math.sqrt(x * x + y * y + z * z)
        return angle * x / norm, angle * y / norm, angle * z / norm
    k = angle / (2.0 * math.sin(angle))
    return k * (r21 - r12), k * (r02 - r20), k * (r10 - r01)


def _floats(v) -> list:
    """A small array (or nested sequence) as Python numbers in lists: numpy scalars compute slowly."""
    if type(v) is np.ndarray:
        return v.tolist()
    return np.asarray(v, dtype=float).tolist()


#: Entries of ``J_b`` that are zero in every configuration (the float products leave them out).
_JACOBIAN_ZEROS = ((2, 3), (2, 4), (2, 5), (3, 1), (4, 1), (4, 4), (5, 0), (5, 1), (5, 2), (5, 3), (5, 5))


class MasterArm:
    """Stateful wrapper (owned by the loop) around the pure master plant and kinematics.

    Each measured quantity lives as floats, as the published array, or both; a step or an assignment
    replaces one form and drops the other, which is rebuilt from it on first use.
    """

    _q: list[float] | None = None  # joints and rates, floats
    _qd: list[float] | None = None
    _state: MasterState | None = None
    _R: tuple[float, ...] | None = None  # R_base_handle row-major and the handle position, floats
    _p: tuple[float, ...] | None = None
    _T: np.ndarray | None = None
    _cols: tuple[tuple[float, ...], ...] | None = None  # J_b by columns, floats
    _J: np.ndarray | None = None
    _twist: tuple[float, ...] | None = None  # body twist and base-frame velocity of the current state
    _vel: tuple[float, ...] | None = None
    _saturated_flags: list[bool] | None = None
    _saturated: np.ndarray | None = None
    _f_hand: tuple[float, ...] | None = None
    _hand_force: np.ndarray | None = None
    _hand_src: HandParams | None = None  # the hand whose parameters _hand holds as floats
    _lhs_dt: float | None = None

    def __init__(self, params: MasterParams | None = None, hand: HandParams | None = None, q0=None):
        self.params = params or MasterParams()
        self.hand = hand or HandParams()
        self.state = master_plant.init(self.params, q0)
        self.limits = np.asarray([lim[1] for lim in master_kin.JOINT_LIMITS])
        self.torque_limit = np.asarray(self.params.torque_limit_si)
        # The hand's inertia at the handle, for inspection: the step takes its mass and inertia from ``hand``.
        self.hand_inertia = np.diag([self.hand.mass_kg] * 3 + [self.hand.inertia_kg_m2] * 3)
        self._set_kinematics(master_kin.pose_and_jacobian_floats(self._joint_floats()[0]))
        self.saturated = np.zeros(6, dtype=bool)
        self.hand_force_base_n = np.zeros(3)
        # Parameters converted once: the plant's pure step converts them every call (~50 us).
        p = self.params
        mask = master_plant.actuated_mask(p.actuated_joints, 6).tolist()
        self._mass_diag = [float(x) for x in p.inertia_si]
        self._damping_diag = [float(x) for x in p.damping_si]
        # Per joint, for the element-wise part of the step.
        self._joints = tuple(
            zip(
                mask, _floats(self.torque_limit), _floats(p.q_min_si), _floats(p.q_max_si),
                _floats(p.stop_stiffness_si), _floats(p.stop_damping_si), self._mass_diag, strict=True,
            )
        )  # fmt: skip

    # measurements ---------------------------------------------------------------------------------------
    @property
    def state(self) -> MasterState:
        s = self._state
        if s is None:
            s = self._state = MasterState(np.array(self._q), np.array(self._qd))
        return s

    @state.setter
    def state(self, value: MasterState) -> None:
        self._state, self._q, self._twist = value, None, None

    @property
    def T_base_handle(self) -> np.ndarray:
        T = self._T
        if T is None:
            T = self._T = master_kin.pose_matrix(self._R, self._p)
        return T

    @T_base_handle.setter
    def T_base_handle(self, value: np.ndarray) -> None:
        self._T, self._R, self._twist = value, None, None

    @property
    def J_b(self) -> np.ndarray:
        J = self._J
        if J is None:
            J = self._J = master_kin.jacobian_matrix(self._cols)
        return J

    @J_b.setter
    def J_b(self, value: np.ndarray) -> None:
        self._J, self._cols, self._twist = value, None, None

    @property
    def saturated(self) -> np.ndarray:
        s = self._saturated
        if s is None:
            s = self._saturated = np.array(self._saturated_flags, dtype=bool)
        return s

    @saturated.setter
    def saturated(self, value: np.ndarray) -> None:
        self._saturated = value

    @property
    def hand_force_base_n(self) -> np.ndarray:
        f = self._hand_force
        if f is None:
            f = self._hand_force = np.array(self._f_hand)
        return f

    @hand_force_base_n.setter
    def hand_force_base_n(self, value: np.ndarray) -> None:
        self._hand_force = value

    @property
    def position_m(self) -> np.ndarray:
        return self.T_base_handle[:3, 3]

    @property
    def rotation(self) -> np.ndarray:
        return self.T_base_handle[:3, :3]

    def twist_body(self) -> np.ndarray:
        return np.array(self._motion()[0])

    def velocity_m_per_s(self) -> np.ndarray:
        """Handle linear velocity in the base frame."""
        return np.array(self._motion()[1])

    def _joint_floats(self) -> tuple[list[float], list[float]]:
        if self._q is None:
            s = self._state
            self._q, self._qd = _floats(s.q_si), _floats(s.qd_si)
        return self._q, self._qd

    def _pose_floats(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if self._R is None:
            r0, r1, r2, _ = np.asarray(self._T, dtype=float).tolist()
            self._R, self._p = (*r0[:3], *r1[:3], *r2[:3]), (r0[3], r1[3], r2[3])
        return self._R, self._p

    def _jacobian_floats(self) -> tuple[tuple[float, ...], ...]:
        if self._cols is None:
            cols = tuple(zip(*np.asarray(self._J, dtype=float).tolist(), strict=True))
            if any(cols[j][i] != 0.0 for j, i in _JACOBIAN_ZEROS):
                raise ValueError("J_b of a MasterArm must be the master's body Jacobian (its zeros)")
            self._cols = cols
        return self._cols

    def _set_kinematics(self, kinematics: tuple) -> None:
        self._R, self._p, self._cols = kinematics
        self._T = self._J = self._twist = None

    def _motion(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Body twist ``J_b qd`` and base-frame velocity, floats, computed once per state: the loop reads
        them several times a tick (the mapping, then the hand's damping in the next step)."""
        if self._twist is None:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._pose_floats()[0]
            self._twist = t = body_twist_floats(self._jacobian_floats(), self._joint_floats()[1])
            self._vel = (
                r00 * t[0] + r01 * t[1] + r02 * t[2],
                r10 * t[0] + r11 * t[1] + r12 * t[2],
                r20 * t[0] + r21 * t[1] + r22 * t[2],
            )
        return self._twist, self._vel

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
        (r00, r01, r02, r10, r11, r12, r20, r21, r22), (px, py, pz) = self._pose_floats()
        twist, (vx, vy, vz) = self._motion()
        cols = self._jacobian_floats()
        k_h, b_h, kr, br = self._hand_floats()[:4]
        tx, ty, tz = _floats(target_position_m)
        fx, fy, fz = k_h * (tx - px) - b_h * vx, k_h * (ty - py) - b_h * vy, k_h * (tz - pz) - b_h * vz
        # Orientation error R^T R_target, in the handle frame.
        (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = _floats(target_rotation)
        ex, ey, ez = log_so3_floats(
            r00 * g00 + r10 * g10 + r20 * g20,
            r00 * g01 + r10 * g11 + r20 * g21,
            r00 * g02 + r10 * g12 + r20 * g22,
            r01 * g00 + r11 * g10 + r21 * g20,
            r01 * g01 + r11 * g11 + r21 * g21,
            r01 * g02 + r11 * g12 + r21 * g22,
            r02 * g00 + r12 * g10 + r22 * g20,
            r02 * g01 + r12 * g11 + r22 * g21,
            r02 * g02 + r12 * g12 + r22 * g22,
        )
        wrench_hand = (
            r00 * fx + r10 * fy + r20 * fz,
            r01 * fx + r11 * fy + r21 * fz,
            r02 * fx + r12 * fy + r22 * fz,
            kr * ex - br * twist[3],
            kr * ey - br * twist[4],
            kr * ez - br * twist[5],
        )
        tau_h = joint_torque_floats(cols, wrench_hand)
        # The motors push on the handle point only; the stylus roll m5 turns about the handle's own axis,
        # so its motor renders the roll torque directly.
        dx, dy, dz = _floats(device_force_base_n)
        wrench_device = (
            r00 * dx + r10 * dy + r20 * dz,
            r01 * dx + r11 * dy + r21 * dz,
            r02 * dx + r12 * dy + r22 * dz,
            0.0,
            0.0,
            0.0,
        )
        tau_m = list(joint_torque_floats(cols, wrench_device))
        tau_m[5] += float(roll_torque_nm)
        self._advance(tau_h, tau_m, float(dt_s))
        self._f_hand, self._hand_force = (fx, fy, fz), None

    def _plant_step(self, tau_h: np.ndarray, tau_cmd: np.ndarray, dt_s: float):
        """The step of :meth:`_advance` on arrays: returns the new state and the saturation flags (and
        leaves the arm there)."""
        self._advance(_floats(tau_h), _floats(tau_cmd), float(dt_s))
        return self.state, self.saturated

    def _advance(self, tau_h: list[float], tau_cmd: list[float], dt_s: float) -> None:
        """:func:`console.plant.master.step` with the hand's inertia added, parameters pre-converted.

        Same equations (tests check it against the pure step): gravity-compensated motor torque on the
        actuated joints, saturated; soft stops; semi-implicit Euler with the damping implicit,
        ``(M + dt B) qd' = M qd + dt tau`` with ``M = M_joints + J_b^T M_h J_b`` (Cavusoglu 1997, section 3.2,
        for ``J_b``).
        """
        p = self.params
        q, qd = self._joint_floats()
        cols = self._jacobian_floats()
        if p.gravity is None:
            tau_g = (0.0,) * 6
        else:
            tau_g = (*master_plant.gravity_torque_floats(p.gravity, q[0], q[1], q[2]), 0.0, 0.0, 0.0)
        gain = float(p.gravity_compensation_gain)
        # M qd = M_joints qd + J^T M_h (J qd): the twist is at hand, the full matrix product is not needed.
        mh, ih = self._hand_floats()[4:]
        t0, t1, t2, t3, t4, t5 = self._motion()[0]
        reflected = joint_torque_floats(cols, (mh * t0, mh * t1, mh * t2, ih * t3, ih * t4, ih * t5))
        rhs, saturated = [], []
        for (actuated, limit, q_min, q_max, k, b, m), qi, qdi, th, tc, tg, r in zip(
            self._joints, q, qd, tau_h, tau_cmd, tau_g, reflected, strict=True
        ):
            if actuated:
                wanted = tc - gain * tg
                a = -limit if wanted < -limit else wanted  # np.clip: NaN passes, and is flagged
                a = limit if a > limit else a
                saturated.append(a != wanted)
            else:
                a = 0.0
                saturated.append(False)
            if q_min <= qi <= q_max:  # inside the range (the usual case): the stops are idle
                stop = 0.0
            else:
                over, under = qi - q_max, q_min - qi
                stop = (min(-k * over - b * qdi, 0.0) if over > 0 else 0.0) + (
                    max(k * under - b * qdi, 0.0) if under > 0 else 0.0
                )
            rhs.append(m * qdi + r + dt_s * (th + a + tg + stop))
        lhs = reflected_inertia_floats(cols, mh, ih, self._lhs_diagonal(dt_s))
        qd_new = solve_spd6(lhs, rhs)
        if qd_new is None:  # not positive definite (a massless joint): the general solver decides
            qd_new = self._solve_general(lhs, rhs)
        q_new = [qi + dt_s * vi for qi, vi in zip(q, qd_new, strict=True)]
        kinematics = master_kin.pose_and_jacobian_floats(q_new)  # raises before any state changes
        self._state, self._q, self._qd = None, q_new, list(qd_new)
        self._set_kinematics(kinematics)
        self._saturated_flags, self._saturated = saturated, None

    def _hand_floats(self) -> tuple[float, ...]:
        """The hand's impedance and inertia as floats, converted again only when ``hand`` is replaced."""
        h = self.hand
        if self._hand_src is not h:
            self._hand_src = h
            self._hand = tuple(
                float(x)
                for x in (
                    h.stiffness_n_per_m,
                    h.damping_n_s_per_m,
                    h.rot_stiffness_nm_per_rad,
                    h.rot_damping_nm_s_per_rad,
                    h.mass_kg,
                    h.inertia_kg_m2,
                )
            )
        return self._hand

    def _lhs_diagonal(self, dt_s: float) -> list[float]:
        """``M_joints + dt B``, the diagonal the step's matrix adds to the reflected inertia (per ``dt``)."""
        if self._lhs_dt != dt_s:
            self._lhs_dt = dt_s
            self._lhs_diag = [m + dt_s * b for m, b in zip(self._mass_diag, self._damping_diag, strict=True)]
        return self._lhs_diag

    @staticmethod
    def _solve_general(lower: list[float], rhs: list[float]) -> list[float]:
        A = np.zeros((6, 6))
        A[np.tril_indices(6)] = lower
        A = A + np.tril(A, -1).T
        return np.linalg.solve(A, np.array(rhs)).tolist()
