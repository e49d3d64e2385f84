"""The press-points task: its points on the tissue, direct teleoperation's cost of delay, the supervisory
plan's press under the bound, and the experiment contract (one point of the three: a short task)."""

from __future__ import annotations

import numpy as np
import pytest

from console.plant import tissue as tissue_mod
from console.sim import commands as cmd
from console.sim.experiment import _config
from console.sim.press_points import CLEARANCE_M, PRESS_N, plan_waypoints, points_on, run_press_points
from console.sim.world import World, WorldParams, default_surface


def press(mode: str, delay_ms: float, controller: str | None = "kff", n_points: int = 1) -> dict:
    world = World(WorldParams(), _config(controller, delay_ms, {}, True))
    return run_press_points(world, mode, n_points=n_points)


def test_the_points_are_above_the_default_tissue_and_a_plan_accepts_them():
    points, normals = points_on()
    surface = default_surface()
    for p, n in zip(points, normals, strict=True):
        assert tissue_mod.gap_m(surface, p) == pytest.approx(CLEARANCE_M, abs=1e-5)
        assert tissue_mod.gap_m(surface, p + CLEARANCE_M * n) == pytest.approx(0.0, abs=1e-5)
    w = World()
    w.handle(cmd.PatchConfig({"mode": "supervisory"}))
    assert w.handle(cmd.SubmitPlan(plan_waypoints(points)))["state"] == "queued"


@pytest.fixture(scope="module")
def supervised() -> dict:
    return {d: press("supervisory", d, None) for d in (0.0, 2000.0)}


def test_the_supervisory_press_reaches_its_force_within_the_bound(supervised):
    for r in supervised.values():
        assert r["done"] and r["plan_state"] == "done"
        assert PRESS_N - 0.2 <= r["hold_force_min_n"] <= r["hold_force_max_n"] <= PRESS_N + 0.2
        assert r["peak_force_n"] <= 1.01 * r["f_max_n"]
        assert r["time_over_bound_s"] == 0.0


def test_a_supervisory_plan_costs_one_round_trip_whatever_the_delay(supervised):
    """The slave runs the plan the same at any delay; the master learns of its end a round trip later."""
    fast, slow = supervised[0.0], supervised[2000.0]
    assert slow["slave_execution_s"] == pytest.approx(fast["slave_execution_s"], rel=0.01)
    assert slow["completion_time_s"] - fast["completion_time_s"] == pytest.approx(4.0, abs=0.05)


def test_direct_teleoperation_pays_a_round_trip_per_look():
    fast, slow = press("direct", 0.0), press("direct", 200.0)
    assert fast["done"] and slow["done"]
    assert slow["completion_time_s"] > fast["completion_time_s"] + 0.4 * 3
    assert slow["operator_looks"] >= 3
    assert slow["hold_force_min_n"] > PRESS_N - 0.3 and slow["peak_force_n"] < fast["f_max_n"]


def test_a_bad_mode_or_point_count_is_refused():
    w = World()
    with pytest.raises(ValueError, match="unknown mode"):
        run_press_points(w, "telepathy")
    with pytest.raises(ValueError, match="n_points"):
        run_press_points(w, "direct", n_points=4)


def test_path_error_is_the_distance_to_the_segment():
    from console.sim.press_points import segment_distance

    a, b = np.zeros(3), np.array([1.0, 0.0, 0.0])
    p = np.array([[0.5, 0.2, 0.0], [-0.3, 0.0, 0.4], [1.0, 0.0, 0.0]])
    assert segment_distance(p, a, b) == pytest.approx([0.2, 0.5, 0.0])
