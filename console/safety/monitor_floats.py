"""The safety supervisor's every-tick case in Python floats (report 4.3; :mod:`console.safety.monitor`).

Almost every tick of the loop is quiet: no e-stop, every measurement within its bounds, the master's
command fresh and within the joint and velocity limits (or no new command and the watchdog not yet
expired). On 3- to 6-vectors each numpy call costs more than all of its arithmetic, so that case is decided
here in floats, with the same IEEE operations per element as the array code, hence the same numbers.
Anything else (a fault, a clamp, a refusal, an event to log, other shapes or types) answers None and the
array code of :func:`console.safety.monitor.monitor_step` handles it and names what happened.

References: Cavusoglu 1997, section 4.3 and fig. 4.2.
"""

from __future__ import annotations

import math

import numpy as np

from console._jit import kernel

_F64 = np.dtype(np.float64)
NONE_ACTIVE: frozenset[str] = frozenset()
_WATCHDOG_ACTIVE = frozenset({"watchdog"})


class LimitFloats:
    """The bounds of a :class:`~console.safety.monitor.MonitorLimits` as floats, margins applied.

    Built once per limits object, whose arrays are read-only, so the two cannot drift apart.
    """

    def __init__(self, limits):
        lo, hi = limits.joint_lower.tolist(), limits.joint_upper.tolist()
        vmax, margin = limits.joint_velocity_max.tolist(), limits.measured_margin
        w_lo, w_hi = limits.workspace_lower_m.tolist(), limits.workspace_upper_m.tolist()
        self.shape = limits.joint_lower.shape
        self.n = len(lo)
        # Measured values beyond these are failures (the margin tolerates noise and overshoot).
        q_fail_lo = [a - margin * (b - a) for a, b in zip(lo, hi, strict=True)]
        q_fail_hi = [b + margin * (b - a) for a, b in zip(lo, hi, strict=True)]
        qd_fail = [limits.overspeed * v for v in vmax]
        self.box_lo, self.box_hi = w_lo, w_hi
        w_tol = [margin * (b - a if math.isfinite(b - a) else 0.0) for a, b in zip(w_lo, w_hi, strict=True)]
        tip_fail_lo = [a - t for a, t in zip(w_lo, w_tol, strict=True)]
        tip_fail_hi = [b + t for b, t in zip(w_hi, w_tol, strict=True)]
        # The array code's |f| is a BLAS dot product, whose rounding may differ in the last bit: this
        # close to the limit the floats do not decide.
        self.force_clear_n = limits.force_max_n * (1.0 - 1e-12)
        self.watchdog_s = limits.watchdog_s
        # Within finite bounds a value is finite, so the finiteness tests can be spared; between infinite
        # ones the comparisons can.
        self.command_bounded = all(map(math.isfinite, lo + hi))
        self.force_bounded = math.isfinite(self.force_clear_n)
        self.command_tip_bounded = all(map(math.isfinite, w_lo + w_hi))
        self.tip_open = all(a == -math.inf and b == math.inf for a, b in zip(w_lo, w_hi, strict=True))
        # The compiled checks' arguments (tuples of floats: one signature per joint count).
        self.clear_bounds = tuple(
            tuple(float(v) for v in b) for b in (q_fail_lo, q_fail_hi, qd_fail, tip_fail_lo, tip_fail_hi)
        )
        self.step_bounds = tuple(tuple(float(v) for v in b) for b in (lo, hi, vmax))
        # Compiled (or loaded from the cache) for this joint count now, not in the loop's first tick.
        zeros = (0.0,) * self.n
        _clear_compiled(zeros, zeros, (0.0,) * len(w_lo), *self.clear_bounds)
        _steps_compiled(0.0, zeros, zeros, *self.step_bounds)


def floats(a) -> list[float] | tuple[float, ...] | None:
    """A 1-D float64 array as a list, a list or tuple of floats as it is; None for anything else."""
    if type(a) is np.ndarray:
        return a.tolist() if a.dtype == _F64 and a.ndim == 1 else None
    if type(a) is list or type(a) is tuple:
        for x in a:
            if type(x) is not float:
                return None
        return a
    return None


def finite(*seqs) -> bool:
    """Every value finite: a NaN or an infinity makes the sum non-finite (an overflow of finite values
    gives a false alarm, which the array code then settles)."""
    s = 0.0
    for a in seqs:
        s += sum(a)
    return s - s == 0.0


def clear(lf: LimitFloats, q, qd, tip) -> bool:
    """Finite joints, joint speeds and tip, all within the failure bounds (compiled, :func:`clear_floats`)."""
    if not (len(q) == len(qd) == lf.n and len(tip) == len(lf.box_lo)):
        raise ValueError(f"expected {lf.n} joints and a 3-vector tip, got {len(q)}, {len(qd)}, {len(tip)}")
    return _clear_compiled(tuple(q), tuple(qd), tuple(tip), *lf.clear_bounds)


