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

    All arguments broadcast element-wise; ``mass > 0``, ``damping >= 0``. Returns ``(x_new, v_new)``.
    """
    if isinstance(mass, float | int) and isinstance(damping, float | int):
        # Scalar parameters (the loop's tool tip, every tick): the coefficients once per parameter set.
        a, phi1, phi2 = _coefficients(float(mass), float(damping), float(dt_s))
        acc = np.asarray(force, dtype=float) / mass
        v = np.asarray(v, dtype=float)
        return x + v * phi1 + acc * phi2, v * (1.0 - a * phi1) + acc * phi1
    mass = np.asarray(mass, dtype=float)
    a = np.asarray(damping, dtype=float) / mass  # decay rate 1/s
    adt = a * dt_s
    if np.all(adt >= _SMALL_DECAY):
        # phi1 = (1 - e^{-a dt}) / a, phi2 = (dt - phi1) / a
        phi1 = -np.expm1(-adt) / a
        phi2 = (dt_s - phi1) / a
    else:  # series for a -> 0: dt - a dt^2/2, dt^2/2
        small = adt < _SMALL_DECAY
        safe_a = np.where(small, 1.0, a)
        phi1 = np.where(small, dt_s - 0.5 * a * dt_s**2, -np.expm1(-adt) / safe_a)
        phi2 = np.where(small, 0.5 * dt_s**2, (dt_s - phi1) / safe_a)
    acc = force / mass
    v_new = v * (1.0 - a * phi1) + acc * phi1  # e^{-a dt} = 1 - a phi1
    x_new = x + v * phi1 + acc * phi2
    return x_new, v_new


def mass_damper_zoh_floats(
    x: list[float], v: list[float], force: list[float], mass: float, damping: float, dt_s: float
) -> tuple[list[float], list[float]]:
    """:func:`mass_damper_zoh` for scalar parameters on lists of floats (bit-identical: the same
    operations in the same order, without the arrays)."""
    a, phi1, phi2 = _coefficients(float(mass), float(damping), float(dt_s))
    keep = 1.0 - a * phi1
    x_new, v_new = [], []
    for xi, vi, fi in zip(x, v, force, strict=True):
        xn, vn = zoh_axis(xi, vi, fi, mass, phi1, phi2, keep)
        x_new.append(xn)
        v_new.append(vn)
    return x_new, v_new


def zoh_axis(x: float, v: float, force: float, mass: float, phi1: float, phi2: float, keep: float):
    """One axis of :func:`mass_damper_zoh_floats` (``keep = 1 - a phi1``): ``(x_new, v_new)``; floats only,
    so a compiled tick calls it as well."""
    acc = force / mass
    return x + v * phi1 + acc * phi2, v * keep + acc * phi1


@functools.lru_cache(maxsize=64)
def _coefficients(mass: float, damping: float, dt_s: float) -> tuple[float, float, float]:
    """``(a, phi1, phi2)`` of :func:`mass_damper_zoh` for scalar parameters, computed by its array path."""
    a = np.asarray(damping, dtype=float) / np.asarray(mass, dtype=float)
    adt = a * dt_s
    if not adt < _SMALL_DECAY:  # NaN takes this branch too, as in the array path
        phi1 = -np.expm1(-adt) / a
        phi2 = (dt_s - phi1) / a
    else:
        phi1, phi2 = dt_s - 0.5 * a * dt_s**2, 0.5 * dt_s**2
    return float(a), float(phi1), float(phi2)
