"""The gross stage's forward solve as the loop runs it every tick: Newton in floats, one pose per iterate.

:func:`console.kinematics._slave_parallel.solve_platform` and :func:`~._slave_parallel.shaft_from_platform`
are the readable forms: residuals, Jacobian and shaft each rebuild the platform pose from the joints. Here
one evaluation of the pose serves the residuals, the Jacobian at an accepted iterate and the shaft at the
solution, the geometry's numbers are unpacked once per geometry, and the solution remembers whether Newton
converged, so that the same lead-screw lengths seeded with it again give it back without a solve (Newton
would stop at its first residual check there and return the seed unchanged).

Same step halving, tolerance and acceptance as :func:`~._slave_parallel.solve_platform`, but once an
iterate is within :data:`~._slave_parallel.PARALLEL_FK_ACCEPT_M` of assembling, the last Jacobian is kept
for the following steps (the chord, or simplified Newton, method): from last tick's solution the first
Newton step lands near 1e-12 m, just above the tolerance, and a chord step from there contracts the error
by about the size of the first step (~1e-6), far below the tolerance, without a Jacobian of its own. A
chord step that does not reduce the residual is not halved: the iterate it left gets a fresh Jacobian and
a Newton step instead. So the solution differs from solve_platform's within the tolerance only;
tests/kinematics check the two agree.

References: Cavusoglu 1997, section 3.1.2 (forward problem), eqs. (3.13)-(3.21).
"""

from __future__ import annotations

import math

from console._jit import kernel
from console.kinematics._slave_geometry import SlaveGeometry
from console.kinematics._slave_parallel import (
    PARALLEL_FK_ACCEPT_M,
    PARALLEL_FK_MAX_ITER,
    PARALLEL_FK_TOL_M,
    ParallelJoints,
    _solve4,
    platform_pose,
)
from console.kinematics._slave_serial import ball_joint_angles
from console.kinematics.limits import WorkspaceError

_cos, _sin, _sqrt, _isnan, _isfinite = math.cos, math.sin, math.sqrt, math.isnan, math.isfinite


class SolvedStage(ParallelJoints):
    """The stage joints a solve returned, with what a later solve from them may reuse: ``exact`` (Newton
    converged, so the same lead-screw lengths from here give these joints back), the shaft frame before
    the tool roll ``(n_f, d, x_f, y_f)`` (independent of the roll, as the platform is), the shaft
    ``(n_f, d, Rb)``, its ball-joint angles ``(t1, t2, t3)`` and the geometry solved in. Still a
    :class:`ParallelJoints`: equal to one with the same values."""

    exact: bool
    frame: tuple
    shaft: tuple
    ball: tuple[float, float, float]
    geometry: SlaveGeometry


def _solved(x, t3: float, l1: float, l2: float, t6: float, exact: bool, frame, geometry) -> SolvedStage:
    """The stage at platform joints ``x = (t_p1, t_p2, t_p4, t_p5)``; the shaft turned by the roll ``t6``,
    ``R_ball = R_fm R_mw Rz(t6)`` (3.36)."""
    n_f, _, x_f, y_f = frame
    Rb = turned_ball(t6, *n_f, *x_f, *y_f)
    return solved_stage(x, t3, l1, l2, t6, exact, frame, Rb, geometry)


def turned_ball(t6: float, n0, n1, n2, x0, x1, x2, y0, y1, y2) -> tuple[float, ...]:
    """``R_ball`` (row-major) of the shaft frame ``n_f, x_f, y_f`` turned by the tool roll ``t6`` (3.36);
    also compiled in the slave's tick (:mod:`console.devices.measure_kernel`)."""
    c, s = _cos(t6), _sin(t6)
    return (
        c * x0 + s * y0, c * y0 - s * x0, n0,
        c * x1 + s * y1, c * y1 - s * x1, n1,
        c * x2 + s * y2, c * y2 - s * x2, n2,
    )  # fmt: skip


