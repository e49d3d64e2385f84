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

A tick with nothing to log is decided in Python floats (:mod:`console.safety.monitor_floats`), every other
tick by the array code here; :func:`monitor_step_floats` takes the command's and the measurement's fields
as plain sequences, for a loop that keeps its state in floats.

References: Cavusoglu 1997, section 4.3 and fig. 4.2; dVRK / Raven II watchdog practice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from console.safety import monitor_floats as fl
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
        object.__setattr__(self, "_floats", fl.LimitFloats(self))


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


def measured_faults(
    limits: MonitorLimits, measured: Measured, estop_pressed: bool = False
) -> dict[str, dict]:
    """Causes of an emergency stop present in this measurement: ``{cause: values}`` (empty: all clear)."""
    faults: dict[str, dict] = {}
    if estop_pressed:
        faults["operator"] = {}
    q, qd, tip, force = (
        np.asarray(a, dtype=float)
        for a in (measured.joints, measured.joint_velocity, measured.tip_position_m, measured.force_n)
    )
    flat = force.ravel()
    f_mag = math.sqrt(float(flat.dot(flat)))  # what np.linalg.norm computes for a real vector
    if math.isfinite(f_mag) and f_mag <= limits.force_max_n and _all_clear(limits, q, qd, tip):
        return faults
    if not all(np.all(np.isfinite(a)) for a in (q, qd, tip, force)):
        faults["non_finite_measurement"] = {}
        return faults
    lower, upper = limits.joint_lower, limits.joint_upper
    tol = limits.measured_margin * (upper - lower)
    beyond = (q < lower - tol) | (q > upper + tol)
    if beyond.any():
        faults["joint_limit"] = {"joints": np.flatnonzero(beyond), "q": q[beyond]}
    fast = np.abs(qd) > limits.overspeed * limits.joint_velocity_max
    if fast.any():
        faults["overspeed"] = {"joints": np.flatnonzero(fast), "qd": qd[fast]}
    w_lo, w_hi = limits.workspace_lower_m, limits.workspace_upper_m
    size = w_hi - w_lo
    size = np.where(np.isfinite(size), size, 0.0)
    wtol = limits.measured_margin * size
    if (tip < w_lo - wtol).any() or (tip > w_hi + wtol).any():
        faults["workspace"] = {"tip_position_m": tip}
    if f_mag > limits.force_max_n:
        faults["force_limit"] = {"force_n": f_mag, "force_max_n": limits.force_max_n}
    return faults


