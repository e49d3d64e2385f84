"""The safety supervisor of report 4.3: independent of the controllers, it watches commands and measurements.

It sits between whatever produced the slave's joint setpoint and the slave, and on every tick decides what
the slave may do. Commands that violate a limit are overridden; failures shut the robot down:

* **Overridden commands.** A setpoint outside the joint limits is clamped to them; a setpoint step faster
  than the joint velocity limits is rate-limited; a commanded tool tip outside the workspace box, or any
  non-finite value in a command, is refused and the slave holds.
* **Watchdog.** No fresh master command for more than ``watchdog_s`` (30 ms, as dVRK and Raven II): the slave
  holds ("link_lost") until commands flow again.
* **Emergency stop.** The operator's stop, a non-finite measurement, a measured contact force above
  ``force_max_n``, a measured joint beyond its limits (by more than ``measured_margin`` of its range), a joint
  faster than ``overspeed`` times its limit, or a measured tip outside the workspace (same margin) latch an
  e-stop: the slave holds where it was. It stays latched until :func:`monitor_step` gets ``reset=True`` while
  every cause is gone; a refused reset is logged. After a reset the slave holds until a command newer than
  the reset arrives, so it never jumps to a stale setpoint.

Every intervention is an :class:`~console.safety.events.Event` on its rising edge (a condition that persists
is logged once, not once per tick). Modes follow the console's operating states: ``following``,
``holding``, ``link_lost``, ``estop``. The limits are parameters: the robot's own come from its kinematics.

One form: every check runs on Python floats (on 3- to 6-vectors a numpy call costs more than all of its
arithmetic), and the values an event names are gathered only when it is logged. :func:`monitor_step` takes
a :class:`Command` and a :class:`Measured`; :func:`monitor_step_floats` takes their fields as plain
sequences or arrays, for a loop that keeps its state in floats.

References: Cavusoglu 1997, section 4.3 and fig. 4.2; dVRK / Raven II watchdog practice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from console.safety.events import DEFAULT_CAPACITY, Event, EventLog

#: No fresh master command for longer than this: the slave holds (same as ``console.config.WATCHDOG_S``).
WATCHDOG_S = 0.030


def _vec(a, name: str) -> np.ndarray:
    # A read-only copy: the float bounds cached from it below must not go stale behind the arrays' back.
    out = np.array(a, dtype=float)
    if out.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {out.shape}")
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class MonitorLimits:
    """What the supervisor enforces. Joint quantities are ``(n,)`` (rad, or m for prismatic joints)."""

    joint_lower: np.ndarray
    joint_upper: np.ndarray
    joint_velocity_max: np.ndarray
    workspace_lower_m: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    workspace_upper_m: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    force_max_n: float = np.inf
    watchdog_s: float = WATCHDOG_S
    #: A measurement this far beyond a limit (fraction of the joint range / workspace size) is a failure,
    #: not noise or a controller overshoot.
    measured_margin: float = 0.02
    #: A measured joint speed this many times its limit is a failure.
    overspeed: float = 1.5
    event_capacity: int = DEFAULT_CAPACITY
    if TYPE_CHECKING:  # set by __post_init__; declared for the checker only, not a dataclass field
        _floats: LimitFloats = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        lo, hi = _vec(self.joint_lower, "joint_lower"), _vec(self.joint_upper, "joint_upper")
        vmax = _vec(self.joint_velocity_max, "joint_velocity_max")
        if not lo.shape == hi.shape == vmax.shape:
            raise ValueError(f"joint limit shapes differ: {lo.shape}, {hi.shape}, {vmax.shape}")
        if not np.all(lo < hi):
            raise ValueError("joint_lower must be below joint_upper for every joint")
        if not np.all(vmax > 0.0):
            raise ValueError("joint_velocity_max must be positive")
        wlo, whi = (
            _vec(self.workspace_lower_m, "workspace_lower_m"),
            _vec(self.workspace_upper_m, "workspace_upper_m"),
        )
        if wlo.shape != (3,) or whi.shape != (3,) or not np.all(wlo < whi):
            raise ValueError("the workspace box needs lower < upper, shape (3,)")
        if not (self.force_max_n > 0.0 and self.watchdog_s > 0.0 and self.overspeed >= 1.0):
            raise ValueError("force_max_n and watchdog_s must be positive, overspeed at least 1")
        for name, value in (("joint_lower", lo), ("joint_upper", hi), ("joint_velocity_max", vmax)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "workspace_lower_m", wlo)
        object.__setattr__(self, "workspace_upper_m", whi)
        object.__setattr__(self, "_floats", LimitFloats(self))


@dataclass(frozen=True)
class Command:
    """A master command as the slave received it: joint setpoint (``setpoint_jp``) and, if known, the tip."""

    time_s: float
    setpoint_jp: np.ndarray
    tip_position_m: np.ndarray | None = None


@dataclass(frozen=True)
class Measured:
    """What the slave's own sensors report this tick."""

    joints: np.ndarray
    joint_velocity: np.ndarray
    tip_position_m: np.ndarray
    force_n: np.ndarray


