"""Supervisory and shared control in the world (``mode`` of the live config).

- **supervisory**: a checked plan (:mod:`console.sim.plan_check`) waits on the master side (``queued``),
  goes into the forward link at the next tick (``sent``) and arrives whole after the forward delay
  (:class:`console.teleop.courier.Courier`); the slave runs it locally (:class:`console.teleop.plans.
  PlanExecutor`), its force through the force bound and the safety monitor as any other, and reports its
  progress in the backward channel's spare row, with that channel's delay, jitter and loss. An abort
  travels the same way as the plan (it acts after the forward delay); the e-stop, a lost link or a hold act
  on the slave at once, as in direct mode, and end the plan there.
- **shared**: direct teleoperation, with move-and-wait assistance: the slave echoes the send time of the
  newest master command it has settled on, and the snapshot says when the master's last command (the
  handle settled at its target) came back confirmed.

The report row (backward channel, row 3): :data:`REPORT_FIELDS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from console.teleop.courier import Courier
from console.teleop.plans import (
    FAIL_ABORT,
    FAIL_ESTOP,
    FAIL_HOLD,
    FAIL_LINK,
    FAIL_RESET,
    FAILURES,
    PHASES,
    PLAN_STATES,
    Plan,
    PlanExecutor,
    Waypoint,
    track_force,
    waypoint_results,
)

REPORT_FIELDS = ("plan_id", "state", "waypoint", "phase", "failure", "f_normal_n", "f_peak_n", "slave_time_s",
                 "confirmed_sent_s")  # fmt: skip
(R_ID, R_STATE, R_WAYPOINT, R_PHASE, R_FAILURE, R_F_NORMAL, R_F_PEAK, R_TIME, R_CONFIRMED) = range(9)
#: The slave counts as settled on a command below this speed (m/s).
SETTLED_SPEED_M_S = 2e-3
#: The master's handle counts as settled at its target within this distance and speed (m, m/s).
HANDLE_SETTLED_M = 0.5e-3
HANDLE_SETTLED_SPEED_M_S = 5e-3
#: Plans kept for reading back (the oldest finished ones go first).
MAX_RECORDS = 32
_TERMINAL = ("done", "aborted", "failed")


@dataclass
class PlanRecord:
    """One plan as the master side knows it: what it sent, and what the slave's reports said."""

    plan: Plan
    created_s: float
    state: str = "queued"
    sent_s: float | None = None
    abort_requested_s: float | None = None
    finished_s: float | None = None
    slave_received_s: float | None = None
    slave_finished_s: float | None = None
    report_slave_s: float | None = None
    waypoint: int = 0
    phase: str = "idle"
    failure: str = ""
    normal_force_n: float = 0.0
    peak_force_n: list[float] = field(default_factory=list)

    def to_json(self) -> dict:
        n = len(self.plan.waypoints)
        if self.report_slave_s is None:
            results = ["pending"] * n
        else:
            results = waypoint_results(n, self.state, self.waypoint, self.phase)
        return {
            "id": self.plan.plan_id,
            "state": self.state,
            "current_waypoint": min(self.waypoint, n - 1) if self.state not in _TERMINAL else self.waypoint,
            "phase": self.phase,
            "failure": self.failure or None,
            "normal_force_n": self.normal_force_n,
            "waypoints": [
                {"index": i, "state": s, "peak_force_n": self.peak_force_n[i], **wp.to_json()}
                for i, (s, wp) in enumerate(zip(results, self.plan.waypoints, strict=True))
            ],
            "master": {"created_s": self.created_s, "sent_s": self.sent_s,
                       "abort_requested_s": self.abort_requested_s, "finished_s": self.finished_s},
            "slave": {"received_s": self.slave_received_s, "finished_s": self.slave_finished_s,
                      "report_s": self.report_slave_s},
        }  # fmt: skip


