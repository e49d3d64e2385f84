"""The safe set of the 1-DOF force-bounding game, report section 6.2, in closed form.

State: contact force ``F >= 0`` and velocity ``v`` into the surface (positive pushes in). Plant (6.5):
``m v' = tau - F``, ``F' = k v`` while in contact, ``tau in [-tau_m, tau_m]``, ``k in [k_min, k_max]`` chosen
by the opponent. With ``tau`` held constant the motion conserves ``k m v^2 + (F - tau)^2``, which gives the
extreme forces (6.10) and (6.18)::

    F_peak = tau + sqrt(k m v^2 + (tau - F)^2)        F_least = tau - sqrt(k m v^2 + (tau - F)^2)

Both are monotone in ``k`` and ``tau``, so the saddle point is ``k* = k_max`` with ``tau* = -tau_m`` against
the upper bound (6.11)-(6.12) and ``tau* = +tau_m`` against the lower bound (6.19)-(6.20), and the safe set is
(6.14), (6.22), together (6.23)::

    v <= sqrt(((tau_m + F_max)^2 - (tau_m + F)^2) / (m k_max))        (6.14), for F <= F_max
    v >= -sqrt(((tau_m - F_min)^2 - (tau_m - F)^2) / (m k_max))       (6.22), for F_min <= F, F_min <= tau_m

These are the report's formulas, re-derived: each was checked numerically (braking at ``-tau_m`` from the
upper boundary peaks at exactly ``F_max``, pushing at ``+tau_m`` from the lower one bottoms out at exactly
``F_min``, see tests/safety). The boundary does not depend on ``k_min``: a softer surface only slows the
force down, the opponent's best play is always the stiffest surface. Invariance holds for every ``k`` in the
range, not only ``k_max``: along the saddle control ``d/dt [k_max m v^2 + (tau_m + F)^2] = 2 v (tau_m + F)
(k - k_max) <= 0`` for ``v > 0``, and symmetrically for the lower boundary.

The margins ``upper_margin_n`` and ``lower_margin_n`` are the force the saddle control would end at, minus the
bound: safe means ``upper <= 0`` and ``lower >= 0``. They are what the switching law tests.

References: Cavusoglu 1997, eqs. (6.10), (6.13)-(6.14), (6.18), (6.21)-(6.23).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from console.safety.hybrid import SafetyParams


def peak_force_n(f_n, v_m_s, tau_n, k_n_per_m, m_kg):
    """Largest contact force reached with ``tau_n`` held from state ``(f_n, v_m_s)``, eq. (6.10)."""
    f, v, tau = (np.asarray(a, dtype=float) for a in (f_n, v_m_s, tau_n))
    return tau + np.sqrt(k_n_per_m * m_kg * v * v + (tau - f) ** 2)


def least_force_n(f_n, v_m_s, tau_n, k_n_per_m, m_kg):
    """Smallest contact force reached with ``tau_n`` held (negative: contact lost), eq. (6.18)."""
    f, v, tau = (np.asarray(a, dtype=float) for a in (f_n, v_m_s, tau_n))
    return tau - np.sqrt(k_n_per_m * m_kg * v * v + (tau - f) ** 2)


def upper_margin_n(p: SafetyParams, f_n, v_m_s):
    """Peak force under the saddle play (``-tau_m``, ``k_max``) minus ``F_max``, eq. (6.13); safe if <= 0.

    Only motion into the surface can raise the force, hence ``max(v, 0)``; for ``v <= 0`` the margin is just
    ``F - F_max``.
    """
    v_in = np.maximum(np.asarray(v_m_s, dtype=float), 0.0)
    return peak_force_n(f_n, v_in, -p.tau_max_n, p.k_max_n_per_m, p.m_kg) - p.f_max_n


def lower_margin_n(p: SafetyParams, f_n, v_m_s):
    """Least force under the saddle play (``+tau_m``, ``k_max``) minus ``F_min``, eq. (6.21); safe if >= 0."""
    v_out = np.minimum(np.asarray(v_m_s, dtype=float), 0.0)
    return least_force_n(f_n, v_out, p.tau_max_n, p.k_max_n_per_m, p.m_kg) - p.f_min_n


def upper_speed_m_s(p: SafetyParams, f_n):
    """Upper boundary of the safe set, eq. (6.14): largest velocity into the surface at force ``f_n``.

    Negative where ``f_n > F_max`` (no velocity is safe there); then the value is minus the outward speed
    that the saddle play would need, so the curve continues through ``F_max`` without a jump.
    """
    tm = p.tau_max_n
    y = ((tm + p.f_max_n) ** 2 - (tm + np.asarray(f_n, dtype=float)) ** 2) / (p.m_kg * p.k_max_n_per_m)
    return np.sign(y) * np.sqrt(np.abs(y))


def lower_speed_m_s(p: SafetyParams, f_n):
    """Lower boundary of the safe set, eq. (6.22): fastest safe motion out of the surface (a negative speed).

    Positive where ``f_n < F_min`` (the force must be rising already), continuing the curve through ``F_min``.
    """
    tm = p.tau_max_n
    y = ((tm - p.f_min_n) ** 2 - (tm - np.asarray(f_n, dtype=float)) ** 2) / (p.m_kg * p.k_max_n_per_m)
    return -np.sign(y) * np.sqrt(np.abs(y))


def approach_speed_m_s(p: SafetyParams) -> float:
    """Largest speed at which a free tool may touch the surface, eq. (6.14) with ``F(0) = 0``."""
    return float(upper_speed_m_s(p, 0.0))


def safe_set_boundary(p: SafetyParams, n: int = 101) -> dict[str, list[float] | float]:
    """The safe set's boundary for a plot of velocity against contact force, JSON-ready.

    ``contact_*``: both boundaries over ``[F_min, F_max]`` (6.23); ``approach_*``: the approach-phase bound
    over ``[0, F_min]`` where only the ``F_max`` part applies; ``outline_*``: the contact set as one closed
    polygon (upper boundary left to right, lower boundary back), ready to fill.
    """
    if n < 2:
        raise ValueError(f"n must be at least 2, got {n}")
    f = np.linspace(p.f_min_n, p.f_max_n, n)
    up = upper_speed_m_s(p, f)
    lo = lower_speed_m_s(p, f)
    f_app = np.linspace(0.0, p.f_min_n, max(2, n // 10))
    outline_f = np.concatenate([f, f[::-1], f[:1]])
    outline_v = np.concatenate([up, lo[::-1], up[:1]])
    return {
        "contact_force_n": f.tolist(),
        "contact_upper_m_s": up.tolist(),
        "contact_lower_m_s": lo.tolist(),
        "approach_force_n": f_app.tolist(),
        "approach_upper_m_s": upper_speed_m_s(p, f_app).tolist(),
        "outline_force_n": outline_f.tolist(),
        "outline_velocity_m_s": outline_v.tolist(),
        "approach_speed_m_s": approach_speed_m_s(p),
        "f_min_n": p.f_min_n,
        "f_max_n": p.f_max_n,
    }


def state_point(
    p: SafetyParams, f_n: float, v_m_s: float, in_contact: bool
) -> dict[str, float | bool | None]:
    """Where the tool is on the safe-set plot, with its distance to each boundary (positive: inside).

    ``to_lower_m_s`` is None in the approach phase, where the lower boundary is not enforced.
    """
    f = float(max(f_n, 0.0))
    v = float(v_m_s)
    to_upper = float(upper_speed_m_s(p, f)) - v
    to_lower = v - float(lower_speed_m_s(p, f)) if in_contact else None
    inside = bool(upper_margin_n(p, f, v) <= 0.0) and (not in_contact or bool(lower_margin_n(p, f, v) >= 0.0))
    return {
        "force_n": f,
        "velocity_m_s": v,
        "in_contact": bool(in_contact),
        "to_upper_m_s": to_upper,
        "to_lower_m_s": to_lower,
        "inside": inside,
    }
