"""Serial part of the slave: fictitious ball joint at the fulcrum, insertion, 2-DOF wrist (section 3.1.1).

Pure float arithmetic (``math``): one pose costs a few microseconds, well inside the 1 ms control tick.
Rotations are row-major 9-tuples; the wrist frame is ``g_s`` of (3.3), the tool tip sits ``gripper_offset``
further along its z axis (the grasper axis).
"""

from __future__ import annotations

import math

from console.kinematics.limits import (
    LIM_PITCH_MAX,
    LIM_PITCH_MIN,
    LIM_TOL,
    LIM_WRIST_ROLL_MAX,
    LIM_WRIST_ROLL_MIN,
    LIMIT_TOL,
    SlaveLimits,
    WorkspaceError,
)

#: Below this distance (m) of the fulcrum from the grasper axis, the wrist is at its singularity t5 = 0
#: (3.8): t6 is then undetermined and the previous t6 is kept. 1e-12 m is far below any physical
#: resolution and far above the rounding (~1e-17 m) of computing beta.
WRIST_SINGULAR_M = 1e-12

Rot = tuple[float, float, float, float, float, float, float, float, float]


def wrist_angles(
    R: Rot, p_w, previous: tuple[float, float] | None, limits: SlaveLimits
) -> tuple[float, float]:
    """Wrist pitch t5 and roll t6 from the wrist pose ``g_d = (R, p_w)``.

    ``beta = g_d^-1 (0, 0, 0, 1)`` is the fulcrum seen from the wrist (3.9); (3.6) gives
    ``beta = (t4 s5 c6, -t4 s5 s6, -t4 c5)``. Two branches solve it: ``(t5, t6)`` with ``t5 >= 0`` and
    ``(-t5, t6 + pi)`` (the ball joint then turns the shaft by pi). Branch rule: only branches inside the
    wrist limits count; of those, the one nearest ``previous`` ``(t5, t6)`` when given, otherwise the one
    with the smaller ``|t6|``. At the singularity ``t5 = 0`` the roll is kept from ``previous`` (0 without).
    Raises :class:`WorkspaceError` when neither branch is within the limits.

    References: Cavusoglu 1997, eqs. (3.6)-(3.9).
    """
    p5, p6 = (0.0, 0.0) if previous is None else previous
    ok, t5, t6 = wrist_floats(
        R, p_w[0], p_w[1], p_w[2], previous is not None, float(p5), float(p6), limits.floats
    )
    if not ok:
        _refuse(t5, t6, limits)
    return (t5, t6)


def wrist_floats(R, px: float, py: float, pz: float, has_previous: bool, p5: float, p6: float, lim):
    """:func:`wrist_angles` on floats (compiled as it is in the inverse kinematics' kernel), the limits as
    :attr:`SlaveLimits.floats`: ``(ok, t5, t6)``, where a refused pose (``ok`` false) gives the branch
    whose violated limit is to be reported."""
    bx = -(R[0] * px + R[3] * py + R[6] * pz)
    by = -(R[1] * px + R[4] * py + R[7] * pz)
    bz = -(R[2] * px + R[5] * py + R[8] * pz)
    rho = math.sqrt(bx * bx + by * by)  # not hypot: see limits.shaft_cone_rad
    t5 = math.atan2(rho, -bz)
    tol = lim[LIM_TOL]
    p_lo, p_hi = lim[LIM_PITCH_MIN] - tol, lim[LIM_PITCH_MAX] + tol
    r_lo, r_hi = lim[LIM_WRIST_ROLL_MIN] - tol, lim[LIM_WRIST_ROLL_MAX] + tol
    # The two branches written out (no candidate lists, no min() with a key: this runs every tick); ties
    # and NaN keys go to the first branch, as min() would send them.
    if rho <= WRIST_SINGULAR_M:
        t6 = p6 if has_previous else 0.0
        return (p_lo <= t5 <= p_hi and r_lo <= t6 <= r_hi), t5, t6
    t6 = math.atan2(-by, bx)
    # t6 + pi wrapped into (-pi, pi] without math.remainder, which the kernels lack: t6 + pi is in
    # [0, 2 pi], where the remainder is x up to pi (pi itself included: the tie rounds to the even quotient
    # 0) and the exact x - 2 pi above.
    t5b, t6b = -t5, t6 + math.pi
    t6b = t6b - math.tau if t6b > math.pi else t6b
    ok = p_lo <= t5 <= p_hi and r_lo <= t6 <= r_hi
    ok_b = p_lo <= t5b <= p_hi and r_lo <= t6b <= r_hi
    if ok and ok_b:
        if has_previous:
            take_b = abs(t5b - p5) + abs(t6b - p6) < abs(t5 - p5) + abs(t6 - p6)
        else:
            take_b = abs(t6b) < abs(t6)
        return (True, t5b, t6b) if take_b else (True, t5, t6)
    if ok:
        return True, t5, t6
    if ok_b:
        return True, t5b, t6b
    # Report the limit that fails on the branch with the smaller roll: the more telling one.
    if abs(t6b) < abs(t6):
        return False, t5b, t6b
    return False, t5, t6


