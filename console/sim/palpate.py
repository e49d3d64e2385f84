"""Scripted raster palpation: the operator presses the patch at the points of a grid, the taxels build the
stiffness map, and the stiffest spot found is the inclusion's estimated position.

The scripted hand drives the master through the whole workstation (forward channel, controller, slave,
the patch's pressure, backward channel), as the other headless tasks do (:mod:`console.sim.experiment`):
at each grid point the tool comes down from a hover 8 mm above the surface to a commanded 4 mm below it,
holds, and lifts; between presses it moves at the hover height. The presses are paced for the delay, so
the slave has arrived before the hand moves on.

Metrics: ``localization_error_mm`` (from the estimate to the nearest true inclusion, in the surface's
plane; null when none was found or there is none), ``completion_time_s``, ``peak_force_n``, ``presses``
(the presses that touched), and ``inclusion_found``.

References: Cavusoglu 1997, section 5.2.2 (scripted tasks); Wellman and Howe, MICCAI 1999 (finding
inclusions in tactile maps).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from console.plant import operator as op
from console.sim.commands import PatchConfig, SetTissueScene, SubmitPlan
from console.sim.liveconfig import apply_patch, default_config
from console.sim.orientation import R_FULCRUM_MASTER
from console.sim.palpation_rig import P_FULCRUM_PATCH
from console.sim.world import World, WorldParams

#: The raster: 5 x 5 presses 6 mm apart (the 10 mm face covers +-17 mm of the patch).
GRID_POINTS = 5
GRID_SPACING_M = 0.006
#: Heights over the surface (patch depth, m): the hover between presses and the commanded press. The hover
#: is well beyond the force bound's release margin: at 4 mm the bound was seen to keep the tool in contact.
HOVER_DEPTH_M = -0.008
PRESS_DEPTH_M = 0.004
#: One press: move to the point, go down, hold, lift (s); the delay's round trip is added to each phase.
MOVE_S, DOWN_S, HOLD_S, UP_S = 0.3, 0.35, 0.2, 0.25
#: From the home pose down to the first hover point (s).
START_S = 0.6
#: A press that pushes harder than this has touched (N).
TOUCH_N = 0.2
PROGRESS_EVERY = 100
#: The ways of doing the search: the scripted hand through a controller, or one supervisory plan.
MODES = ("direct", "supervisory")
#: The plan's waypoints: 2 mm over each point (the press starts there), the approach speed, the press force
#: (about what the direct raster's 4 mm press reaches on the plain layer).
PLAN_HOVER_DEPTH_M = -0.002
PLAN_SPEED_M_S = 0.02
PLAN_PRESS_N = 1.5
#: Ticks in supervisory mode before the plan is sent (the mode change settles).
PLAN_SETTLE_TICKS = 50
#: The plan's cap: this much, plus this much per point, plus two round trips (s).
PLAN_BASE_S, PLAN_PER_POINT_S = 10.0, 8.0


def raster_points(n: int = GRID_POINTS, spacing_m: float = GRID_SPACING_M) -> list[tuple[float, float]]:
    """An ``n x n`` grid's points about the patch's centre, row by row, every other row backwards."""
    offsets = (np.arange(n) - (n - 1) / 2) * spacing_m
    points = []
    for i, x in enumerate(offsets):
        row = offsets if i % 2 == 0 else offsets[::-1]
        points += [(float(x), float(y)) for y in row]
    return points


def waypoints(start_patch: np.ndarray, slack_s: float, points: list[tuple[float, float]]) -> list:
    """``(time, patch-frame point)`` of the tip's path over ``points``: the corners the minimum-jerk
    segments join."""
    t, here = 0.0, np.asarray(start_patch, dtype=float)
    out = [(t, here)]
    first = True
    for x, y in points:
        hover, press = np.array([x, y, HOVER_DEPTH_M]), np.array([x, y, PRESS_DEPTH_M])
        t += (START_S if first else MOVE_S) + slack_s
        out.append((t, hover))
        t += DOWN_S + slack_s
        out.append((t, press))
        t += HOLD_S
        out.append((t, press))
        t += UP_S + slack_s
        out.append((t, hover))
        first = False
    return out


def _along(path: list[tuple[float, np.ndarray]], t: float) -> np.ndarray:
    """The path's point at ``t`` (minimum jerk between corners; the last corner after the end)."""
    for (t0, p0), (t1, p1) in itertools.pairwise(path):
        if t < t1:
            return op.minimum_jerk(np.array(t), p0, p1, t1 - t0, t0_s=t0).x_m
    return path[-1][1]


def localize(ratio: np.ndarray, x_m: np.ndarray, threshold: float = 1.08) -> np.ndarray | None:
    """The stiffest spot of a map ``ratio[x, y]`` (NaN: not pressed): the centroid of the cells at least
    half as stiff (over the layer) as the stiffest, weighted by their excess; None below ``threshold``."""
    seen = np.isfinite(ratio)
    if not seen.any():
        return None
    top = float(np.nanmax(ratio))
    if top < threshold:
        return None
    excess = np.where(seen, ratio - 1.0, 0.0)
    mask = excess >= 0.5 * (top - 1.0)
    X, Y = np.meshgrid(x_m, x_m, indexing="ij")
    w = excess[mask]
    return np.array([float(X[mask] @ w / w.sum()), float(Y[mask] @ w / w.sum())])


