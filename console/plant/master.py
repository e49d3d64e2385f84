"""Master device in joint space: ``M q'' + B q' = tau_h + tau_m + tau_g + tau_stop``, per joint.

The master (report section 2, figs. 2.2-2.3) is an Immersion Impulse Engine 3000 style force-reflecting
joystick, a two-axis gimbal (m0, m1) carrying a shaft that slides through the gimbal centre (m2) and
twists (m3), with two added joints (m4, m5) and a stylus. All six joints are measured; four are actuated:
the three translational feedback axes and one roll axis (the torque that matters while driving a needle).
The joint kinematics live in ``console.kinematics.master``, whose ``ACTUATED_JOINTS`` and ``JOINT_LIMITS``
are authoritative: this module takes both as parameters and defaults to them (falling back to
``(0, 1, 2, 3)`` and its own limits only if that module is absent).

Model, per joint ``i`` (generalized units: N m and rad for revolute joints, N and m for the prismatic m2):

* diagonal inertia ``M_i`` and viscous damping ``B_i`` (the report gives no numbers: the defaults are
  chosen for a capstan-driven desktop haptic device, an apparent mass of ~0.15 kg and ~0.5 N s/m at the
  handle, h = 0.17 m from the gimbal centre, and a light wrist and stylus);
* motor torque ``tau_m`` only on the actuated joints, clipped to ``+-torque_limit`` (~9 N at the handle on
  the translational axes, 50 mN m on the wrist joints);
* gravity ``tau_g`` of the arm (:class:`ArmGravity`) and an optional feed-forward compensation
  ``gain * (-tau_g)`` added to the motor command before saturation;
* joint limits as soft stops, a spring-damper outside ``[q_min, q_max]`` that only pushes back.

The step is the exact zero-order-hold solution of the diagonal mass-damper (the free response decays with
``M_i / B_i`` exactly); the stops and gravity are evaluated at the start of the sample (stable for
``k_stop dt^2 / M << 1``; the defaults give < 0.03 at 1 ms). When the operator's hand is coupled to the
handle, its Cartesian mass reflected to the joints (``J^T M_h J``, a full matrix) is passed in
``added_inertia_si`` and the step becomes semi-implicit Euler on the full inertia.

References: Cavusoglu (1997) chapter 2 (master description), section 3.2 (joints), TELEOPERATION.md
(``M_m x_m'' + B_m x_m' = F_h - F_m``, here with the motor torque's sign folded into ``tau_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from console.plant._integrate import mass_damper_zoh

N_JOINTS = 6
#: Fallback actuated set: the three translational feedback axes and the roll joint.
DEFAULT_ACTUATED_JOINTS = (0, 1, 2, 3)


#: Fallback joint limits (rad; m2 in m), used only without ``console.kinematics.master``.
_FALLBACK_LIMITS = ((-0.45, 0.45), (-0.45, 0.45), (-0.075, 0.075), (-1.57, 1.57), (-1.2, 1.2), (-3.14, 3.14))


def default_actuated_joints() -> tuple[int, ...]:
    """``console.kinematics.master.ACTUATED_JOINTS`` when it exists, else ``DEFAULT_ACTUATED_JOINTS``."""
    try:
        from console.kinematics.master import ACTUATED_JOINTS
    except ImportError:
        return DEFAULT_ACTUATED_JOINTS
    return tuple(int(i) for i in ACTUATED_JOINTS)


def _default_limits() -> tuple[tuple[float, float], ...]:
    try:
        from console.kinematics.master import JOINT_LIMITS
    except ImportError:
        return _FALLBACK_LIMITS
    return tuple((float(lo), float(hi)) for lo, hi in JOINT_LIMITS)


def default_q_min() -> tuple[float, ...]:
    """Lower joint limits, from ``console.kinematics.master.JOINT_LIMITS`` when it exists."""
    return tuple(lo for lo, _ in _default_limits())


def default_q_max() -> tuple[float, ...]:
    """Upper joint limits, from ``console.kinematics.master.JOINT_LIMITS`` when it exists."""
    return tuple(hi for _, hi in _default_limits())


@dataclass(frozen=True)
class ArmGravity:
    """Gravity torque of the gimbal arm; the wrist and stylus (m3-m5) are taken as balanced.

    With the joint twists of section 3.2 the shaft points along ``u = (-c1 s0, -s1, c0 c1)`` in the master
    base frame (the position column of eq. (3.41) with ``w = 0``). The gimbal-side parts contribute the
    moment ``arm_moment_kg_m`` (sum of mass times centre-to-COM distance along ``u``); the shaft of mass
    ``slider_mass_kg`` has its COM at ``slider_com_m + q2`` along ``u``. With ``g`` the gravity vector,
    ``V = -(arm_moment + m_s (r_s + q2)) g.u`` and ``tau_g = -dV/dq``. The base frame's z is up
    (``console.kinematics.master``), so the upright shaft is an inverted pendulum on m0, m1 and falls
    along m2 unless compensated.
    """

    gravity_m_per_s2: tuple[float, float, float] = (0.0, 0.0, -9.81)
    arm_moment_kg_m: float = 0.01
    slider_mass_kg: float = 0.08
    slider_com_m: float = 0.10


@dataclass(frozen=True)
class MasterParams:
    """Joint-space parameters, one entry per joint m0..m5.

    Units: revolute joints kg m^2, N m s/rad, N m, rad; the prismatic m2 kg, N s/m, N, m.

    Each field may also be an array broadcasting against ``(*batch, n_joints)`` for parameter sweeps.
    """

    inertia_si: tuple[float, ...] = (4.3e-3, 4.3e-3, 0.15, 2.0e-5, 1.0e-5, 5.0e-6)
    damping_si: tuple[float, ...] = (1.45e-2, 1.45e-2, 0.5, 2.0e-4, 1.0e-4, 5.0e-5)
    #: Per-joint limit; only the actuated joints' entries are used.
    torque_limit_si: tuple[float, ...] = (1.5, 1.5, 9.0, 0.05, 0.05, 0.05)
    actuated_joints: tuple[int, ...] = field(default_factory=default_actuated_joints)
    q_min_si: tuple[float, ...] = field(default_factory=default_q_min)
    q_max_si: tuple[float, ...] = field(default_factory=default_q_max)
    stop_stiffness_si: tuple[float, ...] = (20.0, 20.0, 2000.0, 0.5, 0.25, 0.125)
    stop_damping_si: tuple[float, ...] = (0.5, 0.5, 30.0, 5.0e-3, 2.5e-3, 1.25e-3)
    #: Arm gravity model; ``None`` for a gravity-free device (or a 1-DOF use of this model).
    gravity: ArmGravity | None = ArmGravity()
    #: Fraction of the modelled gravity torque the motors cancel (0: none, 1: exact).
    gravity_compensation_gain: float = 1.0


class MasterState(NamedTuple):
    q_si: np.ndarray  # (*batch, n) joint positions
    qd_si: np.ndarray  # (*batch, n) joint velocities


class MasterInputs(NamedTuple):
    tau_h_si: np.ndarray  # (*batch, n) operator torque at the joints, e.g. J^T F_h
    tau_m_cmd_si: np.ndarray  # (*batch, n) motor torque command; entries of passive joints are ignored
    added_inertia_si: np.ndarray | None = None  # (*batch, n, n) inertia coupled to the joints (hand)


class MasterOutput(NamedTuple):
    tau_motor_si: np.ndarray  # (*batch, n) motor torque applied (masked, compensated, saturated)
    saturated: np.ndarray  # (*batch, n) bool: the motor torque was clipped
    tau_gravity_si: np.ndarray  # (*batch, n) gravity torque on the joints
    tau_stop_si: np.ndarray  # (*batch, n) soft-stop torque
    qdd_si: np.ndarray  # (*batch, n) mean acceleration over the sample


class JointTorques(NamedTuple):
    tau_si: np.ndarray  # (*batch, n) torques to command: actuated joints only, within the limits
    saturated: np.ndarray  # (*batch, n) bool: the request exceeded the joint's limit
    requested_si: np.ndarray  # (*batch, n) J^T F before masking and saturation


def actuated_mask(actuated_joints: tuple[int, ...], n_joints: int) -> np.ndarray:
    """Boolean mask of length ``n_joints``, true on the actuated joints."""
    idx = np.asarray(actuated_joints, dtype=int)
    if idx.size and (idx.min() < 0 or idx.max() >= n_joints):
        raise ValueError(f"actuated joints {actuated_joints} out of range for {n_joints} joints")
    mask = np.zeros(n_joints, dtype=bool)
    mask[idx] = True
    return mask


def init(
    params: MasterParams, q_si: np.ndarray | None = None, batch_shape: tuple[int, ...] = ()
) -> MasterState:
    """At rest at ``q_si`` (default: zero configuration), broadcast to ``(*batch_shape, n)``."""
    n = np.broadcast_shapes(np.shape(params.inertia_si))[-1]
    q = np.zeros(n) if q_si is None else np.asarray(q_si, dtype=float)
    q = np.broadcast_to(q, np.broadcast_shapes(q.shape, (*batch_shape, n))).copy()
    return MasterState(q, np.zeros_like(q))


def gravity_torque(gravity: ArmGravity | None, q_si: np.ndarray) -> np.ndarray:
    """Gravity torque ``-dV/dq`` of :class:`ArmGravity` at ``q_si`` (``(*batch, n)``, ``n >= 3``)."""
    q = np.asarray(q_si, dtype=float)
    tau = np.zeros_like(q)
    if gravity is None:
        return tau
    if q.shape[-1] < 3:
        raise ValueError("the arm gravity model needs joints m0, m1, m2")
    if q.ndim == 1:
        tau[:3] = gravity_torque_floats(gravity, *q[:3].tolist())
        return tau
    gx, gy, gz = gravity.gravity_m_per_s2
    s0, c0, s1, c1 = np.sin(q[..., 0]), np.cos(q[..., 0]), np.sin(q[..., 1]), np.cos(q[..., 1])
    # g.u, g.du/dq0, g.du/dq1 with u = (-c1 s0, -s1, c0 c1)
    g_u = -c1 * s0 * gx - s1 * gy + c0 * c1 * gz
    g_du0 = -c1 * c0 * gx - c1 * s0 * gz
    g_du1 = s1 * s0 * gx - c1 * gy - s1 * c0 * gz
    moment = gravity.arm_moment_kg_m + gravity.slider_mass_kg * (gravity.slider_com_m + q[..., 2])
    tau[..., 0] = moment * g_du0
    tau[..., 1] = moment * g_du1
    tau[..., 2] = gravity.slider_mass_kg * g_u
    return tau


def gravity_torque_floats(gravity: ArmGravity, q0: float, q1: float, q2: float) -> tuple[float, float, float]:
    """:func:`gravity_torque` of one arm on joints m0, m1, m2 in Python floats (m3-m5 get none).

    The loop evaluates it every tick; the same expressions on floats cost less than on 0-d arrays.
    """
    gx, gy, gz = gravity.gravity_m_per_s2
    return gravity_terms(
        gx, gy, gz, gravity.arm_moment_kg_m, gravity.slider_mass_kg, gravity.slider_com_m, q0, q1, q2
    )


def gravity_terms(gx, gy, gz, arm_moment_kg_m, slider_mass_kg, slider_com_m, q0, q1, q2):
    """:func:`gravity_torque_floats` with the :class:`ArmGravity` fields as floats (a compiled kernel's)."""
    s0, c0, s1, c1 = math.sin(q0), math.cos(q0), math.sin(q1), math.cos(q1)
    moment = arm_moment_kg_m + slider_mass_kg * (slider_com_m + q2)
    return (
        moment * (-c1 * c0 * gx - c1 * s0 * gz),
        moment * (s1 * s0 * gx - c1 * gy - s1 * c0 * gz),
        slider_mass_kg * (-c1 * s0 * gx - s1 * gy + c0 * c1 * gz),
    )


def soft_stop_torque(params: MasterParams, q_si: np.ndarray, qd_si: np.ndarray) -> np.ndarray:
    """Spring-damper outside ``[q_min, q_max]``; it pushes back towards the range and never pulls."""
    q_min, q_max = np.asarray(params.q_min_si, dtype=float), np.asarray(params.q_max_si, dtype=float)
    k, b = np.asarray(params.stop_stiffness_si, dtype=float), np.asarray(params.stop_damping_si, dtype=float)
    over = q_si - q_max
    under = q_min - q_si
    upper = np.where(over > 0, np.minimum(-k * over - b * qd_si, 0.0), 0.0)
    lower = np.where(under > 0, np.maximum(k * under - b * qd_si, 0.0), 0.0)
    return upper + lower


def motor_torque(
    params: MasterParams, q_si: np.ndarray, tau_cmd_si: np.ndarray, tau_gravity_si: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Applied motor torque and saturation flags: command plus gravity compensation, masked, clipped.

    ``tau_gravity_si`` saves recomputing :func:`gravity_torque` at ``q_si`` when the caller has it.
    """
    tau_cmd = np.asarray(tau_cmd_si, dtype=float)
    mask = actuated_mask(params.actuated_joints, tau_cmd.shape[-1])
    tau_g = gravity_torque(params.gravity, q_si) if tau_gravity_si is None else tau_gravity_si
    wanted = tau_cmd - params.gravity_compensation_gain * tau_g
    wanted = np.where(mask, wanted, 0.0)
    limit = np.asarray(params.torque_limit_si, dtype=float)
    applied = np.clip(wanted, -limit, limit)
    return applied, (applied != wanted) & mask


def step(
    params: MasterParams, state: MasterState, inputs: MasterInputs, dt_s: float
) -> tuple[MasterState, MasterOutput]:
    """Advance the joints by one sample with the torques held (see module docstring)."""
    q, qd = state.q_si, state.qd_si
    if q.shape != qd.shape:
        raise ValueError(f"q shape {q.shape} != qd shape {qd.shape}")
    tau_g = gravity_torque(params.gravity, q)
    tau_motor, saturated = motor_torque(params, q, inputs.tau_m_cmd_si, tau_g)
    tau_stop = soft_stop_torque(params, q, qd)
    tau = np.asarray(inputs.tau_h_si, dtype=float) + tau_motor + tau_g + tau_stop
    inertia = np.broadcast_to(np.asarray(params.inertia_si, dtype=float), q.shape)
    damping = np.broadcast_to(np.asarray(params.damping_si, dtype=float), q.shape)
    if inputs.added_inertia_si is None:
        q_new, qd_new = mass_damper_zoh(q, qd, tau, inertia, damping, dt_s)
    else:
        m_diag = np.eye(q.shape[-1]) * inertia[..., None, :]
        m_full = m_diag + np.asarray(inputs.added_inertia_si, dtype=float)
        lhs = m_full + dt_s * np.eye(q.shape[-1]) * damping[..., None, :]
        rhs = (m_full @ qd[..., None])[..., 0] + dt_s * tau
        qd_new = np.linalg.solve(lhs, rhs[..., None])[..., 0]
        q_new = q + dt_s * qd_new
    out = MasterOutput(tau_motor, saturated, tau_g, tau_stop, (qd_new - qd) / dt_s)
    return MasterState(q_new, qd_new), out


def wrench_to_joint_torque(
    jacobian_body: np.ndarray,
    wrench_body: np.ndarray,
    actuated_joints: tuple[int, ...],
    torque_limit_si: np.ndarray | tuple[float, ...],
    mode: Literal["clip", "scale"] = "clip",
) -> JointTorques:
    """Joint torques ``J_b^T F_b`` for a handle wrench, masked to the actuated joints and saturated.

    ``jacobian_body``: ``(*batch, 6, n)`` body Jacobian, rows in twist order ``(v, omega)``;
    ``wrench_body``: ``(*batch, 6)`` as ``(force, moment)`` in the handle frame (a spatial Jacobian with a
    spatial wrench gives the same torques). The passive joints cannot render their share of ``J^T F``, so
    the handle feels a different wrench there; ``requested_si`` keeps the full request for inspection.
    ``mode="clip"`` clips each joint; ``mode="scale"`` scales all actuated torques by one factor so the
    direction of the torque vector is kept. ``saturated`` flags the joints whose request exceeded its limit.
    """
    J = np.asarray(jacobian_body, dtype=float)
    F = np.asarray(wrench_body, dtype=float)
    if J.shape[-2] != 6 or F.shape[-1] != 6:
        raise ValueError(f"Shape should be (*, 6, n) and (*, 6), got {J.shape} and {F.shape}")
    requested = np.einsum("...ij,...i->...j", J, F)
    mask = actuated_mask(actuated_joints, J.shape[-1])
    limit = np.broadcast_to(np.asarray(torque_limit_si, dtype=float), requested.shape)
    masked = np.where(mask, requested, 0.0)
    saturated = (np.abs(masked) > limit) & mask
    if mode == "clip":
        tau = np.clip(masked, -limit, limit)
    elif mode == "scale":
        ratio = np.divide(limit, np.abs(masked), out=np.ones_like(masked), where=saturated)
        tau = masked * ratio.min(axis=-1, keepdims=True)
    else:
        raise ValueError(f"mode must be 'clip' or 'scale', got {mode!r}")
    return JointTorques(tau, saturated, requested)
