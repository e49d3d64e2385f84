"""Solve one symmetric positive definite 6 x 6 system in Python floats (the master's joint-space step).

The master integrates ``(M + dt B) qd' = M qd + dt tau`` every tick with a full ``M`` (the hand's inertia
reflected through the Jacobian). ``np.linalg.solve`` costs ~5 us on a 6 x 6 system plus the conversions to
and from arrays; the Cholesky factorization written out below is ~100 flops on floats.
"""

from __future__ import annotations

from math import sqrt


def solve_spd6(a, b) -> tuple[float, ...] | None:
    """``x`` with ``A x = b`` by Cholesky, ``A = L L^T``; None unless ``A`` is positive definite.

    ``a``: the lower triangle of ``A`` row by row, 21 floats (``a00, a10, a11, a20, a21, a22, ...``);
    ``b``: 6 floats. A caller that gets None falls back to a general solver (which raises on a singular
    matrix), so the answer for a well-posed system never depends on which solver ran.
    """
    (a00, a10, a11, a20, a21, a22, a30, a31, a32, a33, a40,
     a41, a42, a43, a44, a50, a51, a52, a53, a54, a55) = a  # fmt: skip
    b0, b1, b2, b3, b4, b5 = b
    # L is stored as l_ij (i > j) and the reciprocals r_i = 1 / l_ii of its diagonal.
    if not a00 > 0.0:
        return None
    r0 = 1.0 / sqrt(a00)
    l10 = a10 * r0
    l20 = a20 * r0
    l30 = a30 * r0
    l40 = a40 * r0
    l50 = a50 * r0
    d1 = a11 - l10 * l10
    if not d1 > 0.0:
        return None
    r1 = 1.0 / sqrt(d1)
    l21 = (a21 - l20 * l10) * r1
    l31 = (a31 - l30 * l10) * r1
    l41 = (a41 - l40 * l10) * r1
    l51 = (a51 - l50 * l10) * r1
    d2 = a22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return None
    r2 = 1.0 / sqrt(d2)
    l32 = (a32 - l30 * l20 - l31 * l21) * r2
    l42 = (a42 - l40 * l20 - l41 * l21) * r2
    l52 = (a52 - l50 * l20 - l51 * l21) * r2
    d3 = a33 - l30 * l30 - l31 * l31 - l32 * l32
    if not d3 > 0.0:
        return None
    r3 = 1.0 / sqrt(d3)
    l43 = (a43 - l40 * l30 - l41 * l31 - l42 * l32) * r3
    l53 = (a53 - l50 * l30 - l51 * l31 - l52 * l32) * r3
    d4 = a44 - l40 * l40 - l41 * l41 - l42 * l42 - l43 * l43
    if not d4 > 0.0:
        return None
    r4 = 1.0 / sqrt(d4)
    l54 = (a54 - l50 * l40 - l51 * l41 - l52 * l42 - l53 * l43) * r4
    d5 = a55 - l50 * l50 - l51 * l51 - l52 * l52 - l53 * l53 - l54 * l54
    if not d5 > 0.0:
        return None
    r5 = 1.0 / sqrt(d5)
    # L y = b, then L^T x = y.
    y0 = b0 * r0
    y1 = (b1 - l10 * y0) * r1
    y2 = (b2 - l20 * y0 - l21 * y1) * r2
    y3 = (b3 - l30 * y0 - l31 * y1 - l32 * y2) * r3
    y4 = (b4 - l40 * y0 - l41 * y1 - l42 * y2 - l43 * y3) * r4
    y5 = (b5 - l50 * y0 - l51 * y1 - l52 * y2 - l53 * y3 - l54 * y4) * r5
    x5 = y5 * r5
    x4 = (y4 - l54 * x5) * r4
    x3 = (y3 - l43 * x4 - l53 * x5) * r3
    x2 = (y2 - l32 * x3 - l42 * x4 - l52 * x5) * r2
    x1 = (y1 - l21 * x2 - l31 * x3 - l41 * x4 - l51 * x5) * r1
    x0 = (y0 - l10 * x1 - l20 * x2 - l30 * x3 - l40 * x4 - l50 * x5) * r0
    return x0, x1, x2, x3, x4, x5