def clear_floats(q, qd, tip, q_lo, q_hi, qd_max, tip_lo, tip_hi) -> bool:
    """:func:`clear` on tuples of floats of matching lengths: every value finite and within its bounds
    (``|qd_i| <= qd_max_i`` exactly; an infinite bound passes every finite value)."""
    for i in range(len(q)):
        qi, vi, v = q[i], qd[i], qd_max[i]
        # Finite and in range: a NaN fails every comparison, an infinity the finiteness test.
        if not (math.isfinite(qi) and math.isfinite(vi) and q_lo[i] <= qi <= q_hi[i] and -v <= vi <= v):
            return False
    for i in range(len(tip)):
        ti = tip[i]
        if not (math.isfinite(ti) and tip_lo[i] <= ti <= tip_hi[i]):
            return False
    return True


def _in_box(tip, lower, upper, bounded: bool, unbounded: bool) -> bool:
    if unbounded:
        return finite(tip)
    if not (bounded or finite(tip)):
        return False
    for ti, lo, hi in zip(tip, lower, upper, strict=True):
        if not lo <= ti <= hi:
            return False
    return True


def steps(lf: LimitFloats, dt_s, cmd_q, hold) -> list[float] | None:
    """The setpoint rate-limited from ``hold`` when neither the joint nor the velocity limit acts."""
    out = stepped_array(lf, dt_s, cmd_q, hold)
    return None if out is None else out.tolist()


def stepped_array(lf: LimitFloats, dt_s, cmd_q, hold) -> np.ndarray | None:
    """:func:`steps` as a new array (compiled, :func:`steps_floats`)."""
    if not len(cmd_q) == len(hold) == lf.n:
        raise ValueError(f"expected {lf.n} joints, got {len(cmd_q)} commanded and {len(hold)} held")
    return _steps_compiled(max(float(dt_s), 0.0), tuple(cmd_q), tuple(hold), *lf.step_bounds)


def steps_floats(dt, cmd_q, hold, lower, upper, velocity_max):
    """:func:`steps` on tuples of floats of matching lengths (``dt >= 0``): a new array, or None."""
    out = np.empty(len(cmd_q))
    for i in range(len(cmd_q)):
        c, h, vmax = cmd_q[i], hold[i], velocity_max[i]
        if not lower[i] <= c <= upper[i]:
            return None
        max_step = vmax * dt
        d = c - h
        stepped = h + (-max_step if d < -max_step else max_step if d > max_step else d)
        if abs(stepped - c) > 1e-12 * (1.0 + abs(c)):
            return None
        out[i] = stepped
    return out


_clear_compiled = kernel(clear_floats)
_steps_compiled = kernel(steps_floats)


def quiet_tick(lf: LimitFloats, state, t_s, dt_s, cmd_time_s, cmd_q, cmd_tip, q, qd, tip, force):
    """A tick without an e-stop or an event: ``(setpoint_jp, mode, active, last_command_time_s)``.

    ``setpoint_jp`` is a new array for the new state, or None when the state stays exactly as it is; the
    caller has checked that no e-stop is latched or requested. None when the tick needs the array code.
    """
    q, qd, tip, force = floats(q), floats(qd), floats(tip), floats(force)
    if q is None or qd is None or tip is None or force is None:
        return None
    if not (
        len(q) == len(qd) == lf.n and len(tip) == len(force) == 3 and (lf.force_bounded or finite(force))
    ):
        return None
    fx, fy, fz = force
    if not (math.sqrt(fx * fx + fy * fy + fz * fz) <= lf.force_clear_n and clear(lf, q, qd, tip)):
        return None
    last, accept_after, active, hold = (
        state.last_command_time_s, state.accept_after_s, state.active, state.setpoint_jp,
    )  # fmt: skip
    if cmd_time_s is not None and cmd_time_s > last and cmd_time_s > accept_after:
        if "watchdog" in active:
            return None  # commands flow again: an event
        if hold is None:
            hold = q
        elif type(hold) is np.ndarray and hold.shape == lf.shape and hold.dtype == _F64:
            hold = hold.tolist()
        else:
            return None
        cmd_q = floats(cmd_q)
        if cmd_q is None or len(cmd_q) != lf.n or not (lf.command_bounded or finite(cmd_q)):
            return None
        if cmd_tip is not None:
            cmd_tip = floats(cmd_tip)
            if cmd_tip is None or len(cmd_tip) != 3:
                return None
            # Within the box itself (no margin): a command tip must be finite either way.
            if not _in_box(cmd_tip, lf.box_lo, lf.box_hi, lf.command_tip_bounded, lf.tip_open):
                return None
        stepped = stepped_array(lf, dt_s, cmd_q, hold)
        return None if stepped is None else (stepped, "following", NONE_ACTIVE, cmd_time_s)
    if last > accept_after:
        if t_s - last > lf.watchdog_s:
            if "watchdog" not in active:
                return None  # the link just went quiet: an event
            mode, new_active = "link_lost", _WATCHDOG_ACTIVE
        else:
            mode, new_active = "following", NONE_ACTIVE  # between the commands of a slower master
    else:
        mode, new_active = "holding", NONE_ACTIVE
    if hold is None:
        return np.array(q), mode, new_active, last
    if new_active == active and type(hold) is np.ndarray and hold.dtype == _F64:
        return None, mode, active, last
    return np.array(hold, dtype=float), mode, new_active, last
