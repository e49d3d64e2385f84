"""The ``press-points`` task: reach three points of the tissue, press each to 2 N and hold, under delay.

Two ways to do it, compared by ``python -m console delay-study``:

- **direct**: teleoperation through the chosen controller, by the move-and-wait operator of
  :mod:`console.sim.move_and_wait` (the console in its shared mode, which adds the confirmation of the last
  command and nothing else);
- **supervisory**: the three points as one plan (:mod:`console.teleop.plans`), sent through the forward
  delay and run by the slave.

Metrics: ``completion_time_s`` from the first command to the master knowing the task is done (the operator's
last confirmation, or the slave's report of the plan's end), ``peak_force_n`` and ``time_over_bound_s`` of
the contact force against the safety bound ``f_max_n``, ``path_error_mm`` the largest distance of the tool
tip from the straight segment of the leg it is on (start, point 1, point 2, point 3; measured while moving
between points, not while pressing), and the force held at the points (``hold_force_min_n`` / ``_max_n``).

References: Cavusoglu 1997, sections 5.2.2 (task metrics) and 5.3 (supervisory control); Ferrell 1965.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import numpy as np

from console.plant import tissue as tissue_mod
from console.sim import commands as cmd
from console.sim import move_and_wait
from console.sim.world import World, default_surface

MODES = ("direct", "supervisory")
#: The points' tissue coordinates (fulcrum x, y; m): a triangle 8 mm around the top of the default bump.
POINTS_XY_M = ((0.008, 0.0), (-0.004, 0.007), (-0.004, -0.007))
#: Each waypoint this far above the surface, along its outward normal (m): more than the force bound's
#: release margin (``console.config.RELEASE_MARGIN_M``), so that going back to it ends the contact phase.
CLEARANCE_M = 3e-3
#: Press force and hold at each point (N, s).
PRESS_N = 2.0
HOLD_S = move_and_wait.HOLD_S
#: Ticks of settling before the task starts (the link fills, the mode change takes).
SETTLE_TICKS = 50
#: Longest run unless ``duration_s`` says otherwise: this, plus this many round trips (s).
BASE_LIMIT_S = 30.0
LIMIT_ROUND_TRIPS = 20
#: Ticks between progress reports.
PROGRESS_EVERY = 200


def points_on(surface=None) -> tuple[np.ndarray, np.ndarray]:
    """The task's waypoints ``(3, 3)`` (fulcrum frame, :data:`CLEARANCE_M` above the surface) and the
    surface's inward unit normals there ``(3, 3)``: along z (into the body) from each of
    :data:`POINTS_XY_M`, the surface by bisection on its signed distance."""
    surface = default_surface() if surface is None else surface
    points, normals = [], []
    for x, y in POINTS_XY_M:
        lo, hi = 0.05, 0.2  # free side, tissue side
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if tissue_mod.gap_m(surface, (x, y, mid)) > 0.0 else (lo, mid)
        p = np.array([x, y, lo])
        e = 1e-5
        grad = np.array([
            tissue_mod.gap_m(surface, p + e * ax) - tissue_mod.gap_m(surface, p - e * ax) for ax in np.eye(3)
        ]) / (2 * e)  # fmt: skip
        inward = -grad / np.linalg.norm(grad)
        points.append(p - CLEARANCE_M * inward)
        normals.append(inward)
    out = np.array(points), np.array(normals)
    assert out[0].shape == out[1].shape == (len(POINTS_XY_M), 3)
    return out


def plan_waypoints(points: np.ndarray) -> list[dict]:
    """The supervisory plan of the task (JSON, as ``POST /api/plans`` takes it)."""
    return [
        {"position_m": [float(v) for v in p], "speed_m_s": move_and_wait.SPEED_M_S, "press_n": PRESS_N,
         "hold_s": HOLD_S, "tolerance_m": move_and_wait.TOLERANCE_M}
        for p in points
    ]  # fmt: skip


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points ``(n, 3)`` from the segment ``a``-``b`` ``(3,)``."""
    ab = b - a
    s = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)


class _Log:
    """Per tick: the measured tip, the contact force, the leg the tip is on (-1: at a point), holding."""

    def __init__(self, n: int) -> None:
        self.tip = np.zeros((n, 3))
        self.force = np.zeros(n)
        self.leg = np.full(n, -1, dtype=int)
        self.hold = np.zeros(n, dtype=bool)
        self.err = np.zeros(n)
        self.k = 0

    def add(self, world, leg: int, hold: bool, ref: np.ndarray) -> None:
        k = self.k
        self.tip[k] = tip = world.slave.T_measured[:3, 3]
        self.force[k] = math.sqrt(float(world.f_tissue @ world.f_tissue))
        self.leg[k], self.hold[k] = leg, hold
        self.err[k] = float(np.linalg.norm(ref - tip))
        self.k += 1