def _all_clear(limits: MonitorLimits, q: np.ndarray, qd: np.ndarray, tip: np.ndarray) -> bool:
    """True when the joint, speed and workspace tests of :func:`measured_faults` all pass (finite values
    within every bound), decided in floats: the every-tick case, without a dozen numpy calls on 3-6
    elements. Anything else (a fault, a NaN, other shapes) is left to the array code, which names it."""
    shape = limits.joint_lower.shape
    if q.shape != shape or qd.shape != shape or tip.shape != (3,):
        return False
    return fl.clear(limits._floats, q.tolist(), qd.tolist(), tip.tolist())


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
    if not (estop_pressed or state.estop):
        c = command
        quiet = _quiet(limits, state, t_s, dt_s, None if c is None else c.time_s,
                       None if c is None else c.setpoint_jp, None if c is None else c.tip_position_m,
                       measured.joints, measured.joint_velocity, measured.tip_position_m,
                       measured.force_n)  # fmt: skip
        if quiet is not None:
            return quiet
    return _array_step(limits, state, t_s, dt_s, command, measured, estop_pressed, reset)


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
    directly (lists or tuples of floats, or arrays): the same results without building the two objects.

    ``command_time_s=None`` means no command (``setpoint_jp`` and ``command_tip_m`` are then ignored);
    ``command_tip_m`` may be None (tip unknown).
    """
    if not (estop_pressed or state.estop):
        quiet = _quiet(limits, state, t_s, dt_s, command_time_s, setpoint_jp, command_tip_m,
                       joints, joint_velocity, tip_position_m, force_n)  # fmt: skip
        if quiet is not None:
            return quiet
    command = None if command_time_s is None else Command(command_time_s, setpoint_jp, command_tip_m)
    measured = Measured(joints, joint_velocity, tip_position_m, force_n)
    return _array_step(limits, state, t_s, dt_s, command, measured, estop_pressed, reset)


def _quiet(limits, state, t_s, dt_s, *values) -> tuple[MonitorOutput, MonitorState] | None:
    """The tick in floats when nothing is to be logged (:mod:`console.safety.monitor_floats`), or None."""
    if type(state) is not MonitorState:
        return None
    quiet = fl.quiet_tick(limits._floats, state, t_s, dt_s, *values)
    if quiet is None:
        return None
    setpoint, mode, active, last_time = quiet
    if setpoint is None:
        return _new_output(state.setpoint_jp.copy(), mode), state
    return _new_output(setpoint.copy(), mode), _new_state(last_time, setpoint, state, active)


# The frozen dataclasses' __init__ pays one object.__setattr__ per field; neither class has a
# __post_init__, so filling __dict__ gives the same objects in half the time.


def _new_state(last_time, setpoint, state: MonitorState, active) -> MonitorState:
    """The state after a quiet tick: no e-stop, nothing logged."""
    s = object.__new__(MonitorState)
    d = s.__dict__
    d["last_command_time_s"], d["setpoint_jp"], d["estop"], d["estop_causes"] = last_time, setpoint, False, ()
    d["accept_after_s"], d["active"], d["log"] = state.accept_after_s, active, state.log
    return s


def _new_output(setpoint: np.ndarray, mode: str) -> MonitorOutput:
    out = object.__new__(MonitorOutput)
    d = out.__dict__
    d["setpoint_jp"], d["mode"], d["holding"], d["events"] = setpoint, mode, mode != "following", ()
    return out


def _array_step(limits, state, t_s, dt_s, command, measured, estop_pressed, reset):
    """:func:`monitor_step` on arrays: every case, and the events that name what happened."""
    events: list[Event] = []
    active: set[str] = set()
    q_meas = np.asarray(measured.joints, dtype=float)
    hold = state.setpoint_jp if state.setpoint_jp is not None else q_meas.copy()
    estop, causes, accept_after = state.estop, state.estop_causes, state.accept_after_s

    faults = measured_faults(limits, measured, estop_pressed)
    if faults and not estop:
        estop, causes = True, tuple(sorted(faults))
        # Stop where the robot is, not where a lagging setpoint would take it.
        hold = q_meas.copy() if np.all(np.isfinite(q_meas)) else hold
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
        return _finish(state, events, active, t_s, hold, "estop", estop, causes, accept_after, last)

    last_time = state.last_command_time_s
    fresh = command is not None and command.time_s > last_time and command.time_s > accept_after
    setpoint, mode = hold, "holding"
    if fresh:
        cmd_q = np.asarray(command.setpoint_jp, dtype=float)
        tip = None if command.tip_position_m is None else np.asarray(command.tip_position_m, dtype=float)
        if not np.isfinite(cmd_q).all() or (tip is not None and not np.isfinite(tip).all()):
            # Refused commands are not fresh: the watchdog keeps counting from the last good one.
            fresh = False
            msg = "non-finite command rejected: holding"
            _edge(state, events, active, "non_finite_command", t_s, msg, {"time_s": command.time_s}, "error")
        elif tip is not None and (
            (tip < limits.workspace_lower_m).any() or (tip > limits.workspace_upper_m).any()
        ):
            fresh = False
            msg = "command outside the workspace refused: holding"
            _edge(state, events, active, "workspace_limit", t_s, msg, {"tip_position_m": tip}, "error")
        else:
            last_time = command.time_s
            setpoint, mode = _limit_joints(limits, state, events, active, t_s, dt_s, cmd_q, hold), "following"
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
    return _finish(state, events, active, t_s, setpoint, mode, estop, causes, accept_after, last_time)


def _edge(
    state: MonitorState, events: list[Event], active: set[str], kind: str, t_s, message, values, severity
):
    """Flag ``kind`` as active this tick; log it only if it was not active on the previous tick."""
    active.add(kind)
    if kind not in state.active:
        events.append(Event(t_s, kind, message, values, severity))


def _limit_joints(limits, state, events, active, t_s, dt_s, cmd_q, hold):
    """Clamp a finite setpoint to the joint limits, then rate-limit it from the last allowed setpoint."""
    quiet = _within_limits(limits, dt_s, cmd_q, hold)
    if quiet is not None:
        return quiet
    # np.minimum(np.maximum(...)) is np.clip without its Python-level wrapper (it runs every tick).
    clamped = np.minimum(np.maximum(cmd_q, limits.joint_lower), limits.joint_upper)
    over = clamped != cmd_q
    if over.any():
        values = {"joints": np.flatnonzero(over), "commanded": cmd_q[over], "clamped": clamped[over]}
        _edge(
            state,
            events,
            active,
            "joint_limit",
            t_s,
            "setpoint clamped to the joint limits",
            values,
            "warning",
        )
    max_step = limits.joint_velocity_max * max(float(dt_s), 0.0)
    stepped = hold + np.minimum(np.maximum(clamped - hold, -max_step), max_step)
    slowed = np.abs(stepped - clamped) > 1e-12 * (1.0 + np.abs(clamped))
    if slowed.any():
        speed = (clamped - hold)[slowed] / max(float(dt_s), 1e-12)
        msg = "setpoint rate-limited to the joint velocity limits"
        _edge(
            state,
            events,
            active,
            "velocity_limit",
            t_s,
            msg,
            {"joints": np.flatnonzero(slowed), "speed": speed},
            "warning",
        )
    return stepped


def _within_limits(limits, dt_s, cmd_q, hold) -> np.ndarray | None:
    """:func:`_limit_joints`' result in floats when neither limit acts (the every-tick case; same IEEE
    operations per joint, so the same numbers); None when one does, so the array code logs it."""
    if not (cmd_q.ndim == 1 and cmd_q.shape == hold.shape == limits.joint_lower.shape):
        return None
    stepped = fl.steps(limits._floats, dt_s, cmd_q.tolist(), hold.tolist())
    return None if stepped is None else np.array(stepped)


def _finish(state, events, active, t_s, setpoint, mode, estop, causes, accept_after, last_time):
    # The constructor, not dataclasses.replace: same state, a few microseconds less every tick.
    new_state = type(state)(
        last_command_time_s=last_time,
        setpoint_jp=np.array(setpoint, dtype=float),
        estop=estop,
        estop_causes=causes,
        accept_after_s=accept_after,
        active=frozenset(active | ({"estop"} if estop else set())),
        log=state.log.append(*events),
    )
    out = MonitorOutput(np.array(setpoint, dtype=float), mode, mode != "following", tuple(events))
    return out, new_state