def _refuse(t5: float, t6: float, lim: SlaveLimits) -> None:
    """Raise the :class:`WorkspaceError` of a wrist branch outside the limits: its pitch, else its roll."""
    tol = LIMIT_TOL
    if not lim.wrist_pitch_min_rad - tol <= t5 <= lim.wrist_pitch_max_rad + tol:
        raise WorkspaceError("wrist_pitch_rad", t5, lim.wrist_pitch_min_rad, lim.wrist_pitch_max_rad)
    raise WorkspaceError("wrist_roll_rad", t6, lim.wrist_roll_min_rad, lim.wrist_roll_max_rad)


def ball_joint_rotation(R: Rot, t5: float, t6: float) -> Rot:
    """``R_ball = R_d Rz(-t6) Ry(-t5)``: the rotation part of (3.10), the shaft's orientation in F."""
    c5, s5, c6, s6 = math.cos(t5), math.sin(t5), math.cos(t6), math.sin(t6)
    m00, m01, m02, m10, m11, m12, m20, m22 = c6 * c5, s6, -c6 * s5, -s6 * c5, c6, s6 * s5, s5, c5
    r = R
    return (
        r[0] * m00 + r[1] * m10 + r[2] * m20, r[0] * m01 + r[1] * m11, r[0] * m02 + r[1] * m12 + r[2] * m22,
        r[3] * m00 + r[4] * m10 + r[5] * m20, r[3] * m01 + r[4] * m11, r[3] * m02 + r[4] * m12 + r[5] * m22,
        r[6] * m00 + r[7] * m10 + r[8] * m20, r[6] * m01 + r[7] * m11, r[6] * m02 + r[7] * m12 + r[8] * m22,
    )  # fmt: skip


def ball_joint_angles(Rb: Rot) -> tuple[float, float, float]:
    """``(t1, t2, t3)`` with ``Rb = Rz(t1) Ry(t2) Rx(t3)`` (the twists xi_s1..xi_s3 of (3.1)).

    The ZYX decomposition is singular only when the shaft's x axis is vertical, which the cone limit
    (the shaft within 30 deg of vertical) rules out.
    """
    return (
        math.atan2(Rb[3], Rb[0]),
        math.atan2(-Rb[6], math.sqrt(Rb[0] * Rb[0] + Rb[3] * Rb[3])),  # not hypot: limits.shaft_cone_rad
        math.atan2(Rb[7], Rb[8]),
    )


def serial_forward(serial, gripper_offset_m: float) -> tuple[Rot, tuple[float, float, float]]:
    """``(R, p)`` of the tool tip in F from theta_s1..theta_s6: (3.3) plus the gripper offset.

    References: Cavusoglu 1997, eqs. (3.1)-(3.3).
    """
    t1, t2, t3, t4, t5, t6 = serial
    c1, s1, c2, s2, c3, s3 = (
        math.cos(t1),
        math.sin(t1),
        math.cos(t2),
        math.sin(t2),
        math.cos(t3),
        math.sin(t3),
    )
    # Rz(t1) Ry(t2) Rx(t3)
    Rb = (
        c1 * c2, c1 * s2 * s3 - s1 * c3, c1 * s2 * c3 + s1 * s3,
        s1 * c2, s1 * s2 * s3 + c1 * c3, s1 * s2 * c3 - c1 * s3,
        -s2, c2 * s3, c2 * c3,
    )  # fmt: skip
    return tool_pose(Rb, t4, t5, t6, gripper_offset_m)


def tool_pose(Rb: Rot, t4: float, t5: float, t6: float, gripper_offset_m: float):
    """:func:`serial_forward` from the ball-joint rotation ``Rb = Rz(t1) Ry(t2) Rx(t3)`` itself: the
    parallel stage's forward solve has it, so the loop need not rebuild it from the angles it gave.

    References: Cavusoglu 1997, eq. (3.3).
    """
    c5, s5, c6, s6 = math.cos(t5), math.sin(t5), math.cos(t6), math.sin(t6)
    m00, m01, m02, m10, m11, m20, m21, m22 = c5 * c6, -c5 * s6, s5, s6, c6, -s5 * c6, s5 * s6, c5  # Ry Rz
    b = Rb
    R = (
        b[0] * m00 + b[1] * m10 + b[2] * m20, b[0] * m01 + b[1] * m11 + b[2] * m21, b[0] * m02 + b[2] * m22,
        b[3] * m00 + b[4] * m10 + b[5] * m20, b[3] * m01 + b[4] * m11 + b[5] * m21, b[3] * m02 + b[5] * m22,
        b[6] * m00 + b[7] * m10 + b[8] * m20, b[6] * m01 + b[7] * m11 + b[8] * m21, b[6] * m02 + b[8] * m22,
    )  # fmt: skip
    g = gripper_offset_m
    p = (t4 * Rb[2] + g * R[2], t4 * Rb[5] + g * R[5], t4 * Rb[8] + g * R[8])
    return R, p