class Supervisory:
    """The world's supervisory and shared-control state: the master's plan desk, the link's messages, the
    slave's executor, the confirmation of the master's last command."""

    def __init__(self, dt_s: float, x_s) -> None:
        self.dt_s = dt_s
        self.records: dict[int, PlanRecord] = {}
        self.next_id = 1
        self.latest_id: int | None = None
        self.home(x_s)

    def home(self, x_s) -> None:
        """A new home (construction, reset): the link empties, a plan under way ends, the slave holds."""
        self.outbox = Courier()
        self.executor = PlanExecutor(x_s, self.dt_s)
        for rec in self.records.values():
            if rec.state not in _TERMINAL:
                rec.state, rec.failure = "aborted", FAILURES[FAIL_RESET]
        # Shared control: when the handle last settled on a target (master side), the newest command the
        # slave settled on (slave side), and when the master learnt of it.
        self.handle_settled_s: float | None = None
        self.target_moved_s: float | None = None
        self.slave_confirmed_sent_s = -1.0
        self.confirmed_s: float | None = None
        self.confirmed_sent_s = -1.0

    # master side --------------------------------------------------------------------------------------
    def active(self) -> PlanRecord | None:
        rec = self.records.get(self.latest_id) if self.latest_id is not None else None
        return rec if rec is not None and rec.state not in _TERMINAL else None

    def submit(self, waypoints: tuple[Waypoint, ...], t_s: float) -> PlanRecord:
        plan = Plan(self.next_id, waypoints)
        self.next_id += 1
        rec = PlanRecord(plan, t_s, peak_force_n=[0.0] * len(waypoints))
        self.records[plan.plan_id] = rec
        self.latest_id = plan.plan_id
        while len(self.records) > MAX_RECORDS:
            oldest = next(k for k, r in self.records.items() if r.state in _TERMINAL or k != self.latest_id)
            del self.records[oldest]
        return rec

    def abort(self, plan_id: int, t_s: float, tick: int) -> PlanRecord:
        rec = self.records.get(plan_id)
        if rec is None:
            raise KeyError(plan_id)
        if rec.state in _TERMINAL:
            return rec
        rec.abort_requested_s = t_s
        if rec.state == "queued":  # not sent yet: nothing to tell the slave
            rec.state, rec.failure, rec.finished_s = "aborted", FAILURES[FAIL_ABORT], t_s
        else:
            self.outbox.send(tick, ("abort", plan_id))
        return rec

    def master_tick(self, w) -> None:
        """Send a queued plan; read the slave's latest report; follow the handle for shared control."""
        t = w.t_s
        rec = self.active()
        if rec is not None and rec.state == "queued" and w.config.mode == "supervisory":
            rec.state, rec.sent_s = "sent", t
            self.outbox.send(w.tick, ("plan", rec.plan))
        self._read_report(w.msg_from_slave[3], t)
        self._follow_handle(w)

    def _read_report(self, row, t_s: float) -> None:
        r = row.tolist()
        if r[R_CONFIRMED] > self.confirmed_sent_s:
            self.confirmed_sent_s = r[R_CONFIRMED]
            if (
                self.handle_settled_s is not None
                and self.confirmed_s is None
                and (r[R_CONFIRMED] >= self.handle_settled_s)
            ):
                self.confirmed_s = t_s
        plan_id = int(r[R_ID])
        rec = self.records.get(plan_id)
        if rec is None or rec.state in _TERMINAL or r[R_TIME] <= (rec.report_slave_s or -math.inf):
            return
        if rec.slave_received_s is None:
            rec.slave_received_s = r[R_TIME]
        rec.report_slave_s = r[R_TIME]
        state = PLAN_STATES[int(r[R_STATE])]
        index = int(r[R_WAYPOINT])
        rec.waypoint, rec.phase = index, PHASES[int(r[R_PHASE])]
        rec.failure = FAILURES[int(r[R_FAILURE])]
        rec.normal_force_n = r[R_F_NORMAL]
        if index < len(rec.peak_force_n):
            rec.peak_force_n[index] = max(rec.peak_force_n[index], r[R_F_PEAK])
        rec.state = state
        if state in _TERMINAL:
            rec.finished_s, rec.slave_finished_s = t_s, r[R_TIME]

    def _follow_handle(self, w) -> None:
        m = w.master
        far = np.linalg.norm(w.target_p - m.position_m) > HANDLE_SETTLED_M
        moving = w.target_p is not self._target or far
        moving = moving or np.linalg.norm(m.velocity_m_per_s()) > HANDLE_SETTLED_SPEED_M_S
        if w.target_p is not self._target:
            self._target = w.target_p
            self.target_moved_s = w.t_s
        if moving:
            self.handle_settled_s = self.confirmed_s = None
        elif self.handle_settled_s is None:
            self.handle_settled_s = w.t_s

    _target = None

    # slave side ---------------------------------------------------------------------------------------
    def slave_force(self, w, mode_hold: bool) -> np.ndarray:
        """The slave's Cartesian force in supervisory mode: messages that arrived, then the executor."""
        ex = self.executor
        t = w.t_s
        delay = int(np.asarray(w.ch_fwd.delay).ravel()[0])
        for kind, msg in self.outbox.deliver(w.tick, delay):
            if kind == "plan" and not mode_hold:
                ex.start(msg, t)
            elif kind == "plan":  # it arrives at a holding slave: it ends there
                ex.start(msg, t)
                ex.hold(w.x_s, _hold_failure(w), t)
            elif ex.plan is not None and ex.plan.plan_id == msg:
                ex.abort(FAIL_ABORT, t)
        if mode_hold:
            ex.hold(w.x_s, _hold_failure(w), t)
            return np.zeros(3)
        x_meas = w.slave.T_measured[:3, 3].tolist()
        inward = -w.contact.normal
        finite = bool(np.all(np.isfinite(inward)))
        f_n = max(-float(w.f_tissue @ inward), 0.0) if finite else 0.0
        ref = ex.step(t, x_meas, f_n, inward.tolist() if finite else None)
        p = w.params
        return np.array(track_force(ref, w.x_s.tolist(), w.v_s.tolist(), p.slave_mass_kg,
                                    p.slave_damping_n_s_per_m))  # fmt: skip

    def leaves(self) -> bool:
        return self.executor.leaving()

    def report(self, w, back: np.ndarray, sent_s: float) -> None:
        """The slave's report into the backward packet's spare row."""
        if _norm3(w.v_s) < SETTLED_SPEED_M_S:
            self.slave_confirmed_sent_s = sent_s
        ex = self.executor
        row = back[3]
        if ex.plan is not None:
            row[R_ID] = ex.plan.plan_id
            row[R_STATE] = PLAN_STATES.index(ex.state)
            row[R_WAYPOINT] = ex.index
            row[R_PHASE] = PHASES.index(ex.phase)
            row[R_FAILURE] = ex.failure
            row[R_F_NORMAL] = ex.f_normal_n
            row[R_F_PEAK] = ex.f_peak_n
        row[R_TIME] = w.t_s
        row[R_CONFIRMED] = self.slave_confirmed_sent_s

    # reading ------------------------------------------------------------------------------------------
    def plan_json(self, plan_id: int | None = None) -> dict | None:
        pid = self.latest_id if plan_id is None else plan_id
        rec = self.records.get(pid) if pid is not None else None
        return None if rec is None else rec.to_json()

    def assist_json(self, w) -> dict:
        """Move-and-wait assistance (shared mode): the master's last command and its confirmation."""
        t = w.t_s
        return {
            "target_moved_s": self.target_moved_s,
            "handle_settled_s": self.handle_settled_s,
            "confirmed": self.confirmed_s is not None,
            "confirmed_s": self.confirmed_s,
            "confirmation_age_s": None if self.confirmed_s is None else t - self.confirmed_s,
            "round_trip_s": None if self.confirmed_s is None or self.handle_settled_s is None
            else self.confirmed_s - self.handle_settled_s,
        }  # fmt: skip


def _norm3(v) -> float:
    x, y, z = v.tolist()
    return math.sqrt(x * x + y * y + z * z)


def _hold_failure(w) -> int:
    if w.mode == "estop" or w.estop_requested:
        return FAIL_ESTOP
    if w.mode == "link_lost":
        return FAIL_LINK
    return FAIL_HOLD
