"""Supervisory plans: waypoints, their checks, and the slave-side trajectory generator.

Under long delays the operator does not close the loop through the channel: a plan of tool-tip waypoints
(fulcrum frame) travels to the slave, which runs it locally at the loop's rate, under the force bound of
chapter 6 and the safety monitor, and reports its progress back. Per waypoint:

- **approach**: a straight line from where the setpoint is to the waypoint, on a minimum-jerk profile
  (smooth start and stop) whose peak speed is the waypoint's ``speed_m_s``;
- **settle**: the setpoint at the waypoint until the measured tip is within ``tolerance_m``;
- **press** (with ``press_n``): the setpoint driven along the tissue's inward normal at a rate proportional
  to the force error, ``x' = clip(K (F_press - F_n), +-v_press)``, until the measured normal force is within
  :data:`PRESS_BAND` of ``press_n``; the same law holds it there (the force bound still acts in the tick);
- **hold**: ``hold_s`` there (pressing, the force regulated);
- **release** (after a press): a straight line back out to the waypoint; then the next waypoint.

The generator's output is a reference ``(x, v, a)``; :func:`track_force` is the slave's Cartesian force
toward it (feed-forward of the interaction port's mass and damping plus a PD). Pure: no clocks, no I/O;
time and measurements are arguments.

References: Cavusoglu 1997, sections 5.3 (supervisory control under long delays) and 6 (force bounding);
Flash & Hogan 1985 (minimum-jerk profile).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: Plan states as the console shows them; the slave reports the last three, and "running".
PLAN_STATES = ("queued", "sent", "running", "done", "aborted", "failed")
#: Per-waypoint results.
WAYPOINT_STATES = ("pending", "running", "reached", "failed", "aborted")
#: What the slave is doing for the current waypoint (the code travels in the report).
PHASES = ("idle", "approach", "settle", "press", "hold", "release", "stopped")
#: Why a plan ended early (code 0: it did not); the code travels in the report.
FAILURES = (
    "",
    "the tool tip did not settle within the waypoint's tolerance",
    "no contact force within reach of the press",
    "aborted",
    "e-stop",
    "the link was lost: the slave holds",
    "the slave holds",
    "the console was reset",
)
(FAIL_NONE, FAIL_SETTLE, FAIL_PRESS, FAIL_ABORT, FAIL_ESTOP, FAIL_LINK, FAIL_HOLD, FAIL_RESET) = range(8)

#: Most waypoints one plan may carry.
MAX_WAYPOINTS = 64
#: Approach speeds a waypoint may ask for (m/s); 0.05 m/s is a tenth of the lead-screw stage's top speed.
SPEED_RANGE_M_S = (1e-4, 0.05)
#: Tolerances a waypoint may ask for (m): below 0.1 mm the servos' own error decides.
TOLERANCE_RANGE_M = (1e-4, 0.01)
DEFAULT_TOLERANCE_M = 1e-3
#: Longest hold at a waypoint (s).
HOLD_MAX_S = 60.0
#: Least press force (N); the largest is the force bound's ``f_max_n`` (checked where the bound is known).
PRESS_MIN_N = 0.05
#: Press law: setpoint rate per newton of force error (m/(N s)) and its top speed (m/s).
PRESS_GAIN_M_PER_N_S = 0.01
PRESS_SPEED_M_S = 4e-3
#: The press has reached its force within this fraction of ``press_n``.
PRESS_BAND = 0.05
#: A press that drives the setpoint this far into the tissue without the force fails (m).
PRESS_DEPTH_MAX_M = 0.02
#: Settling (and reaching the press force) may take this long before the waypoint fails (s).
SETTLE_TIMEOUT_S = 3.0
#: Peak speed of a minimum-jerk move over its mean speed.
MIN_JERK_PEAK = 1.875
#: Tracking PD of the slave's Cartesian port toward the reference (per axis).
TRACK_KP_N_PER_M = 400.0
TRACK_KD_N_S_PER_M = 25.0


class PlanError(ValueError):
    """A refused plan: ``index`` is the offending waypoint (None: the plan as a whole), ``field`` the dotted
    path of what is wrong (``waypoints.<i>.<name>``), as the REST layer reports it (422)."""

    def __init__(self, index: int | None, name: str, message: str):
        self.index = index
        self.field = "waypoints" if index is None else f"waypoints.{index}.{name}"
        self.message = message
        where = "plan" if index is None else f"waypoint {index}"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class Waypoint:
    """A tool-tip position in the fulcrum frame and how to get there and what to do there."""

    position_m: tuple[float, float, float]
    speed_m_s: float
    press_n: float | None = None
    hold_s: float = 0.0
    tolerance_m: float = DEFAULT_TOLERANCE_M

    def to_json(self) -> dict[str, Any]:
        return {"position_m": list(self.position_m), "speed_m_s": self.speed_m_s, "press_n": self.press_n,
                "hold_s": self.hold_s, "tolerance_m": self.tolerance_m}  # fmt: skip


@dataclass(frozen=True)
class Plan:
    plan_id: int
    waypoints: tuple[Waypoint, ...]


def _number(i: int, name: str, value: Any, lo: float, hi: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlanError(i, name, f"must be a finite number ({unit}), got {value!r}")
    if not lo <= value <= hi:
        raise PlanError(i, name, f"{value:g} is outside [{lo:g}, {hi:g}] {unit}")
    return float(value)


_FIELDS = frozenset({"position_m", "speed_m_s", "press_n", "hold_s", "tolerance_m"})


def parse_waypoints(raw: Any, f_max_n: float) -> tuple[Waypoint, ...]:
    """Waypoints from their JSON (a list of objects with :class:`Waypoint`'s fields), or :class:`PlanError`
    naming the first bad one. ``press_n`` must stay below the force bound ``f_max_n``."""
    if not isinstance(raw, list | tuple) or not raw:
        raise PlanError(None, "", "a plan needs a non-empty list of waypoints")
    if len(raw) > MAX_WAYPOINTS:
        raise PlanError(None, "", f"{len(raw)} waypoints, at most {MAX_WAYPOINTS}")
    out = []
    for i, w in enumerate(raw):
        if not isinstance(w, dict):
            raise PlanError(i, "", f"must be an object, got {type(w).__name__}")
        unknown = sorted(set(w) - _FIELDS)
        if unknown:
            raise PlanError(i, unknown[0], f"unknown field; allowed: {', '.join(sorted(_FIELDS))}")
        p = w.get("position_m")
        if not isinstance(p, list | tuple) or len(p) != 3:
            raise PlanError(i, "position_m", f"must be 3 numbers (m, fulcrum frame), got {p!r}")
        pos = tuple(_number(i, "position_m", x, -1.0, 1.0, "m") for x in p)
        if "speed_m_s" not in w:
            raise PlanError(i, "speed_m_s", "is required")
        speed = _number(i, "speed_m_s", w["speed_m_s"], *SPEED_RANGE_M_S, "m/s")
        press = w.get("press_n")
        if press is not None:
            press = _number(i, "press_n", press, PRESS_MIN_N, math.inf, "N")
            if press >= f_max_n:
                raise PlanError(i, "press_n", f"{press:g} N is not below the force bound ({f_max_n:g} N)")
        hold = _number(i, "hold_s", w.get("hold_s", 0.0), 0.0, HOLD_MAX_S, "s")
        tol = _number(i, "tolerance_m", w.get("tolerance_m", DEFAULT_TOLERANCE_M), *TOLERANCE_RANGE_M, "m")
        out.append(Waypoint((pos[0], pos[1], pos[2]), speed, press, hold, tol))
    return tuple(out)


def waypoint_results(n: int, state: str, index: int, phase: str) -> list[str]:
    """The result of each of ``n`` waypoints from the slave's report: its plan ``state``, the current
    waypoint ``index`` and ``phase`` (a press's waypoint is reached once its release begins)."""
    out = []
    for i in range(n):
        if i < index:
            out.append("reached")
        elif i > index:
            out.append("pending")
        elif state == "running":
            out.append("reached" if phase == "release" else "running")
        elif state in ("failed", "aborted"):
            out.append(state)
        else:
            out.append("pending")
    return out


# -- the reference --------------------------------------------------------------------------------------
def min_jerk(s: float) -> tuple[float, float, float]:
    """The minimum-jerk profile at normalised time ``s`` in [0, 1]: position, and its first and second
    derivatives in ``s`` (``10 s^3 - 15 s^4 + 6 s^5``)."""
    s = 0.0 if s < 0.0 else 1.0 if s > 1.0 else s
    s2 = s * s
    return (
        s2 * s * (10.0 - 15.0 * s + 6.0 * s2),
        30.0 * s2 * (1.0 - s) ** 2,
        60.0 * s * (1.0 - s) * (1.0 - 2.0 * s),
    )


def move_duration_s(length_m: float, speed_m_s: float, dt_s: float) -> float:
    """Duration of a minimum-jerk move of ``length_m`` whose peak speed is ``speed_m_s``."""
    return max(MIN_JERK_PEAK * length_m / speed_m_s, dt_s)


def track_force(ref, x, v, mass_kg: float, damping_n_s_per_m: float) -> list[float]:
    """The slave's Cartesian force toward the reference ``ref = (x, v, a)``: the port's own dynamics fed
    forward (``M a + B v``) and a PD on the error."""
    xr, vr, ar = ref
    return [
        mass_kg * ar[i] + damping_n_s_per_m * vr[i]
        + TRACK_KP_N_PER_M * (xr[i] - x[i]) + TRACK_KD_N_S_PER_M * (vr[i] - v[i])
        for i in range(3)
    ]  # fmt: skip


def _sub(a, b) -> list[float]:
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def _norm(a) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


_Z3 = (0.0, 0.0, 0.0)


class PlanExecutor:
    """The slave's side of supervisory control: runs one plan at a time, holds when it has none.

    Mutable, owned by the loop. :meth:`step` takes the measurements of this tick and returns the reference;
    the state after it is what :meth:`report` sends back.
    """

    def __init__(self, hold_at, dt_s: float) -> None:
        self.dt_s = dt_s
        self.plan: Plan | None = None
        self.hold_point = [float(v) for v in hold_at]
        self.state = "done"
        self.index = 0
        self.phase = "idle"
        self.failure = FAIL_NONE
        self.f_peak_n = 0.0
        self.f_normal_n = 0.0
        self.ref: tuple = (list(self.hold_point), list(_Z3), list(_Z3))
        self._t0 = 0.0
        self._move: tuple | None = None  # (start, end, duration_s)
        self._inward: tuple = _Z3
        self._press_from: list[float] = list(self.hold_point)
        self._in_band_s: float | None = None
        self._end_state = "done"

    @property
    def active(self) -> bool:
        return self.plan is not None and self.state == "running"

    def start(self, plan: Plan, t_s: float) -> None:
        """A new plan: the first waypoint's approach from where the setpoint is."""
        self.plan = plan
        self.state = "running"
        self.failure = FAIL_NONE
        self.index = 0
        self.f_peak_n = 0.0
        self._begin_approach(t_s)

    def abort(self, failure: int, t_s: float, state: str = "aborted") -> None:
        """End the plan (``state`` aborted or failed): out of the tissue first if it presses, else stop."""
        if self.plan is None or self.state != "running":
            return
        self.state = state
        self.failure = failure
        if self.phase in ("press", "hold") and self.plan.waypoints[self.index].press_n is not None:
            self._begin_release(t_s)
        else:
            self.phase = "stopped"
            self._move = None
            self.ref = (list(self.ref[0]), list(_Z3), list(_Z3))

    def hold(self, x_now, failure: int, t_s: float) -> None:
        """The slave holds (e-stop, lost link, a hold): the plan ends and the reference stays on the tip."""
        if self.active:
            self.state = "aborted"
            self.failure = failure
        self.phase = "stopped" if self.plan is not None else "idle"
        self._move = None
        self.hold_point = [float(v) for v in x_now]
        self.ref = (list(self.hold_point), list(_Z3), list(_Z3))
        self._t0 = t_s

    # the tick ------------------------------------------------------------------------------------------
    def step(self, t_s: float, x_meas, f_normal_n: float, inward) -> tuple:
        """The reference ``(x, v, a)`` for this tick, given the measured tip ``x_meas``, the measured normal
        force ``f_normal_n`` and the tissue's inward normal ``inward`` (unit, or None far from any)."""
        self.f_normal_n = f_normal_n
        if self.active and f_normal_n > self.f_peak_n:
            self.f_peak_n = f_normal_n
        phase = self.phase
        if phase == "approach" or phase == "release":
            self._follow_move(t_s)
        elif phase == "settle":
            self._settle(t_s, x_meas)
        elif phase == "press" or phase == "hold":
            self._press(t_s, f_normal_n, inward)
        return self.ref

    def _waypoint(self) -> Waypoint:
        assert self.plan is not None
        return self.plan.waypoints[self.index]

    def _begin_move(self, t_s: float, end, speed_m_s: float, phase: str) -> None:
        start = list(self.ref[0])
        end = [float(v) for v in end]
        self._move = (start, end, move_duration_s(_norm(_sub(end, start)), speed_m_s, self.dt_s))
        self._t0 = t_s
        self.phase = phase

    def _begin_approach(self, t_s: float) -> None:
        wp = self._waypoint()
        self._begin_move(t_s, wp.position_m, wp.speed_m_s, "approach")

    def _begin_release(self, t_s: float) -> None:
        wp = self._waypoint()
        self._begin_move(t_s, wp.position_m, max(wp.speed_m_s, PRESS_SPEED_M_S), "release")

    def _follow_move(self, t_s: float) -> None:
        assert self._move is not None
        start, end, dur = self._move
        s, ds, dds = min_jerk((t_s - self._t0) / dur)
        d = _sub(end, start)
        self.ref = ([start[i] + s * d[i] for i in range(3)], [ds / dur * d[i] for i in range(3)],
                    [dds / (dur * dur) * d[i] for i in range(3)])  # fmt: skip
        if t_s - self._t0 < dur:
            return
        self.ref = (list(end), list(_Z3), list(_Z3))
        self._t0 = t_s
        if self.phase == "approach":
            self.phase = "settle"
        elif self.state == "running":  # a release after a press that was reached: the next waypoint
            self._next(t_s)
        else:  # a release after an abort or a failure: the plan has ended
            self.phase = "stopped"
            self.hold_point = list(end)

    def _settle(self, t_s: float, x_meas) -> None:
        wp = self._waypoint()
        if _norm(_sub(x_meas, wp.position_m)) <= wp.tolerance_m:
            self._t0 = t_s
            self._in_band_s = None
            self._press_from = list(self.ref[0])
            self.phase = "press" if wp.press_n is not None else "hold"
        elif t_s - self._t0 > SETTLE_TIMEOUT_S:
            self.abort(FAIL_SETTLE, t_s, "failed")

    def _press(self, t_s: float, f_n: float, inward) -> None:
        wp = self._waypoint()
        if wp.press_n is None:  # a plain hold
            if t_s - self._t0 >= wp.hold_s:
                self._next(t_s)
            return
        if self.phase == "press" and inward is not None:
            self._inward = tuple(inward)  # the normal where the press starts, kept while in the tissue
        n = self._inward if self._inward != _Z3 else (0.0, 0.0, 1.0)
        err = wp.press_n - f_n
        rate = PRESS_GAIN_M_PER_N_S * err
        rate = (
            -PRESS_SPEED_M_S
            if rate < -PRESS_SPEED_M_S
            else PRESS_SPEED_M_S
            if rate > PRESS_SPEED_M_S
            else rate
        )
        x = self.ref[0]
        self.ref = (
            [x[i] + rate * self.dt_s * n[i] for i in range(3)],
            [rate * n[i] for i in range(3)],
            list(_Z3),
        )
        in_band = abs(err) <= PRESS_BAND * wp.press_n
        if self.phase == "press":
            if in_band:
                self.phase = "hold"
                self._t0 = t_s
            elif _norm(_sub(self.ref[0], self._press_from)) > PRESS_DEPTH_MAX_M or (
                t_s - self._t0 > SETTLE_TIMEOUT_S + PRESS_DEPTH_MAX_M / PRESS_SPEED_M_S
            ):
                self.abort(FAIL_PRESS, t_s, "failed")
            return
        if t_s - self._t0 >= wp.hold_s:
            self._begin_release(t_s)  # reached: the waypoint counts as such while the tool leaves

    def _next(self, t_s: float) -> None:
        assert self.plan is not None
        if self.index + 1 >= len(self.plan.waypoints):
            self.index = len(self.plan.waypoints)
            self.state = "done"
            self.phase = "idle"
            self.hold_point = list(self.ref[0])
            return
        self.index += 1
        self.f_peak_n = 0.0
        self._begin_approach(t_s)

    def leaving(self) -> bool:
        """Whether the force bound's contact phase ends (its ``F_min`` no longer kept): the plan keeps
        contact only while it presses and holds a press; releasing or stopped, the tool may leave."""
        if self.plan is None or not self.active or self.phase not in ("press", "hold"):
            return True
        return self.plan.waypoints[self.index].press_n is None
