"""Products with the master's body Jacobian in Python floats, for the loop's one configuration per tick.

The columns are those of :func:`console.kinematics.master.pose_and_jacobian_floats`. These products skip
the entries of that Jacobian which are zero in every configuration (m2's omega, the y components of m3's v,
m4's v and omega, all of m5 but its omega_y = -1), so each sum is the dense one with its zero terms left
out: the same result at half the cost. Tests check them against the array products.

References: Cavusoglu 1997, section 3.2 (the joint twists that give the zeros).
"""

from __future__ import annotations


def body_twist_floats(columns, qd) -> tuple[float, ...]:
    """``J_b qd``: the body twist ``(v, omega)`` from the columns of :func:`pose_and_jacobian_floats`."""
    (a0, a1, a2, a3, a4, a5), (b0, b1, b2, b3, b4, b5), (c0, c1, c2, _, _, _), j3, j4, _ = columns
    d0, _, d2, d3, d4, d5 = j3
    e0, _, e2, e3, _, e5 = j4
    q0, q1, q2, q3, q4, q5 = qd
    return (
        a0 * q0 + b0 * q1 + c0 * q2 + d0 * q3 + e0 * q4,
        a1 * q0 + b1 * q1 + c1 * q2,
        a2 * q0 + b2 * q1 + c2 * q2 + d2 * q3 + e2 * q4,
        a3 * q0 + b3 * q1 + d3 * q3 + e3 * q4,
        a4 * q0 + b4 * q1 + d4 * q3 - q5,
        a5 * q0 + b5 * q1 + d5 * q3 + e5 * q4,
    )


def joint_torque_floats(columns, wrench) -> tuple[float, ...]:
    """``J_b^T F``: joint torques of a handle wrench ``(force, moment)`` in the handle frame."""
    (a0, a1, a2, a3, a4, a5), (b0, b1, b2, b3, b4, b5), (c0, c1, c2, _, _, _), j3, j4, _ = columns
    d0, _, d2, d3, d4, d5 = j3
    e0, _, e2, e3, _, e5 = j4
    f0, f1, f2, f3, f4, f5 = wrench
    return (
        a0 * f0 + a1 * f1 + a2 * f2 + a3 * f3 + a4 * f4 + a5 * f5,
        b0 * f0 + b1 * f1 + b2 * f2 + b3 * f3 + b4 * f4 + b5 * f5,
        c0 * f0 + c1 * f1 + c2 * f2,
        d0 * f0 + d2 * f2 + d3 * f3 + d4 * f4 + d5 * f5,
        e0 * f0 + e2 * f2 + e3 * f3 + e5 * f5,
        -f4,
    )


def reflected_inertia_floats(columns, mass_kg: float, inertia_kg_m2: float, diagonal) -> tuple[float, ...]:
    """``diag(diagonal) + J_b^T diag(m, m, m, I, I, I) J_b``, the lower triangle row by row (21 floats).

    A body of mass ``m`` and rotational inertia ``I`` (about every axis) held rigidly at the handle, seen at
    the joints, plus the joints' own ``diagonal`` (6 floats).
    """
    (a0, a1, a2, a3, a4, a5), (b0, b1, b2, b3, b4, b5), (c0, c1, c2, _, _, _), j3, j4, _ = columns
    d0, _, d2, d3, d4, d5 = j3
    e0, _, e2, e3, _, e5 = j4
    m, i = mass_kg, inertia_kg_m2
    g0, g1, g2, g3, g4, g5 = diagonal
    return (
        g0 + (m * (a0 * a0 + a1 * a1 + a2 * a2) + i * (a3 * a3 + a4 * a4 + a5 * a5)),
        m * (b0 * a0 + b1 * a1 + b2 * a2) + i * (b3 * a3 + b4 * a4 + b5 * a5),
        g1 + (m * (b0 * b0 + b1 * b1 + b2 * b2) + i * (b3 * b3 + b4 * b4 + b5 * b5)),
        m * (c0 * a0 + c1 * a1 + c2 * a2),
        m * (c0 * b0 + c1 * b1 + c2 * b2),
        g2 + m * (c0 * c0 + c1 * c1 + c2 * c2),
        m * (d0 * a0 + d2 * a2) + i * (d3 * a3 + d4 * a4 + d5 * a5),
        m * (d0 * b0 + d2 * b2) + i * (d3 * b3 + d4 * b4 + d5 * b5),
        m * (d0 * c0 + d2 * c2),
        g3 + (m * (d0 * d0 + d2 * d2) + i * (d3 * d3 + d4 * d4 + d5 * d5)),
        m * (e0 * a0 + e2 * a2) + i * (e3 * a3 + e5 * a5),
        m * (e0 * b0 + e2 * b2) + i * (e3 * b3 + e5 * b5),
        m * (e0 * c0 + e2 * c2),
        m * (e0 * d0 + e2 * d2) + i * (e3 * d3 + e5 * d5),
        g4 + (m * (e0 * e0 + e2 * e2) + i * (e3 * e3 + e5 * e5)),
        -i * a4,
        -i * b4,
        0.0,
        -i * d4,
        0.0,
        g5 + i,
    )