def solved_stage(
    x, t3: float, l1: float, l2: float, t6: float, exact: bool, frame, Rb, geometry
) -> SolvedStage:
    """The :class:`SolvedStage` of :func:`_solved` with the turned ball rotation ``Rb`` given, as the
    slave's compiled tick (:mod:`console.devices.measure_kernel`) computes it."""
    stage = SolvedStage(x[0], x[1], t3, x[2], x[3], l1, l2, t6)
    stage.exact, stage.frame, stage.shaft, stage.geometry = exact, frame, (frame[0], frame[1], Rb), geometry
    stage.ball = ball_joint_angles(Rb)
    return stage


def reuse(start, t3: float, l1: float, l2: float, t6: float, geometry: SlaveGeometry) -> SolvedStage | None:
    """What :func:`solve_stage` returns for lead screws ``(t3, l1, l2)`` and roll ``t6`` seeded with
    ``start``, when that is known without solving: ``start`` was solved to convergence for the same lead
    screws (Newton stops at once there and returns it). None otherwise."""
    if not (
        type(start) is SolvedStage
        and start.exact
        and start.geometry is geometry
        and start[2] == t3
        and start[5] == l1
        and start[6] == l2
    ):
        return None
    if start[7] == t6:
        return start
    x = (start[0], start[1], start[3], start[4])
    return _solved(x, t3, l1, l2, t6, True, start.frame, geometry)


def solve_stage(t3: float, l1: float, l2: float, t6: float, seed, geometry: SlaveGeometry):
    """Stage joints (a :class:`SolvedStage`) for lead screws ``(t3, l1, l2)`` and tool roll ``t6``, Newton
    from ``seed = (t_p1, t_p2, t_p4, t_p5)``, with the shaft direction ``n_f``, insertion ``d`` and
    ball-joint rotation ``Rb`` (row-major) of the solution.

    Raises :class:`WorkspaceError` (``limit="assembly_residual_m"``) when the lengths do not assemble near
    the seed, as :func:`~._slave_parallel.solve_platform` does.
    """
    b1, b2, b4, b5 = map(float, seed)
    t3, l1, l2 = float(t3), float(l1), float(l2)
    (base_worst, b1, b2, b4, b5, exact, n0, n1, n2, d, x0, x1, x2, y0, y1, y2) = _newton_compiled(
        t3, l1, l2, b1, b2, b4, b5, geometry._stage_constants,
        PARALLEL_FK_TOL_M, PARALLEL_FK_ACCEPT_M, PARALLEL_FK_MAX_ITER,
    )  # fmt: skip
    if not base_worst <= PARALLEL_FK_ACCEPT_M:
        raise WorkspaceError("assembly_residual_m", base_worst, 0.0, PARALLEL_FK_ACCEPT_M)
    frame = ((n0, n1, n2), d, (x0, x1, x2), (y0, y1, y2))
    return _solved((b1, b2, b4, b5), t3, l1, l2, t6, exact, frame, geometry)


