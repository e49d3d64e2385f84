"""One tick of the master device with the operator's hand on it, as one compiled kernel.

:class:`console.devices.master_arm.MasterArm` keeps its measured state in arrays and hands them to
:func:`step`: the hand's wrench toward the intended pose, the motors' wrench (the force feedback), both
through ``J_b^T``; the joint-space step ``(M + dt B) qd' = M qd + dt tau`` with the hand's inertia reflected
(``M = M_joints + J_b^T M_h J_b``), solved by Cholesky; then the forward kinematics and body Jacobian of the
new joints. The pieces are the float functions of :mod:`console.kinematics.master`,
:mod:`console.kinematics.master_jacobian`, :mod:`console.plant._spd6` and :mod:`console.plant.master`,
compiled here as they are, so the kernel computes the numbers they compute.

References: Cavusoglu 1997, section 3.2 (master kinematics); TELEOPERATION.md (``F_h = F_h* - Z_h x_m'``).
"""

from __future__ import annotations

import math

from console._jit import kernel
from console.kinematics import master as master_kin
from console.kinematics import master_jacobian as mj
from console.kinematics.se3 import log_so3_floats
from console.plant import master as master_plant
from console.plant._spd6 import solve_spd6

#: The arm's state is one float array, the kernel's input and its (new) output; its slots:
Q, QD, T, J, TWIST, VEL, F_HAND, SATURATED, LHS, RHS, STATUS, STATE_SIZE = (
    0, 6, 12, 28, 64, 70, 73, 76, 82, 103, 109, 110
)  # fmt: skip
#: ``state[STATUS]``: the state is the step's result.
OK = 0.0
#: The step's matrix is not positive definite: ``LHS`` (lower triangle) and ``RHS`` hold the system for a
#: general solver; the other slots are the input's.
NOT_POSITIVE_DEFINITE = 1.0
#: The new joints are not finite: ``RHS`` holds them, the other slots are the input's.
NOT_FINITE = 2.0
#: The constants :func:`step` takes, one float array. First a per-joint table, six entries from each of
#: these offsets: actuated (1.0) or not, torque limit, joint range, soft-stop stiffness and damping, joint
#: mass and damping (the fields of :class:`console.plant.master.MasterParams`).
ACTUATED, TORQUE_LIMIT, Q_MIN, Q_MAX, STOP_STIFFNESS, STOP_DAMPING, MASS, DAMPING = range(0, 48, 6)
#: ``consts[HAND:HAND + 6]``: stiffness, damping, rotational stiffness and damping, mass, inertia;
#: ``consts[GRAVITY:GRAVITY + 6]``: gx, gy, gz, arm moment, slider mass, slider COM (zeros for none); then
#: the gravity compensation's gain and the geometry's h and w.
HAND, GRAVITY, GAIN, H, W, CONSTS_SIZE = 48, 54, 60, 61, 62, 63


_log_so3 = kernel(log_so3_floats)
_terms = kernel(master_kin._terms)
_sincos = kernel(master_kin._sincos)
_columns_of = kernel(master_kin._jacobian_columns)
_twist = kernel(mj.body_twist_floats)
_torque = kernel(mj.joint_torque_floats)
_inertia = kernel(mj.reflected_inertia_floats)
_solve = kernel(solve_spd6)
_gravity = kernel(master_plant.gravity_terms)


@kernel
def _columns(x):
    """The six columns ``(v, omega)`` of the Jacobian in ``x[J:J + 36]`` (row-major), as tuples."""
    return (
        (x[J + 0], x[J + 6], x[J + 12], x[J + 18], x[J + 24], x[J + 30]),
        (x[J + 1], x[J + 7], x[J + 13], x[J + 19], x[J + 25], x[J + 31]),
        (x[J + 2], x[J + 8], x[J + 14], x[J + 20], x[J + 26], x[J + 32]),
        (x[J + 3], x[J + 9], x[J + 15], x[J + 21], x[J + 27], x[J + 33]),
        (x[J + 4], x[J + 10], x[J + 16], x[J + 22], x[J + 28], x[J + 34]),
        (x[J + 5], x[J + 11], x[J + 17], x[J + 23], x[J + 29], x[J + 35]),
    )


@kernel
def motion(x):
    """Fill ``x``'s body twist ``J_b qd`` and the handle's base-frame velocity ``R v_b`` (in place)."""
    t = _twist(_columns(x), (x[QD], x[QD + 1], x[QD + 2], x[QD + 3], x[QD + 4], x[QD + 5]))
    for i in range(6):
        x[TWIST + i] = t[i]
    for i in range(3):
        r = T + 4 * i
        x[VEL + i] = x[r] * t[0] + x[r + 1] * t[1] + x[r + 2] * t[2]


@kernel
def kinematics(x, consts):
    """Fill ``x``'s pose ``T_base_handle`` and Jacobian ``J_b`` from its joints (finite), then its motion."""
    q = x[Q : Q + 6]
    s, c = _sincos((q[0], q[1], q[2], q[3], q[4], q[5]))
    _, b, R, p = _terms(s, c, q[2], consts[H], consts[W])
    cols = _columns_of(b, R, p, c[5], s[5], consts[W])
    for i in range(3):
        for j in range(3):
            x[T + 4 * i + j] = R[3 * i + j]
        x[T + 4 * i + 3] = p[i]
        x[T + 12 + i] = 0.0
    x[T + 15] = 1.0
    for j in range(6):
        col = cols[j]
        for i in range(6):
            x[J + 6 * i + j] = col[i]
    motion(x)


@kernel
def step(x, target_p, target_R, f_dev, roll_nm, dt_s, consts):
    """One sample of the master with the hand on it: a new state array from the state ``x``.

    ``target_p``/``target_R``: the hand's intended handle pose (base frame); ``f_dev``: the force the
    motors render at the handle (base frame, N); ``roll_nm``: the stylus roll motor's torque; ``consts``:
    see :data:`HAND`. The result's ``STATUS`` slot says whether it holds the next state.
    """
    r00, r01, r02, px = x[T], x[T + 1], x[T + 2], x[T + 3]
    r10, r11, r12, py = x[T + 4], x[T + 5], x[T + 6], x[T + 7]
    r20, r21, r22, pz = x[T + 8], x[T + 9], x[T + 10], x[T + 11]
    vx, vy, vz = x[VEL], x[VEL + 1], x[VEL + 2]
    cols = _columns(x)
    k_h, b_h, kr, br = consts[HAND], consts[HAND + 1], consts[HAND + 2], consts[HAND + 3]
    fx = k_h * (target_p[0] - px) - b_h * vx
    fy = k_h * (target_p[1] - py) - b_h * vy
    fz = k_h * (target_p[2] - pz) - b_h * vz
    g = target_R
    # Orientation error R^T R_target, in the handle frame.
    ex, ey, ez = _log_so3(
        r00 * g[0, 0] + r10 * g[1, 0] + r20 * g[2, 0],
        r00 * g[0, 1] + r10 * g[1, 1] + r20 * g[2, 1],
        r00 * g[0, 2] + r10 * g[1, 2] + r20 * g[2, 2],
        r01 * g[0, 0] + r11 * g[1, 0] + r21 * g[2, 0],
        r01 * g[0, 1] + r11 * g[1, 1] + r21 * g[2, 1],
        r01 * g[0, 2] + r11 * g[1, 2] + r21 * g[2, 2],
        r02 * g[0, 0] + r12 * g[1, 0] + r22 * g[2, 0],
        r02 * g[0, 1] + r12 * g[1, 1] + r22 * g[2, 1],
        r02 * g[0, 2] + r12 * g[1, 2] + r22 * g[2, 2],
    )
    w = TWIST
    tau_h = _torque(
        cols,
        (
            r00 * fx + r10 * fy + r20 * fz,
            r01 * fx + r11 * fy + r21 * fz,
            r02 * fx + r12 * fy + r22 * fz,
            kr * ex - br * x[w + 3],
            kr * ey - br * x[w + 4],
            kr * ez - br * x[w + 5],
        ),
    )
    # The motors push on the handle point only; the stylus roll m5 turns about the handle's own axis, so
    # its motor renders the roll torque directly.
    dx, dy, dz = f_dev[0], f_dev[1], f_dev[2]
    tau_m = _torque(
        cols,
        (
            r00 * dx + r10 * dy + r20 * dz,
            r01 * dx + r11 * dy + r21 * dz,
            r02 * dx + r12 * dy + r22 * dz,
            0.0,
            0.0,
            0.0,
        ),
    )
    tau_m = (tau_m[0], tau_m[1], tau_m[2], tau_m[3], tau_m[4], tau_m[5] + roll_nm)
    out = dynamics(x, tau_h, tau_m, dt_s, consts)
    out[F_HAND], out[F_HAND + 1], out[F_HAND + 2] = fx, fy, fz
    return out