@dataclass(frozen=True)
class MonitorState:
    last_command_time_s: float = -np.inf
    setpoint_jp: np.ndarray | None = None
    estop: bool = False
    estop_causes: tuple[str, ...] = ()
    #: Commands older than this are stale (set by a reset).
    accept_after_s: float = -np.inf
    #: Conditions currently flagged, so each is logged on its rising edge only.
    active: frozenset[str] = frozenset()
    log: EventLog = field(default_factory=EventLog)

    @staticmethod
    def initial(limits: MonitorLimits) -> MonitorState:
        return MonitorState(log=EventLog(limits.event_capacity))


@dataclass(frozen=True)
class MonitorOutput:
    setpoint_jp: np.ndarray
    mode: str
    holding: bool
    events: tuple[Event, ...]


class LimitFloats:
    """The bounds of a :class:`MonitorLimits` as lists of floats, margins applied: built once per limits
    object, whose arrays are read-only, so the two cannot drift apart."""

    def __init__(self, limits: MonitorLimits):
        lo, hi = limits.joint_lower.tolist(), limits.joint_upper.tolist()
        vmax, margin = limits.joint_velocity_max.tolist(), limits.measured_margin
        w_lo, w_hi = limits.workspace_lower_m.tolist(), limits.workspace_upper_m.tolist()
        self.n = len(lo)
        self.lower, self.upper, self.velocity_max = lo, hi, vmax
        self.box_lo, self.box_hi = w_lo, w_hi
        # Measured values beyond these are failures (the margin tolerates noise and overshoot).
        self.q_fail_lo = [a - margin * (b - a) for a, b in zip(lo, hi, strict=True)]
        self.q_fail_hi = [b + margin * (b - a) for a, b in zip(lo, hi, strict=True)]
        self.qd_fail = [limits.overspeed * v for v in vmax]
        w_tol = [margin * (b - a if math.isfinite(b - a) else 0.0) for a, b in zip(w_lo, w_hi, strict=True)]
        self.tip_fail_lo = [a - t for a, t in zip(w_lo, w_tol, strict=True)]
        self.tip_fail_hi = [b + t for b, t in zip(w_hi, w_tol, strict=True)]


_F64 = np.dtype(np.float64)


def _floats(a, what: str, n: int | None = None) -> list[float]:
    """A sequence of numbers (array, list or tuple) as a list of floats, of length ``n`` when given."""
    if type(a) is np.ndarray:
        out = (a if a.ndim == 1 and a.dtype == _F64 else np.asarray(a, dtype=float).ravel()).tolist()
    else:
        out = [float(x) for x in a]
    if n is not None and len(out) != n:
        raise ValueError(f"{what}: expected {n} values, got {len(out)}")
    return out


def _finite(*seqs: list[float]) -> bool:
    """Every value finite. A sum of finite values is finite unless it overflows: only then (or for a NaN or an
    infinity) are the values looked at one by one."""
    total = 0.0
    for a in seqs:
        total += sum(a)
    return math.isfinite(total) or all(math.isfinite(x) for a in seqs for x in a)


def measured_faults(
    limits: MonitorLimits, measured: Measured, estop_pressed: bool = False
) -> dict[str, dict]:
    """Causes of an emergency stop present in this measurement: ``{cause: values}`` (empty: all clear)."""
    m = measured
    values = _measured_floats(limits, m.joints, m.joint_velocity, m.tip_position_m, m.force_n)
    return _faults(limits._floats, limits.force_max_n, *values, estop_pressed)


def _measured_floats(
    limits: MonitorLimits, q, qd, tip, force
) -> tuple[list[float], list[float], list[float], list[float]]:
    n = limits._floats.n
    return (_floats(q, "joints", n), _floats(qd, "joint velocity", n), _floats(tip, "tip position", 3),
            _floats(force, "force", 3))  # fmt: skip