def newton(t3, l1, l2, b1, b2, b4, b5, constants, tol_m, accept_m, max_iter):
    """The solve of :func:`solve_stage` on floats (compiled as it is, :data:`_newton_compiled`), with the
    tolerance, acceptance and iteration limit of :mod:`~._slave_parallel`: the accepted iterate's largest
    residual, the iterate ``(t_p1, t_p2, t_p4, t_p5)``, whether Newton converged, and the shaft frame
    ``n_f, d, x_f, y_f`` there, 16 values in one flat tuple."""
    (s1x, s1y, s1z, o1x, o1y, o1z, s2x, s2y, s2z, o2x, o2y, o2z,
     m00, m01, m02, m10, m11, m12, m20, m21, m22, fx, fy, fz, pwy, arm) = constants  # fmt: skip
    q1, q2, q4, q5 = b1, b2, b4, b5  # the point evaluated (b: the accepted iterate)
    h1 = h2 = h4 = h5 = 0.0  # the step from the accepted iterate
    base_worst = math.inf
    first, at_base = True, True  # first: the point evaluated is the accepted iterate itself
    # The last Jacobian evaluated (while have_jac), whether the step tried reused an older one.
    jac, have_jac, chord = ((0.0, 0.0, 0.0, 0.0),) * 4, False, False
    iterations = halvings = 0
    while True:
        # Platform pose (3.13)-(3.14), as platform_pose computes it (inline: the Jacobian reuses c1, s1).
        c1, s1, c5, s5 = _cos(q1), _sin(q1), _cos(q5), _sin(q5)
        cS, sS = _cos(q2 + q4), _sin(q2 + q4)
        c2, s2 = _cos(q2), _sin(q2)
        R0, R1, R2 = c1 * c5 - s1 * cS * s5, s1 * sS, c1 * s5 + s1 * cS * c5
        R3, R4, R5 = sS * s5, cS, -sS * c5
        R6, R7, R8 = -s1 * c5 - c1 * cS * s5, c1 * sS, c1 * cS * c5 - s1 * s5
        W0, W1, W2 = t3 * s1 * c2, -t3 * s2, t3 * c1 * c2
        # Legs v = W + R s - o, and the fulcrum seen from W.
        u0 = R0 * s1x + R1 * s1y + R2 * s1z
        u1 = R3 * s1x + R4 * s1y + R5 * s1z
        u2 = R6 * s1x + R7 * s1y + R8 * s1z
        v0, v1, v2 = W0 + u0 - o1x, W1 + u1 - o1y, W2 + u2 - o1z
        w0 = R0 * s2x + R1 * s2y + R2 * s2z
        w1 = R3 * s2x + R4 * s2y + R5 * s2z
        w2 = R6 * s2x + R7 * s2y + R8 * s2z
        z0, z1, z2 = W0 + w0 - o2x, W1 + w1 - o2y, W2 + w2 - o2z
        L1, L2 = _sqrt(v0 * v0 + v1 * v1 + v2 * v2), _sqrt(z0 * z0 + z1 * z1 + z2 * z2)
        dx, dy, dz = fx - W0, fy - W1, fz - W2
        r0, r1 = L1 - l1, L2 - l2
        r2, r3 = R0 * dx + R3 * dy + R6 * dz, R1 * dx + R4 * dy + R7 * dz - pwy
        a0, a1, a2, a3 = abs(r0), abs(r1), abs(r2), abs(r3)
        if _isnan(a0 + a1 + a2 + a3):
            worst = math.nan
        else:
            worst = a0 if a0 > a1 else a1
            worst = a2 if a2 > worst else worst
            worst = a3 if a3 > worst else worst
        if not (first or (_isfinite(r0 + r1 + r2 + r3) and worst < base_worst)):
            if chord:
                # The kept Jacobian no longer describes the residual well enough: evaluate the accepted
                # iterate again and take a Newton step from it.
                have_jac, chord, first = False, False, True
                q1, q2, q4, q5 = b1, b2, b4, b5
                continue
            # Halve the step while it does not reduce the residual: keeps the iteration in the seed's basin.
            halvings += 1
            if halvings == 20:
                at_base = False
                break
            h1, h2, h4, h5 = 0.5 * h1, 0.5 * h2, 0.5 * h4, 0.5 * h5
            q1, q2, q4, q5 = b1 + h1, b2 + h2, b4 + h4, b5 + h5
            continue
        first = False
        b1, b2, b4, b5, base_worst = q1, q2, q4, q5, worst
        if not worst >= tol_m or iterations == max_iter:
            break  # converged (a NaN residual is caught by the acceptance below), or out of iterations
        iterations += 1
        chord = have_jac and base_worst <= accept_m
        if not chord:
            # The analytic Jacobian of _slave_parallel._jacobian, from this pose: legs
            # d|v| = w . (u x v) / |v|, fulcrum rows w . (c x f) or w . (c x (f - W)).
            if L1 == 0.0 or L2 == 0.0:
                break  # a leg of zero length: no direction to move it in
            inv1, inv2 = 1.0 / L1, 1.0 / L2
            A0, A1, A2 = o1y * v2 - o1z * v1, o1z * v0 - o1x * v2, o1x * v1 - o1y * v0
            B0, B1, B2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
            C0, C1, C2 = o2y * z2 - o2z * z1, o2z * z0 - o2x * z2, o2x * z1 - o2y * z0
            D0, D1, D2 = w1 * z2 - w2 * z1, w2 * z0 - w0 * z2, w0 * z1 - w1 * z0
            P0, P1, P2 = R3 * fz - R6 * fy, R6 * fx - R0 * fz, R0 * fy - R3 * fx
            Q0, Q1, Q2 = R3 * dz - R6 * dy, R6 * dx - R0 * dz, R0 * dy - R3 * dx
            E0, E1, E2 = R4 * fz - R7 * fy, R7 * fx - R1 * fz, R1 * fy - R4 * fx
            F0, F1, F2 = R4 * dz - R7 * dy, R7 * dx - R1 * dz, R1 * dy - R4 * dx
            jac = (
                (A1 * inv1, (c1 * A0 - s1 * A2) * inv1, (c1 * B0 - s1 * B2) * inv1,
                 (R1 * B0 + R4 * B1 + R7 * B2) * inv1),
                (C1 * inv2, (c1 * C0 - s1 * C2) * inv2, (c1 * D0 - s1 * D2) * inv2,
                 (R1 * D0 + R4 * D1 + R7 * D2) * inv2),
                (P1, c1 * P0 - s1 * P2, c1 * Q0 - s1 * Q2, R1 * Q0 + R4 * Q1 + R7 * Q2),
                (E1, c1 * E0 - s1 * E2, c1 * F0 - s1 * F2, R1 * F0 + R4 * F1 + R7 * F2),
            )  # fmt: skip
            have_jac = True
        step = _solve4_compiled(jac, (-r0, -r1, -r2, -r3))
        if step is None:
            break
        h1, h2, h4, h5 = step
        if not _isfinite(h1 + h2 + h4 + h5):
            break
        halvings = 0
        q1, q2, q4, q5 = b1 + h1, b2 + h2, b4 + h4, b5 + h5
    if not at_base:  # the last pose evaluated was a refused trial: the shaft needs the accepted one's
        (R0, R1, R2, R3, R4, R5, R6, R7, R8), (W0, W1, W2) = _platform_pose(b1, b2, t3, b4, b5)
    # The shaft, as shaft_from_platform inverts (3.16)-(3.21): directions to F by R_fm = R_mf^T.
    n0, n1, n2 = (
        m00 * R2 + m10 * R5 + m20 * R8,
        m01 * R2 + m11 * R5 + m21 * R8,
        m02 * R2 + m12 * R5 + m22 * R8,
    )
    px, py, pz = W0 + pwy * R1 - fx, W1 + pwy * R4 - fy, W2 + pwy * R7 - fz
    p0, p1, p2 = (
        m00 * px + m10 * py + m20 * pz,
        m01 * px + m11 * py + m21 * pz,
        m02 * px + m12 * py + m22 * pz,
    )
    d = arm + (p0 * n0 + p1 * n1 + p2 * n2)
    x0, x1, x2 = (
        m00 * R0 + m10 * R3 + m20 * R6,
        m01 * R0 + m11 * R3 + m21 * R6,
        m02 * R0 + m12 * R3 + m22 * R6,
    )
    y0, y1, y2 = (
        m00 * R1 + m10 * R4 + m20 * R7,
        m01 * R1 + m11 * R4 + m21 * R7,
        m02 * R1 + m12 * R4 + m22 * R7,
    )
    exact = base_worst < tol_m
    return (base_worst, b1, b2, b4, b5, exact, n0, n1, n2, d, x0, x1, x2, y0, y1, y2)


_platform_pose = kernel(platform_pose)
_solve4_compiled = kernel(_solve4)
#: :func:`newton` compiled (console._jit); the loop's parallel-stage solve every tick.
_newton_compiled = kernel(newton)
