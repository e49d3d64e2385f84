"""Parallel part of the slave: the gross stage's three lead screws and the tool-arm roll (section 3.1.2).

Inverse: closed form (3.11)-(3.37), float arithmetic. Forward: no closed form; the 5-DOF arm's joints
(t_p1, t_p2, t_p4, t_p5) are found by Newton's method from the two other lengths l1, l2 and the trocar
constraint that the shaft passes through the fulcrum (2 equations), t_p3 being known.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from console._jit import kernel
from console.kinematics._slave_geometry import SlaveGeometry
from console.kinematics.limits import WorkspaceError

#: Newton stops when every residual (m) is below this; 1e-13 m sits a few ulps above rounding at 0.4 m.
PARALLEL_FK_TOL_M = 1e-13
#: A solution whose residual stays above this (m) after the iterations is reported as not assembling.
PARALLEL_FK_ACCEPT_M = 1e-10
PARALLEL_FK_MAX_ITER = 30


class ParallelJoints(NamedTuple):
    """Joints of the gross stage: the 5-DOF arm t_p1..t_p5 (t_p3 its lead screw), l1, l2, tool roll."""

    t_p1_rad: float
    t_p2_rad: float
    t_p3_m: float
    t_p4_rad: float
    t_p5_rad: float
    l1_m: float
    l2_m: float
    t_p6_rad: float


def platform_pose(t1: float, t2: float, t3: float, t4: float, t5: float):
    """``g_mw`` of the 5-DOF arm (3.13)-(3.14): ``R = Ry(t1) Rx(t2+t4) Ry(t5)``, ``p = Ry(t1) Rx(t2) t3 e_z``.

    Returns the rotation row-major and the position as tuples.
    """
    c1, s1, c5, s5 = math.cos(t1), math.sin(t1), math.cos(t5), math.sin(t5)
    cS, sS = math.cos(t2 + t4), math.sin(t2 + t4)
    R = (
        c1 * c5 - s1 * cS * s5, s1 * sS, c1 * s5 + s1 * cS * c5,
        sS * s5, cS, -sS * c5,
        -s1 * c5 - c1 * cS * s5, c1 * sS, c1 * cS * c5 - s1 * s5,
    )  # fmt: skip
    c2, s2 = math.cos(t2), math.sin(t2)
    return R, (t3 * s1 * c2, -t3 * s2, t3 * c1 * c2)


def _length(R, W, s, o) -> float:
    return math.sqrt(
        (W[0] + R[0] * s[0] + R[1] * s[1] + R[2] * s[2] - o[0]) ** 2
        + (W[1] + R[3] * s[0] + R[4] * s[1] + R[5] * s[2] - o[1]) ** 2
        + (W[2] + R[6] * s[0] + R[7] * s[1] + R[8] * s[2] - o[2]) ** 2
    )


def parallel_inverse(n_f, d: float, Rb, geometry: SlaveGeometry) -> ParallelJoints:
    """Gross-stage joints placing the shaft along ``n_f`` with the wrist at depth ``d`` and shaft roll ``Rb``.

    ``n_f`` (3.11) is the shaft direction in F, ``d = theta_s4`` (3.12), ``Rb`` the ball-joint rotation
    (row-major) whose x axis fixes the tool roll (3.36). The atan2 form of (3.31)-(3.33) is used for t_p5,
    with ``cos t_p5 > 0`` as the report assumes.

    References: Cavusoglu 1997, eqs. (3.11)-(3.37).
    """
    nx, ny, nz = n_f
    r = Rb
    return _tuple_new(
        ParallelJoints,
        _inverse_compiled(
            float(nx), float(ny), float(nz), float(d),
            (float(r[0]), float(r[3]), float(r[6])), geometry._stage_constants,
        ),
    )  # fmt: skip


def inverse_floats(nx, ny, nz, d, rb_x, constants) -> tuple[float, ...]:
    """:func:`parallel_inverse` on floats (compiled as it is, :data:`_inverse_compiled`): ``rb_x`` is the
    ball-joint rotation's first column, ``constants`` :attr:`SlaveGeometry._stage_constants`; the eight
    :class:`ParallelJoints` values in order."""
    (s1x, s1y, s1z, b1x, b1y, b1z, s2x, s2y, s2z, b2x, b2y, b2z,
     r00, r01, r02, r10, r11, r12, r20, r21, r22, ox, oy, oz, pwy, arm) = constants  # fmt: skip
    nmx, nmy, nmz = (
        r00 * nx + r01 * ny + r02 * nz,
        r10 * nx + r11 * ny + r12 * nz,
        r20 * nx + r21 * ny + r22 * nz,
    )
    back = -(arm - d)  # (3.16): p_f = -(L - d) n_f
    pfx, pfy, pfz = back * nx, back * ny, back * nz
    pmx = r00 * pfx + r01 * pfy + r02 * pfz + ox
    pmy = r10 * pfx + r11 * pfy + r12 * pfz + oy
    pmz = r20 * pfx + r21 * pfy + r22 * pfz + oz
    t1 = math.atan2(pmx, pmz)  # (3.23)
    c1, s1 = math.cos(t1), math.sin(t1)
    k = nmz * c1 + nmx * s1  # (3.24): cos(t2 + t4) cos(t5)
    t24 = math.atan2(-nmy, k)  # (3.25)
    s24, c24 = math.sin(t24), math.cos(t24)
    # (3.26)-(3.29): divide by the larger of cos t1, sin t1.
    a = (pmz / c1 if abs(c1) >= abs(s1) else pmx / s1) - pwy * s24
    t2 = math.atan2(pwy * c24 - pmy, a)
    c2, s2 = math.cos(t2), math.sin(t2)
    t3 = (pmx * nmx + pmy * nmy + pmz * nmz) / (nmz * c1 * c2 + nmx * c2 * s1 - nmy * s2)  # (3.30)
    # sqrt, not hypot: CPython's hypot and the C library's (the compiled kernel's) differ in the last bit.
    t5 = math.atan2(nmx * c1 - nmz * s1, math.sqrt(nmy * nmy + k * k))  # (3.31)-(3.33)
    t4 = t24 - t2
    # platform_pose(t1, t2, t3, t4, t5) written out with the cos and sin of t1, t2 above (the same
    # values); cos(t2 + t4) is not cos(t24) to the bit, so it is taken as platform_pose takes it.
    c5, s5 = math.cos(t5), math.sin(t5)
    cS, sS = math.cos(t2 + t4), math.sin(t2 + t4)
    R0, R1, R2 = c1 * c5 - s1 * cS * s5, s1 * sS, c1 * s5 + s1 * cS * c5
    R3, R4, R5 = sS * s5, cS, -sS * c5
    R6, R7, R8 = -s1 * c5 - c1 * cS * s5, c1 * sS, c1 * cS * c5 - s1 * s5
    W0, W1, W2 = t3 * s1 * c2, -t3 * s2, t3 * c1 * c2
    # Squares as products: CPython's x ** 2 is the C library's pow, which the compiled kernel's x * x does
    # not always match to the last bit.
    a0 = W0 + R0 * s1x + R1 * s1y + R2 * s1z - b1x
    a1 = W1 + R3 * s1x + R4 * s1y + R5 * s1z - b1y
    a2 = W2 + R6 * s1x + R7 * s1y + R8 * s1z - b1z
    l1 = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)  # (3.34)
    a0 = W0 + R0 * s2x + R1 * s2y + R2 * s2z - b2x
    a1 = W1 + R3 * s2x + R4 * s2y + R5 * s2z - b2y
    a2 = W2 + R6 * s2x + R7 * s2y + R8 * s2z - b2z
    l2 = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)  # (3.35)
    # (3.36): alpha = g_mw^-1 g_mf R_ball e_x, the shaft's x axis in W.
    ex, ey, ez = rb_x
    mx, my, mz = (
        r00 * ex + r01 * ey + r02 * ez,
        r10 * ex + r11 * ey + r12 * ez,
        r20 * ex + r21 * ey + r22 * ez,
    )
    ax = R0 * mx + R3 * my + R6 * mz
    ay = R1 * mx + R4 * my + R7 * mz
    return (t1, t2, t3, t4, t5, l1, l2, math.atan2(ay, ax))  # (3.37)


#: :func:`inverse_floats` compiled (console._jit): the loop's inverse kinematics every tick.
_inverse_compiled = kernel(inverse_floats)
_tuple_new = tuple.__new__


def _residuals(x, t3: float, l1: float, l2: float, geometry: SlaveGeometry) -> tuple[float, ...]:
    """Leg-length errors and the shaft's offset from the fulcrum (in W's x and y), metres."""
    R, W = platform_pose(x[0], x[1], t3, x[2], x[3])
    ox, oy, oz = geometry._flat[9:]  # the fulcrum in M
    dx, dy, dz = ox - W[0], oy - W[1], oz - W[2]
    return (
        _length(R, W, geometry.s1w_m, geometry.p_o1m_m) - l1,
        _length(R, W, geometry.s2w_m, geometry.p_o2m_m) - l2,
        R[0] * dx + R[3] * dy + R[6] * dz,  # the fulcrum in W lies on the shaft line (0, p_wy, s)
        R[1] * dx + R[4] * dy + R[7] * dz - geometry.p_wy_m,
    )


def _cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _jacobian(x, t3: float, geometry: SlaveGeometry) -> list[list[float]]:
    """Analytic Jacobian of :func:`_residuals` with respect to ``(t1, t2, t4, t5)``.

    With ``R = Ry(t1) Rx(t2 + t4) Ry(t5)`` and ``W = Ry(t1) Rx(t2) t3 e_z``, every joint turns the platform
    about an axis in M: ``dR/dt_j = hat(w_j) R`` with ``w_1 = e_y``, ``w_2 = w_4 = a = Ry(t1) e_x`` and
    ``w_5 = b = R e_y``; ``dW/dt_j = w_j x W`` for t1, t2 and 0 for t4, t5. A leg ``v = W + R s - o`` then
    has ``d|v| = w_j . (u_j x v) / |v|`` with ``u_j = W + R s = v + o`` (t1, t2) or ``R s`` (t4, t5), and
    a fulcrum row ``c . (f - W)`` (``c`` a column of R) has ``w_j . (c x f)`` (t1, t2) or
    ``w_j . (c x (f - W))`` (t4, t5).
    Exact, so Newton converges quadratically; a forward-difference Jacobian costs four extra residual
    evaluations per iteration.
    """
    t1 = x[0]
    R, W = platform_pose(t1, x[1], t3, x[2], x[3])
    c1, s1 = math.cos(t1), math.sin(t1)
    b = (R[1], R[4], R[7])
    rows = []
    for s, o in ((geometry.s1w_m, geometry.p_o1m_m), (geometry.s2w_m, geometry.p_o2m_m)):
        rs = (R[0] * s[0] + R[1] * s[1] + R[2] * s[2], R[3] * s[0] + R[4] * s[1] + R[5] * s[2],
              R[6] * s[0] + R[7] * s[1] + R[8] * s[2])  # fmt: skip
        v = (W[0] + rs[0] - o[0], W[1] + rs[1] - o[1], W[2] + rs[2] - o[2])
        inv = 1.0 / math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        A, B = _cross(o, v), _cross(rs, v)  # (v + o) x v = o x v
        rows.append([A[1] * inv, (c1 * A[0] - s1 * A[2]) * inv, (c1 * B[0] - s1 * B[2]) * inv,
                     (b[0] * B[0] + b[1] * B[1] + b[2] * B[2]) * inv])  # fmt: skip
    f = geometry._flat[9:]  # the fulcrum in M
    d = (f[0] - W[0], f[1] - W[1], f[2] - W[2])
    for col in ((R[0], R[3], R[6]), b):
        P, Q = _cross(col, f), _cross(col, d)
        rows.append(
            [P[1], c1 * P[0] - s1 * P[2], c1 * Q[0] - s1 * Q[2], b[0] * Q[0] + b[1] * Q[1] + b[2] * Q[2]]
        )
    return rows


def _solve4(A, y) -> tuple[float, float, float, float] | None:
    """``A x = y`` for 4x4 (rows of ``A``) by Gaussian elimination with partial pivoting; None if singular.

    Four unknowns: plain floats beat building arrays for LAPACK, which costs more than the arithmetic. The
    elimination is written out (no loops or row lists, it runs in every Newton iteration); the pivot is
    the first row of largest magnitude, swapped into place, as a loop over the rows would find it.
    """
    m0, m1, m2, m3 = (*A[0], y[0]), (*A[1], y[1]), (*A[2], y[2]), (*A[3], y[3])
    # Column 0.
    p, best = 0, abs(m0[0])
    if abs(m1[0]) > best:
        p, best = 1, abs(m1[0])
    if abs(m2[0]) > best:
        p, best = 2, abs(m2[0])
    if abs(m3[0]) > best:
        p, best = 3, abs(m3[0])
    if best == 0.0:
        return None
    if p == 1:
        m0, m1 = m1, m0
    elif p == 2:
        m0, m2 = m2, m0
    elif p == 3:
        m0, m3 = m3, m0
    k, p1, p2, p3, p4 = m0
    g = m1[0] / k
    m1 = (m1[1] - g * p1, m1[2] - g * p2, m1[3] - g * p3, m1[4] - g * p4)
    g = m2[0] / k
    m2 = (m2[1] - g * p1, m2[2] - g * p2, m2[3] - g * p3, m2[4] - g * p4)
    g = m3[0] / k
    m3 = (m3[1] - g * p1, m3[2] - g * p2, m3[3] - g * p3, m3[4] - g * p4)
    # Column 1 (rows now hold columns 1..4).
    p, best = 1, abs(m1[0])
    if abs(m2[0]) > best:
        p, best = 2, abs(m2[0])
    if abs(m3[0]) > best:
        p, best = 3, abs(m3[0])
    if best == 0.0:
        return None
    if p == 2:
        m1, m2 = m2, m1
    elif p == 3:
        m1, m3 = m3, m1
    k, p2, p3, p4 = m1
    g = m2[0] / k
    m2 = (m2[1] - g * p2, m2[2] - g * p3, m2[3] - g * p4)
    g = m3[0] / k
    m3 = (m3[1] - g * p2, m3[2] - g * p3, m3[3] - g * p4)
    # Column 2.
    if abs(m3[0]) > abs(m2[0]):
        m2, m3 = m3, m2
    if m2[0] == 0.0:
        return None
    g = m3[0] / m2[0]
    m3 = (m3[1] - g * m2[1], m3[2] - g * m2[2])
    # Column 3, then back substitution.
    if m3[0] == 0.0:
        return None
    x3 = m3[1] / m3[0]
    x2 = (m2[2] - m2[1] * x3) / m2[0]
    x1 = (m1[3] - m1[1] * x2 - m1[2] * x3) / m1[0]
    x0 = (m0[4] - m0[1] * x1 - m0[2] * x2 - m0[3] * x3) / m0[0]
    return (x0, x1, x2, x3)


def _worst(r) -> float:
    """Largest residual magnitude; NaN if any residual is (Python's max would hide it)."""
    a0, a1, a2, a3 = abs(r[0]), abs(r[1]), abs(r[2]), abs(r[3])
    return math.nan if math.isnan(a0 + a1 + a2 + a3) else max(a0, a1, a2, a3)


def solve_platform(t3: float, l1: float, l2: float, seed, geometry: SlaveGeometry) -> tuple[float, ...]:
    """``(t_p1, t_p2, t_p4, t_p5)`` assembling the stage for lead screws ``(t3, l1, l2)``, from ``seed``.

    Newton's method with the analytic Jacobian (:func:`_jacobian`), in floats: seeded from the last tick's
    solution it converges in one or two iterations.

    Raises :class:`WorkspaceError` (``limit="assembly_residual_m"``) when the lengths do not assemble with
    the shaft through the fulcrum near the seed.
    """
    x = tuple(float(v) for v in seed)
    r = _residuals(x, t3, l1, l2, geometry)
    worst = _worst(r)
    for _ in range(PARALLEL_FK_MAX_ITER):
        if not worst >= PARALLEL_FK_TOL_M:  # converged (a NaN residual is caught by the acceptance below)
            break
        step: Sequence[float] | None  # the solve's tuple, then halved into a list
        try:
            step = _solve4(_jacobian(x, t3, geometry), [-r[0], -r[1], -r[2], -r[3]])
        except ZeroDivisionError:  # a leg of zero length: no direction to move it in
            step = None
        if step is None or not math.isfinite(sum(step)):
            break
        # Halve the step while it does not reduce the residual: keeps the iteration in the seed's basin.
        for _ in range(20):
            trial = (x[0] + step[0], x[1] + step[1], x[2] + step[2], x[3] + step[3])
            r_new = _residuals(trial, t3, l1, l2, geometry)
            worst_new = _worst(r_new)
            if math.isfinite(sum(r_new)) and worst_new < worst:
                break
            step = [0.5 * v for v in step]
        else:
            break
        x, r, worst = trial, r_new, worst_new
    if not worst <= PARALLEL_FK_ACCEPT_M:
        raise WorkspaceError("assembly_residual_m", worst, 0.0, PARALLEL_FK_ACCEPT_M)
    return x


def shaft_from_platform(t: ParallelJoints, geometry: SlaveGeometry):
    """Shaft direction ``n_f``, insertion ``d`` and ball-joint rotation (row-major) from the stage's joints.

    Inverts (3.16)-(3.21): ``P = W + p_wy y_W`` lies on the shaft, ``d = L + <p_f, n_f>``, and the shaft's
    frame is the platform's turned by the tool roll, ``R_ball = R_fm R_mw Rz(t_p6)``. Floats: it runs every
    tick in the slave's measured-pose update.
    """
    R, W = platform_pose(t.t_p1_rad, t.t_p2_rad, t.t_p3_m, t.t_p4_rad, t.t_p5_rad)
    r00, r01, r02, r10, r11, r12, r20, r21, r22, ox, oy, oz = geometry._flat  # g_mf; R_fm = R_mf^T

    def to_f(x: float, y: float, z: float) -> tuple[float, float, float]:
        return (r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z)

    pwy = geometry.p_wy_m
    n_f = to_f(R[2], R[5], R[8])
    p_f = to_f(W[0] + pwy * R[1] - ox, W[1] + pwy * R[4] - oy, W[2] + pwy * R[7] - oz)
    d = geometry.tool_arm_length_m + (p_f[0] * n_f[0] + p_f[1] * n_f[1] + p_f[2] * n_f[2])
    x_f, y_f = to_f(R[0], R[3], R[6]), to_f(R[1], R[4], R[7])  # R_fm R_mw, columns
    c, s = math.cos(t.t_p6_rad), math.sin(t.t_p6_rad)
    Rb = (
        c * x_f[0] + s * y_f[0], c * y_f[0] - s * x_f[0], n_f[0],
        c * x_f[1] + s * y_f[1], c * y_f[1] - s * x_f[1], n_f[1],
        c * x_f[2] + s * y_f[2], c * y_f[2] - s * x_f[2], n_f[2],
    )  # fmt: skip
    return np.array(n_f), d, Rb