def _faults(lf: LimitFloats, force_max_n: float, q, qd, tip, force, estop_pressed: bool) -> dict[str, dict]:
    faults: dict[str, dict] = {}
    if estop_pressed:
        faults["operator"] = {}
    if not _finite(q, qd, tip, force):
        faults["non_finite_measurement"] = {}
        return faults
    beyond, fast = [], []
    for i, (x, v, lo, hi, v_fail) in enumerate(
        zip(q, qd, lf.q_fail_lo, lf.q_fail_hi, lf.qd_fail, strict=True)
    ):
        if not lo <= x <= hi:
            beyond.append(i)
        if abs(v) > v_fail:
            fast.append(i)
    if beyond:
        faults["joint_limit"] = {"joints": beyond, "q": [q[i] for i in beyond]}
    if fast:
        faults["overspeed"] = {"joints": fast, "qd": [qd[i] for i in fast]}
    if not all(lo <= x <= hi for x, lo, hi in zip(tip, lf.tip_fail_lo, lf.tip_fail_hi, strict=True)):
        faults["workspace"] = {"tip_position_m": list(tip)}
    fx, fy, fz = force
    f_mag = math.sqrt(fx * fx + fy * fy + fz * fz)
    if f_mag > force_max_n:
        faults["force_limit"] = {"force_n": f_mag, "force_max_n": force_max_n}
    return faults


def monitor_step(
    limits: MonitorLimits,
    state: MonitorState,
    t_s: float,
    dt_s: float,
    command: Command | None,
    measured: Measured,
    *,
    estop_pressed: bool = False,
    reset: bool = False,
) -> tuple[MonitorOutput, MonitorState]:
    """One supervisor tick: the setpoint the slave may use, the operating mode, and the new events."""
    c = command
    return monitor_step_floats(
        limits, state, t_s, dt_s, None if c is None else c.time_s, None if c is None else c.setpoint_jp,
        None if c is None else c.tip_position_m, measured.joints, measured.joint_velocity,
        measured.tip_position_m, measured.force_n, estop_pressed=estop_pressed, reset=reset,
    )  # fmt: skip


def monitor_step_floats(
    limits: MonitorLimits,
    state: MonitorState,
    t_s: float,
    dt_s: float,
    command_time_s: float | None,
    setpoint_jp,
    command_tip_m,
    joints,
    joint_velocity,
    tip_position_m,
    force_n,
    *,
    estop_pressed: bool = False,
    reset: bool = False,
) -> tuple[MonitorOutput, MonitorState]:
    """:func:`monitor_step` with the fields of the :class:`Command` and the :class:`Measured` passed
    directly (lists or tuples of floats, or arrays).

    ``command_time_s=None`` means no command (``setpoint_jp`` and ``command_tip_m`` are then ignored);
    ``command_tip_m`` may be None (tip unknown).
    """
    lf = limits._floats
    q, qd, tip, force = _measured_floats(limits, joints, joint_velocity, tip_position_m, force_n)
    events: list[Event] = []
    active: set[str] = set()
    hold = _floats(state.setpoint_jp, "setpoint", lf.n) if state.setpoint_jp is not None else q
    estop, causes, accept_after = state.estop, state.estop_causes, state.accept_after_s

    faults = _faults(lf, limits.force_max_n, q, qd, tip, force, estop_pressed)
    if faults and not estop:
        estop, causes = True, tuple(sorted(faults))
        # Stop where the robot is, not where a lagging setpoint would take it.
        hold = q if _finite(q) else hold
        values = {"causes": list(causes)} | {f"{c}.{k}": v for c, d in faults.items() for k, v in d.items()}
        events.append(Event(t_s, "estop", f"emergency stop: {', '.join(causes)}", values, "critical"))
    elif estop and reset:
        if faults:
            msg = f"reset refused while {', '.join(sorted(faults))} persists"
            events.append(Event(t_s, "reset_refused", msg, {"causes": sorted(faults)}, "error"))
        else:
            events.append(Event(t_s, "estop_reset", "emergency stop reset", {"causes": list(causes)}, "info"))
            estop, causes, accept_after = False, (), t_s
    if estop:
        last = state.last_command_time_s
        return _finish(state, events, active, hold, "estop", estop, causes, accept_after, last)

    last_time = state.last_command_time_s
    fresh = command_time_s is not None and command_time_s > last_time and command_time_s > accept_after
    setpoint, mode = hold, "holding"
    if fresh:
        assert command_time_s is not None  # fresh: there is a command
        cmd_q = _floats(setpoint_jp, "setpoint_jp")
        cmd_tip = None if command_tip_m is None else _floats(command_tip_m, "command tip", 3)
        if not _finite(cmd_q) or (cmd_tip is not None and not _finite(cmd_tip)):
            # Refused commands are not fresh: the watchdog keeps counting from the last good one.
            fresh = False
            msg = "non-finite command rejected: holding"
            _edge(state, events, active, "non_finite_command", t_s, msg, {"time_s": command_time_s}, "error")
        elif cmd_tip is not None and any(
            not lf.box_lo[i] <= x <= lf.box_hi[i] for i, x in enumerate(cmd_tip)
        ):
            fresh = False
            msg = "command outside the workspace refused: holding"
            _edge(state, events, active, "workspace_limit", t_s, msg, {"tip_position_m": cmd_tip}, "error")
        else:
            if len(cmd_q) != lf.n:
                raise ValueError(f"setpoint_jp: expected {lf.n} values, got {len(cmd_q)}")
            last_time = command_time_s
            setpoint, mode = _limit_joints(lf, state, events, active, t_s, dt_s, cmd_q, hold), "following"
    refused = active & {"non_finite_command", "workspace_limit"}
    if not fresh and last_time > accept_after:
        age_s = t_s - last_time
        if age_s > limits.watchdog_s:
            mode = "link_lost"
            msg = f"no fresh command for {1e3 * age_s:.0f} ms: holding"
            values = {"age_s": age_s, "watchdog_s": limits.watchdog_s}
            _edge(state, events, active, "watchdog", t_s, msg, values, "error")
        elif not refused:
            # Between fresh commands (the master may run slower than the slave): keep following.
            mode = "following"
    if "watchdog" in state.active and fresh:
        events.append(Event(t_s, "watchdog_cleared", "commands flowing again", {}, "info"))
    return _finish(state, events, active, setpoint, mode, estop, causes, accept_after, last_time)


