"""Joint PID controllers of section 4.2, vectorized over joints and a batch.

Section 4.2: "A small dead-band is put at the error signal for linear joints to avoid oscillations due to
backlash. Anti-windup integral terms (with saturation) are used in the PID controllers." Per element:

    e     = deadband(r - y, w)                      dead-band of half-width w (0 disables)
    P     = kp e
    D[k]  = (Tf D[k-1] - kd (y[k] - y[k-1])) / (Tf + dt)   derivative on the measurement, low-passed
    u*    = P + I + D + u_ff,   u = clip(u*, u_min, u_max)
    I    <- clip(I + ki e dt, I_min, I_max)           unless held by conditional integration

The integrator is stored as the integral *term* (output units), so its clamp is in output units and a gain
change does not bump the output. Conditional integration holds it while the output is saturated and the
error would drive it further into saturation. Derivative on the measurement gives no kick on setpoint steps.
The dead-band is the continuous one, ``sign(e) max(|e| - w, 0)``: no jump at the band's edge.

A naive PID (what anti-windup is compared with) is ``integrator_limit_si=inf, conditional_integration=False``.

References: Cavusoglu (1997) section 4.2; K. J. Astrom and T. Hagglund, *Advanced PID Control* (2006),
sections 3.3-3.5 (derivative filtering, set-point weighting, integrator windup).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from console._jit import kernel
from console.plant._memo import last_by_identity


@dataclass(frozen=True)
class PIDParams:
    """Gains and limits; every field broadcasts against the controlled array ``(*batch, n)``.

    Units follow the joint: for a lead screw ``kp`` is N m of motor torque per m of error, and so on.
    """

    kp: float | tuple[float, ...] | np.ndarray = 1.0
    ki: float | tuple[float, ...] | np.ndarray = 0.0
    kd: float | tuple[float, ...] | np.ndarray = 0.0
    #: Time constant of the derivative's first-order filter (0: raw backward difference).
    derivative_filter_s: float | tuple[float, ...] | np.ndarray = 0.0
    output_min_si: float | tuple[float, ...] | np.ndarray = -math.inf
    output_max_si: float | tuple[float, ...] | np.ndarray = math.inf
    #: Clamp of the integral term, symmetric, in output units (inf: unclamped).
    integrator_limit_si: float | tuple[float, ...] | np.ndarray = math.inf
    #: Hold the integrator while the output saturates in the direction the error pushes.
    conditional_integration: bool | tuple[bool, ...] | np.ndarray = True
    #: Half-width of the error dead-band (joint units; 0: none). Section 4.2, against backlash.
    deadband_si: float | tuple[float, ...] | np.ndarray = 0.0


class PIDState(NamedTuple):
    integral_si: np.ndarray  # integral term, output units
    derivative_si: np.ndarray  # filtered derivative term, output units
    y_prev_si: np.ndarray  # last measurement


class PIDOutput(NamedTuple):
    u_si: np.ndarray  # saturated output
    u_unsaturated_si: np.ndarray
    saturated: np.ndarray  # bool
    error_si: np.ndarray  # error after the dead-band


def init(y0_si: np.ndarray, integral_si: np.ndarray | float = 0.0) -> PIDState:
    """Start at measurement ``y0_si`` (no derivative kick on the first sample) with a given integral."""
    y0 = np.asarray(y0_si, dtype=float).copy()
    return PIDState(
        np.broadcast_to(np.asarray(integral_si, dtype=float), y0.shape).copy(), np.zeros_like(y0), y0
    )


def step(
    params: PIDParams,
    state: PIDState,
    setpoint_si: np.ndarray,
    measurement_si: np.ndarray,
    dt_s: float,
    feedforward_si: np.ndarray | float = 0.0,
) -> tuple[PIDState, PIDOutput]:
    """One controller sample; returns the new state and the output to apply over the next sample."""
    if dt_s <= 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    fast = _step_floats(params, state, setpoint_si, measurement_si, dt_s, feedforward_si)
    if fast is not None:
        return fast
    # A batch (or array-valued parameters): the same law, element by element, compiled.
    inputs = [np.asarray(a, dtype=float) for a in (*state, setpoint_si, measurement_si, feedforward_si)]
    fields = [np.asarray(getattr(params, f), dtype=float) for f in _FIELDS]
    shape = np.broadcast_shapes(*(a.shape for a in inputs), *(f.shape for f in fields))
    x = np.stack([np.broadcast_to(a, shape).ravel() for a in inputs])
    constants = np.stack([np.broadcast_to(f, shape).ravel() for f in fields])
    out = np.empty((7, x.shape[1]))
    _axes_batch(constants, x, float(dt_s), out)
    integral, d, y, u, u_star, saturated, e = (row.reshape(shape) for row in out)
    return PIDState(integral, d, y), PIDOutput(u, u_star, saturated != 0.0, e)


# The law is axis_step, in floats. One unbatched ``(n,)`` controller with hashable parameters (the loop's
# case) runs it as Python floats (on four joints each numpy call costs more than its arithmetic); a batch runs
# it compiled, element by element (_axes_batch).

_FIELDS = ("kp", "ki", "kd", "derivative_filter_s", "output_min_si", "output_max_si", "integrator_limit_si",
           "conditional_integration", "deadband_si")  # fmt: skip


@functools.lru_cache(maxsize=16)
def _per_joint(params: PIDParams, n: int) -> tuple[tuple, ...]:
    """Each joint's parameters as floats (and the flag as a bool), in the order of ``_FIELDS``; () if the
    parameters do not broadcast to ``(n,)``."""
    try:
        cols = [np.broadcast_to(np.asarray(getattr(params, f)), (n,)).tolist() for f in _FIELDS]
    except ValueError:
        return ()
    return tuple(
        (*(float(v) for v in row[:7]), bool(row[7]), float(row[8])) for row in zip(*cols, strict=True)
    )


#: :func:`_per_joint` for the loop: its last answer by the parameters' identity, () for array-valued ones.
_joints_of = last_by_identity(_per_joint)


def _step_floats(params, state, setpoint_si, measurement_si, dt_s, feedforward_si):
    """:func:`step` for one ``(n,)`` controller with hashable parameters; None when that does not apply."""
    cols = [np.asarray(c) for c in (*state, setpoint_si, measurement_si)]
    n = cols[0].shape[0] if cols[0].ndim == 1 else 0
    if n == 0 or any(c.shape != (n,) for c in cols):
        return None
    ff = np.asarray(feedforward_si)
    if ff.shape not in ((), (n,)):
        return None
    out = step_lists(params, *(c.tolist() for c in cols), dt_s, ff.item() if ff.ndim == 0 else ff.tolist())
    if out is None:
        return None
    integral, deriv, y, u, u_star, saturated, e = (np.array(c) for c in out)
    return PIDState(integral, deriv, y), PIDOutput(u, u_star, saturated, e)


def step_lists(params: PIDParams, integral, derivative, y_prev, setpoint, measurement, dt_s, feedforward=0.0):
    """:func:`step` on sequences of floats, one entry per joint, for a caller that keeps its state in floats.

    ``feedforward`` is one float or one per joint. Returns ``(integral, derivative, y, u, u_unsaturated,
    saturated, error)`` as tuples, or None when the parameters have no float form (array-valued, or not
    broadcasting to the joints). ``dt_s`` must be positive (:func:`step` checks it).
    """
    n = len(integral)
    if len(derivative) != n or len(y_prev) != n or len(setpoint) != n or len(measurement) != n:
        return None
    joints = _joints_of(params, n)
    if not joints:
        return None
    ffs = (feedforward,) * n if isinstance(feedforward, float | int) else feedforward
    if len(ffs) != n:
        return None
    cols: tuple[list, ...] = ([], [], [], [], [], [], [])
    for (kp, ki, kd, tf, u_min, u_max, lim, cond, w), integ, d_prev, yp, r, y, f in zip(
        joints, integral, derivative, y_prev, setpoint, measurement, ffs, strict=True
    ):
        out = axis_step(kp, ki, kd, tf, u_min, u_max, lim, cond, w, integ, d_prev, yp, r, float(y), f, dt_s)
        for col, value in zip(cols, out, strict=True):
            col.append(value)
    return tuple(tuple(c) for c in cols)


def axis_step(kp, ki, kd, tf, u_min, u_max, lim, cond, w, integ, d_prev, yp, r, y, f, dt_s):
    """One joint of :func:`step_lists` (its parameters as :func:`_per_joint` gives them), in floats; also
    compiled as it is into the loop's servo kernel (:mod:`console.devices.servo_kernel`).

    Returns ``(integral, derivative, y, u, u_unsaturated, saturated, error)``.
    """
    # Dead-band and clips written out (the sign of a zero error kept as np.sign would keep it).
    e = r - y
    if e > 0:
        e = e - w if e > w else 0.0
    elif e < 0:
        e = e + w if e < -w else -0.0  # the sign of np.sign(e) * 0.0
    d = (tf * d_prev - kd * (y - yp)) / (tf + dt_s)
    u_star = kp * e + integ + d + f
    u = u_min if u_star < u_min else u_star
    if u > u_max:
        u = u_max
    high, low = u_star > u, u_star < u
    grow = ki * e * dt_s
    if cond and ((high and grow > 0) or (low and grow < 0)):
        grow = 0.0
    integ = integ + grow
    if integ < -lim:
        integ = -lim
    return (lim if integ > lim else integ), d, y, u, u_star, high or low, e


#: :func:`axis_step` compiled (console._jit): the batch below and the loop's servo kernel call it.
compiled_axis_step = kernel(axis_step)


@kernel
def _axes_batch(constants, x, dt_s, out):
    """:func:`axis_step` for every column: ``constants`` the fields of :data:`_FIELDS` (9 rows), ``x`` the
    integral, derivative, last measurement, setpoint, measurement and feedforward (6 rows); ``out`` the 7
    results (the saturation flag as 1.0 or 0.0)."""
    c = constants
    for i in range(x.shape[1]):
        integ, d, y, u, u_star, saturated, e = compiled_axis_step(
            c[0, i], c[1, i], c[2, i], c[3, i], c[4, i], c[5, i], c[6, i], c[7, i] != 0.0, c[8, i],
            x[0, i], x[1, i], x[2, i], x[3, i], x[4, i], x[5, i], dt_s,
        )  # fmt: skip
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = integ, d, y, u, u_star
        out[5, i], out[6, i] = 1.0 if saturated else 0.0, e