def plan_waypoints(points: list[tuple[float, float]]) -> list[dict]:
    """The raster as one supervisory plan (JSON, as ``POST /api/plans`` takes it): a waypoint
    :data:`PLAN_HOVER_DEPTH_M` over each point, pressed to :data:`PLAN_PRESS_N` and held."""
    return [
        {"position_m": [float(v) for v in P_FULCRUM_PATCH + np.array([x, y, PLAN_HOVER_DEPTH_M])],
         "speed_m_s": PLAN_SPEED_M_S, "press_n": PLAN_PRESS_N, "hold_s": HOLD_S, "tolerance_m": 1e-3}
        for x, y in points
    ]  # fmt: skip


class _Touches:
    """Peak force and the presses that touched (hysteresis: a press ends below half :data:`TOUCH_N`)."""

    def __init__(self) -> None:
        self.peak_n, self.presses, self.touching, self.last_s = 0.0, 0, False, 0.0

    def add(self, world: World) -> None:
        f = float(np.linalg.norm(world.f_tissue))
        self.peak_n = max(self.peak_n, f)
        if f > TOUCH_N:
            self.presses += not self.touching
            self.touching, self.last_s = True, world.t_s
        elif f < 0.5 * TOUCH_N:
            self.touching = False


def run_palpation(
    scene: str = "single-inclusion",
    controller: str | None = None,
    delay_ms: float = 0.0,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    grid_points: int = GRID_POINTS,
    grid_spacing_m: float = GRID_SPACING_M,
    mode: str = "direct",
) -> dict:
    """Raster-palpate ``scene`` on a ``grid_points`` square grid and return the metrics (JSON-ready).
    ``mode``: ``direct`` (the scripted hand through ``controller``) or ``supervisory`` (the raster as one
    plan the slave runs; ``controller`` is then unused). Raises ValueError for bad arguments."""
    if not ((1 <= grid_points <= 9 and 0.0 < grid_spacing_m * (grid_points - 1) <= 0.03) or grid_points == 1):
        raise ValueError("the raster: 1 to 9 points a side, spanning at most 30 mm")
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; valid: {', '.join(MODES)}")
    patch: dict = {"delay_ms": {"forward": delay_ms, "backward": delay_ms}}
    if controller is not None:
        patch["controller"] = controller
    try:
        world = World(WorldParams(seed=seed), apply_patch(default_config(), patch))
        world.handle(SetTissueScene({"scene": scene, "seed": seed}))
    except ValueError as exc:
        raise ValueError(str(exc)) from None
    rig = world.palpation
    assert rig is not None
    points = raster_points(grid_points, grid_spacing_m)
    run = _supervise if mode == "supervisory" else _direct
    touches, extra = run(world, points, delay_ms, progress)
    estimate = localize(rig.map.mean(), rig.map.x_m)
    centres = np.array([i.center_m[:2] for i in rig.patch.inclusions]).reshape(-1, 2)
    error_mm = None
    if estimate is not None and len(centres):
        error_mm = float(1e3 * np.linalg.norm(centres - estimate, axis=1).min())
    if progress is not None:
        progress(1.0)
    return {
        "task": "palpate", "model": "6dof", "scene": scene, "mode": mode,
        "controller": world.config.controller if mode == "direct" else None,
        "delay_ms": delay_ms, "seed": seed, "localization_error_mm": error_mm,
        "inclusion_found": estimate is not None,
        "estimate_m": None if estimate is None else estimate.tolist(),
        "true_centers_m": centres.tolist(), "completion_time_s": touches.last_s,
        "peak_force_n": touches.peak_n,
        "presses": touches.presses, "raster_points": len(points),
        "map_cells_pressed": int((rig.map.count > 0).sum()),
        "max_stiffness_ratio": float(np.nanmax(rig.map.mean())) if (rig.map.count > 0).any() else None,
        "final_mode": world.mode, "events": world.events.total,
    } | extra  # fmt: skip


def _direct(world: World, points, delay_ms: float, progress) -> tuple[_Touches, dict]:
    """The scripted hand presses the raster through the delayed loop; done at the last touch."""
    dt, scale = world.params.dt_s, world.config.scale
    anchor_m, anchor_s = world.clutch.p_master_anchor.copy(), world.clutch.p_slave_anchor.copy()
    path = waypoints(world.x_s - P_FULCRUM_PATCH, 2 * delay_ms * 1e-3, points)
    n = round(path[-1][0] / dt) + round(0.2 / dt)
    touches = _Touches()
    for k in range(n):
        goal = _along(path, k * dt) + P_FULCRUM_PATCH
        world.set_target(anchor_m + R_FULCRUM_MASTER.T @ (goal - anchor_s) / scale)
        world.step()
        touches.add(world)
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k / n)
    return touches, {}


def _supervise(world: World, points, delay_ms: float, progress) -> tuple[_Touches, dict]:
    """The raster as one plan, sent through the forward delay and run by the slave; done when the master
    learns of the plan's end (a backward delay after the slave finished)."""
    world.handle(PatchConfig({"mode": "supervisory"}))
    for _ in range(PLAN_SETTLE_TICKS):
        world.step()
    rec = world.supervisory.records[world.handle(SubmitPlan(plan_waypoints(points)))["id"]]
    limit_s = PLAN_BASE_S + PLAN_PER_POINT_S * len(points) + 4 * delay_ms * 1e-3
    n = round(limit_s / world.params.dt_s)
    touches = _Touches()
    for k in range(n):
        world.step()
        touches.add(world)
        if rec.finished_s is not None:
            break
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k / n)
    if rec.state == "done" and rec.finished_s is not None:
        touches.last_s = rec.finished_s
    return touches, {"plan_state": rec.state, "plan_failure": rec.failure or None}
