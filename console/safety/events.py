"""Safety events and the bounded log that keeps them for the console and the recordings.

Every intervention of the supervisor or the force-bounding layer becomes one :class:`Event`. The log keeps
the newest ``capacity`` events (a ring) and counts all of them, so a flood of events costs bounded memory
and the total still tells how many happened. Both are immutable: appending returns a new log, which keeps
the supervisor a pure function of its state.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

#: Severities, mildest first: info (a state change), warning (a command was altered), error (a command
#: was refused and the slave holds), critical (emergency stop).
SEVERITIES = ("info", "warning", "error", "critical")

#: Event kinds the safety package emits.
KINDS = (
    "audit",  # who changed, moved, signed in (console.sim.lease)
    "lease",  # the control lease taken, released, timed out, taken over
    "joint_limit",
    "velocity_limit",
    "workspace_limit",
    "non_finite_command",
    "watchdog",
    "watchdog_cleared",
    "estop",
    "estop_reset",
    "reset_refused",
    "force_bound",
    "plan",  # a supervisory plan queued, aborted, ended (console.sim.supervisory)
    "mode",  # the control mode changed (direct, shared, supervisory)
    "fault",  # a tick of the loop raised: the robot holds until a reset
    "loop_stall",  # the loop itself stopped for longer than the watchdog: the robot holds until Enable
    "bound_not_guaranteed",  # the tissue is stiffer (or softer) than the force bound's robust range
)

#: Events the console keeps by default (about a minute of a busy session).
DEFAULT_CAPACITY = 256


def _json_value(v: Any) -> Any:
    if hasattr(v, "tolist"):
        return v.tolist()
    if isinstance(v, tuple | list):
        return [_json_value(x) for x in v]
    return v


@dataclass(frozen=True)
class Event:
    """One intervention: when, what kind, a human sentence, the numbers behind it, how serious."""

    time_s: float
    kind: str
    message: str
    values: Mapping[str, Any] = field(default_factory=dict)
    severity: str = "warning"

    def __post_init__(self):
        if self.severity not in SEVERITIES:
            raise ValueError(f"severity must be one of {SEVERITIES}, got {self.severity!r}")
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        # A read-only copy: the caller's dict may change after the event is logged.
        object.__setattr__(
            self, "values", MappingProxyType({k: _json_value(v) for k, v in self.values.items()})
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "time_s": float(self.time_s),
            "kind": self.kind,
            "message": self.message,
            "values": dict(self.values),
            "severity": self.severity,
        }


@dataclass(frozen=True)
class EventLog:
    """The newest ``capacity`` events, oldest first, and the count of every event ever appended."""

    capacity: int = DEFAULT_CAPACITY
    events: tuple[Event, ...] = ()
    total: int = 0

    def __post_init__(self):
        if self.capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {self.capacity}")

    def append(self, *new: Event) -> EventLog:
        if not new:
            return self
        kept = (self.events + tuple(new))[-self.capacity :]
        return EventLog(self.capacity, kept, self.total + len(new))

    @property
    def dropped(self) -> int:
        """Events pushed out of the ring."""
        return self.total - len(self.events)

    def latest(self, n: int) -> tuple[Event, ...]:
        return self.events[-n:] if n > 0 else ()

    def to_json(self, n: int | None = None) -> dict[str, Any]:
        shown = self.events if n is None else self.latest(n)
        return {"total": self.total, "dropped": self.dropped, "events": [e.to_json() for e in shown]}


def force_bound_event(time_s: float, f_cmd_n: float, f_applied_n: float, v_m_s: float, f_n: float) -> Event:
    """The force-bounding layer started overriding the teleoperation command (log its rising edges)."""
    side = "upper" if f_applied_n < f_cmd_n else "lower"
    return Event(
        time_s,
        "force_bound",
        f"force bound ({side}) overrides the command: {f_cmd_n:.3g} N -> {f_applied_n:.3g} N",
        {
            "f_cmd_n": f_cmd_n,
            "f_applied_n": f_applied_n,
            "v_normal_m_s": v_m_s,
            "f_normal_n": f_n,
            "side": side,
        },
        "warning",
    )