def run_press_points(
    world: World,
    mode: str,
    duration_s: float | None = None,
    progress: Callable[[float], None] | None = None,
    n_points: int = len(POINTS_XY_M),
) -> dict:
    """Run the task on ``world`` (its controller, delays and safety as configured) in ``mode``; metrics.
    ``n_points``: the first few points only (a shorter task)."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; valid: {', '.join(MODES)}")
    if not 1 <= n_points <= len(POINTS_XY_M):
        raise ValueError(f"n_points must be in [1, {len(POINTS_XY_M)}]")
    d = world.config.delay_ms
    limit_s = duration_s or BASE_LIMIT_S + LIMIT_ROUND_TRIPS * (d.forward + d.backward) * 1e-3
    world.handle(cmd.PatchConfig({"mode": "supervisory" if mode == "supervisory" else "shared"}))
    for _ in range(SETTLE_TICKS):
        world.step()
    points, normals = points_on(world.surface)
    points, normals = points[:n_points], normals[:n_points]
    n = round(limit_s / world.params.dt_s)
    log = _Log(n)
    t0 = world.t_s
    if mode == "supervisory":
        done_s, extra = _supervise(world, points, log, n, progress)
    else:
        done_s, extra = _teleoperate(world, points, normals, log, n, progress)
    if progress is not None:
        progress(1.0)
    return _metrics(world, mode, points, log, t0, done_s) | extra


def _teleoperate(world, points, normals, log: _Log, n: int, progress) -> tuple[float | None, dict]:
    op = move_and_wait.Operator(world, points, normals, PRESS_N, CLEARANCE_M)
    # The slave does now what the operator did a forward delay ago: the leg and the hold it is in.
    lag = max(round(world.config.delay_ms.forward * 1e-3 / world.params.dt_s), 0)
    doing: deque[tuple[int, bool]] = deque([(0, False)] * (lag + 1), maxlen=lag + 1)
    for k in range(n):
        op.act(world)
        world.step()
        op.observe(world)
        x_m, _, _ = world.mapped()
        doing.append((op.index if op.phase in ("move", "wait") else -1, op.phase == "hold"))
        log.add(world, *doing[0], x_m)
        if op.done_s is not None:
            break
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k / n)
    return op.done_s, {"operator_looks": op.looks}


def _supervise(world, points, log: _Log, n: int, progress) -> tuple[float | None, dict]:
    rec_json = world.handle(cmd.SubmitPlan(plan_waypoints(points)))
    rec = world.supervisory.records[rec_json["id"]]
    ex = world.supervisory.executor
    for k in range(n):
        world.step()
        leg = ex.index if ex.phase in ("approach", "settle") and ex.plan is not None else -1
        log.add(world, leg, ex.phase == "hold", np.asarray(ex.ref[0]))
        if rec.finished_s is not None:
            break
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k / n)
    slave_s = None
    if rec.slave_finished_s is not None and rec.slave_received_s is not None:
        slave_s = rec.slave_finished_s - rec.slave_received_s
    return (rec.finished_s if rec.state == "done" else None), {
        "plan_state": rec.state, "plan_failure": rec.failure or None, "slave_execution_s": slave_s,
    }  # fmt: skip


def _metrics(world, mode: str, points: np.ndarray, log: _Log, t0: float, done_s: float | None) -> dict:
    k = log.k
    tip, force, leg, hold = log.tip[:k], log.force[:k], log.leg[:k], log.hold[:k]
    starts = np.vstack([tip[:1], points[:-1]])
    path = np.zeros(k)
    for i in range(len(points)):
        on = leg == i
        if on.any():
            path[on] = segment_distance(tip[on], starts[i], points[i])
    c = world.config
    dt = world.params.dt_s
    held = force[hold]
    return {
        "task": "press-points", "model": "6dof", "mode": mode,
        "controller": c.controller if mode == "direct" else None,
        "delay_ms": c.delay_ms.forward, "gains": c.gains, "done": done_s is not None,
        "completion_time_s": None if done_s is None else done_s - t0,
        "peak_force_n": float(force.max()) if k else 0.0,
        "f_max_n": c.safety.f_max_n,
        "time_over_bound_s": float(np.count_nonzero(force > c.safety.f_max_n) * dt),
        "path_error_mm": float(1e3 * path.max()) if k else 0.0,
        "path_error_rms_mm": float(1e3 * np.sqrt(np.mean(path[leg >= 0] ** 2))) if (leg >= 0).any() else 0.0,
        "hold_force_min_n": float(held.min()) if held.size else None,
        "hold_force_max_n": float(held.max()) if held.size else None,
        "position_rms_m": float(np.sqrt(np.mean(log.err[:k] ** 2))) if k else 0.0,
        "duration_s": k * dt, "safety_enabled": c.safety.enabled, "events": world.events.total,
        "final_mode": world.mode,
    }  # fmt: skip
