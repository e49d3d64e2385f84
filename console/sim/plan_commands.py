"""Commands of supervisory control: a plan submitted, aborted, read; the control mode changed.

Like every command they are validated first and applied whole or not at all: a refused plan (a waypoint
out of reach, inside the tissue, a press above the force bound) changes nothing and says which waypoint.
"""

from __future__ import annotations

from console.safety.events import Event
from console.sim import commands as cmd
from console.sim.liveconfig import ConfigError
from console.sim.plan_check import check_plan
from console.teleop.plans import FAIL_HOLD, parse_waypoints


class PlanNotFound(LookupError):
    """No plan of that id (HTTP 404)."""


def handle(w, command):
    sup = w.supervisory
    if isinstance(command, cmd.SubmitPlan):
        waypoints = parse_waypoints(command.waypoints, w.config.safety.f_max_n)
        if w.config.mode != "supervisory":
            raise ValueError(
                f"plans run in the supervisory mode (PATCH /api/config mode), not {w.config.mode}"
            )
        if w.mode == "estop" or w.fault_info is not None:
            raise ValueError("the e-stop is latched: no plan until a reset")
        if w.mode in ("holding", "link_lost"):  # the plan would end at once with "the slave holds"
            raise ValueError(f"the robot is {w.mode.replace('_', ' ')}: Enable first, then send the plan")
        active = sup.active()
        if active is not None:
            raise ValueError(f"plan {active.plan.plan_id} is {active.state}: abort it or wait for it to end")
        check_plan(w, waypoints)
        rec = sup.submit(waypoints, w.t_s)
        w.log(Event(w.t_s, "plan", f"plan {rec.plan.plan_id} queued ({len(waypoints)} waypoints)",
                    {"plan_id": rec.plan.plan_id}, "info"))  # fmt: skip
        return rec.to_json()
    if isinstance(command, cmd.AbortPlan):
        try:
            rec = sup.abort(int(command.plan_id), w.t_s, w.tick)
        except KeyError:
            raise PlanNotFound(f"no plan {command.plan_id}") from None
        w.log(Event(w.t_s, "plan", f"plan {rec.plan.plan_id}: abort requested", {"plan_id": rec.plan.plan_id},
                    "info"))  # fmt: skip
        return rec.to_json()
    if isinstance(command, cmd.ReadPlan):
        out = sup.plan_json(command.plan_id)
        if out is None:
            raise PlanNotFound("no plan yet" if command.plan_id is None else f"no plan {command.plan_id}")
        return out
    raise ValueError(f"unknown command {type(command).__name__}")


def check_mode_change(w, old, new) -> None:
    """A mode change the world can make now, or ConfigError: the supervisory mode is not left while a plan
    is queued, sent or running (its tool may be in the tissue)."""
    active = w.supervisory.active()
    if old.mode == "supervisory" and new.mode != "supervisory" and active is not None:
        raise ConfigError("mode", f"plan {active.plan.plan_id} is {active.state}: abort it first")


def change_mode(w, old: str, new: str) -> None:
    """Into the supervisory mode: the master's mapping freezes, the slave holds where it is until a plan
    comes. Out of it: the mapping re-anchored on where the slave is, held until an Enable (the master's
    command in flight is the old one)."""
    if new == "supervisory":
        w.freeze()
        w.supervisory.executor.hold(w.x_s, FAIL_HOLD, w.t_s)
    elif old == "supervisory":
        w.reseat()
        w.freeze()
        w.holding = True
        w.log(Event(w.t_s, "mode", f"{new} control: Enable to resume teleoperation", {"mode": new}, "info"))