@kernel
def dynamics(x, tau_h, tau_cmd, dt_s, consts):
    """The joint-space part of :func:`step`, from the hand's torques ``tau_h`` and the motor command
    ``tau_cmd`` (six floats each): :func:`console.plant.master.step` with the hand's inertia added.

    Gravity-compensated motor torque on the actuated joints, saturated; soft stops; semi-implicit Euler
    with the damping implicit, ``(M + dt B) qd' = M qd + dt tau``, ``M = M_joints + J_b^T M_h J_b``.
    Returns the new state array (its ``F_HAND`` slots are the input's).
    """
    out = x.copy()
    cols = _columns(x)
    mh, ih = consts[HAND + 4], consts[HAND + 5]
    gr = GRAVITY
    tau_g = _gravity(
        consts[gr], consts[gr + 1], consts[gr + 2], consts[gr + 3], consts[gr + 4], consts[gr + 5],
        x[Q], x[Q + 1], x[Q + 2],
    )  # fmt: skip
    w = TWIST
    # M qd = M_joints qd + J^T M_h (J qd): the twist is at hand, the full matrix product is not needed.
    reflected = _torque(
        cols, (mh * x[w], mh * x[w + 1], mh * x[w + 2], ih * x[w + 3], ih * x[w + 4], ih * x[w + 5])
    )
    gain = consts[GAIN]
    for j in range(6):
        limit, q_min, q_max = consts[TORQUE_LIMIT + j], consts[Q_MIN + j], consts[Q_MAX + j]
        k, b, m = consts[STOP_STIFFNESS + j], consts[STOP_DAMPING + j], consts[MASS + j]
        tg = tau_g[j] if j < 3 else 0.0
        if consts[ACTUATED + j] != 0.0:
            wanted = tau_cmd[j] - gain * tg
            a = -limit if wanted < -limit else wanted  # np.clip: NaN passes, and is flagged
            a = limit if a > limit else a
            out[SATURATED + j] = 1.0 if a != wanted else 0.0
        else:
            a = 0.0
            out[SATURATED + j] = 0.0
        qi, qdi = x[Q + j], x[QD + j]
        if q_min <= qi <= q_max:  # inside the range (the usual case): the stops are idle
            stop = 0.0
        else:
            over, under = qi - q_max, q_min - qi
            stop = (min(-k * over - b * qdi, 0.0) if over > 0 else 0.0) + (
                max(k * under - b * qdi, 0.0) if under > 0 else 0.0
            )
        out[RHS + j] = m * qdi + reflected[j] + dt_s * (tau_h[j] + a + tg + stop)
    diag = (
        consts[MASS] + dt_s * consts[DAMPING],
        consts[MASS + 1] + dt_s * consts[DAMPING + 1],
        consts[MASS + 2] + dt_s * consts[DAMPING + 2],
        consts[MASS + 3] + dt_s * consts[DAMPING + 3],
        consts[MASS + 4] + dt_s * consts[DAMPING + 4],
        consts[MASS + 5] + dt_s * consts[DAMPING + 5],
    )
    lower = _inertia(cols, mh, ih, diag)
    for i in range(21):
        out[LHS + i] = lower[i]
    r = RHS
    qd_new = _solve(lower, (out[r], out[r + 1], out[r + 2], out[r + 3], out[r + 4], out[r + 5]))
    if qd_new is None:
        out[STATUS] = NOT_POSITIVE_DEFINITE
        return out
    advance(out, qd_new, dt_s, consts)
    return out


@kernel
def advance(x, qd_new, dt_s, consts):
    """The end of a step once ``qd_new`` is known (in place): integrate, then the kinematics of the new
    joints. If they are not finite, ``STATUS`` says :data:`NOT_FINITE`, ``RHS`` holds them and the state
    slots are the input's."""
    total = 0.0
    for i in range(6):
        total += x[Q + i] + dt_s * qd_new[i]
    if not math.isfinite(total):
        for i in range(6):
            x[RHS + i] = x[Q + i] + dt_s * qd_new[i]
        x[STATUS] = NOT_FINITE
        return
    for i in range(6):
        x[Q + i] += dt_s * qd_new[i]
        x[QD + i] = qd_new[i]
    x[STATUS] = OK
    kinematics(x, consts)