def _edge(
    state: MonitorState, events: list[Event], active: set[str], kind: str, t_s, message, values, severity
):
    """Flag ``kind`` as active this tick; log it only if it was not active on the previous tick."""
    active.add(kind)
    if kind not in state.active:
        events.append(Event(t_s, kind, message, values, severity))


def _limit_joints(lf: LimitFloats, state, events, active, t_s, dt_s, cmd_q, hold) -> list[float]:
    """Clamp a finite setpoint to the joint limits, then rate-limit it from the last allowed setpoint."""
    clamped = [
        hi if c > hi else lo if c < lo else c for c, lo, hi in zip(cmd_q, lf.lower, lf.upper, strict=True)
    ]
    over = [i for i, (a, b) in enumerate(zip(clamped, cmd_q, strict=True)) if a != b]
    if over:
        values = {
            "joints": over,
            "commanded": [cmd_q[i] for i in over],
            "clamped": [clamped[i] for i in over],
        }
        _edge(state, events, active, "joint_limit", t_s, "setpoint clamped to the joint limits", values,
              "warning")  # fmt: skip
    dt = max(float(dt_s), 0.0)
    stepped = []
    for c, h, vmax in zip(clamped, hold, lf.velocity_max, strict=True):
        max_step = vmax * dt
        d = c - h
        stepped.append(h + (-max_step if d < -max_step else max_step if d > max_step else d))
    slowed = [i for i, (s_i, c) in enumerate(zip(stepped, clamped, strict=True))
              if abs(s_i - c) > 1e-12 * (1.0 + abs(c))]  # fmt: skip
    if slowed:
        speed = [(clamped[i] - hold[i]) / max(float(dt_s), 1e-12) for i in slowed]
        msg = "setpoint rate-limited to the joint velocity limits"
        _edge(
            state, events, active, "velocity_limit", t_s, msg, {"joints": slowed, "speed": speed}, "warning"
        )
    return stepped


def _finish(state, events, active, setpoint, mode, estop, causes, accept_after, last_time):
    new_active = frozenset(active | ({"estop"} if estop else set()))
    if (not events and new_active == state.active and last_time == state.last_command_time_s
            and estop == state.estop and state.setpoint_jp is not None
            and setpoint == state.setpoint_jp.tolist()):  # fmt: skip
        new_state = state  # nothing changed: the same state object
    else:
        log = state.log.append(*events) if events else state.log
        new_state = _frozen(type(state), last_command_time_s=last_time, setpoint_jp=np.array(setpoint),
                            estop=estop, estop_causes=causes, accept_after_s=accept_after, active=new_active,
                            log=log)  # fmt: skip
    out = _frozen(MonitorOutput, setpoint_jp=np.array(setpoint), mode=mode, holding=mode != "following",
                  events=tuple(events))  # fmt: skip
    return out, new_state


def _frozen(cls, **fields):
    """An instance of the frozen dataclass ``cls`` with these fields (all of them): its ``__init__`` pays one
    ``object.__setattr__`` per field, and neither class here has a ``__post_init__``, so filling
    ``__dict__`` gives the same object in a fraction of the time."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj
