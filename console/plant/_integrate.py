"""Time integration shared by the plant models: a mass-damper advanced over one sample.

The plant receives its inputs once per loop sample (1 ms) and holds them for the sample, so the natural
discretization of ``m x'' + b x' = f`` is the exact zero-order-hold solution: it is unconditionally stable,
reproduces the damping time constant ``m / b`` exactly and costs a few element-wise operations.

References: standard ZOH discretization of a first-order velocity system, e.g. Franklin, Powell &
Workman, *Digital Control of Dynamic Systems*, 3rd ed., section 4.3.
"""

from __future__ import annotations

import functools

import numpy as np

#: Below this ``b dt / m`` the exponentials are replaced by their series (avoids 0/0 when b = 0).
_SMALL_DECAY = 1e-9


def mass_damper_zoh(
    x: np.ndarray, v: np.ndarray, force: np.ndarray, mass: np.ndarray, damping: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Advance ``mass x'' + damping x' = force`` by ``dt_s`` with ``force`` held constant (exact).

    All arguments broadcast element-wise; ``mass > 0``, ``damping >= 0``. Returns ``(x_new, v_new)``. The
    law is :func:`zoh_coefficients` and :func:`zoh_axis`, whatever the shapes.
    """
    if isinstance(mass, float | int) and isinstance(damping, float | int):
        # Scalar parameters (the loop's tool tip, every tick): the coefficients once per parameter set.
        a, phi1, phi2 = _coefficients(float(mass), float(damping), float(dt_s))
        force, v = np.asarray(force, dtype=float), np.asarray(v, dtype=float)
    else:
        a, phi1, phi2 = zoh_coefficients(mass, damping, dt_s)
        mass = np.asarray(mass, dtype=float)
    return zoh_axis(x, v, force, mass, phi1, phi2, 1.0 - a * phi1)  # e^{-a dt} = 1 - a phi1


def mass_damper_zoh_floats(
    x: list[float], v: list[float], force: list[float], mass: float, damping: float, dt_s: float
) -> tuple[list[float], list[float]]:
    """:func:`mass_damper_zoh` for scalar parameters on lists of floats (the same law, axis by axis)."""
    a, phi1, phi2 = _coefficients(float(mass), float(damping), float(dt_s))
    keep = 1.0 - a * phi1
    x_new, v_new = [], []
    for xi, vi, fi in zip(x, v, force, strict=True):
        xn, vn = zoh_axis(xi, vi, fi, mass, phi1, phi2, keep)
        x_new.append(xn)
        v_new.append(vn)
    return x_new, v_new


def zoh_axis(x, v, force, mass, phi1, phi2, keep):
    """The exact zero-order-hold step (``keep = 1 - a phi1``): ``(x_new, v_new)``, for floats or arrays
    alike (plain arithmetic, so a compiled kernel calls it as well)."""
    acc = force / mass
    return x + v * phi1 + acc * phi2, v * keep + acc * phi1


def zoh_coefficients(mass, damping, dt_s: float):
    """``(a, phi1, phi2)`` of the step, element-wise: the decay rate ``a = b / m``, ``phi1 = (1 - e^{-a dt})
    / a`` and ``phi2 = (dt - phi1) / a``, by their series where ``a dt`` is tiny (no 0/0 at ``b = 0``)."""
    a = np.asarray(damping, dtype=float) / np.asarray(mass, dtype=float)  # decay rate 1/s
    adt = a * dt_s
    small = adt < _SMALL_DECAY  # NaN is not small: it takes the exponential branch
    safe_a = np.where(small, 1.0, a)
    phi1 = np.where(small, dt_s - 0.5 * a * dt_s**2, -np.expm1(-adt) / safe_a)
    phi2 = np.where(small, 0.5 * dt_s**2, (dt_s - phi1) / safe_a)
    return a, phi1, phi2


@functools.lru_cache(maxsize=64)
def _coefficients(mass: float, damping: float, dt_s: float) -> tuple[float, float, float]:
    """:func:`zoh_coefficients` for scalar parameters, as floats, remembered per parameter set."""
    a, phi1, phi2 = zoh_coefficients(mass, damping, dt_s)
    return float(a), float(phi1), float(phi2)
