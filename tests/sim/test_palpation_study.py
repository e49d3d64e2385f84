"""The palpation search by supervisory plan, and the palpation study over delay: the plan localises the
inclusion whatever the delay, its time barely grows with it; the study's table and plot."""

from __future__ import annotations

import pytest

from console.sim.palpate import plan_waypoints, raster_points, run_palpation
from console.sim.palpation_rig import P_FULCRUM_PATCH
from console.sim.palpation_study import plot_study, run_study, table

#: A 2 x 2 raster 6 mm apart (the 10 mm face covers the inclusion at (4, -3) mm): four presses.
TINY = {"grid_points": 2}


@pytest.fixture(scope="module")
def by_plan():
    return {
        d: run_palpation("single-inclusion", delay_ms=d, mode="supervisory", **TINY) for d in (0.0, 500.0)
    }


def test_the_supervisory_search_localizes_within_2_mm(by_plan):
    for r in by_plan.values():
        assert r["plan_state"] == "done", r
        assert r["inclusion_found"] and r["localization_error_mm"] < 2.0, r
        assert r["presses"] == r["raster_points"] == 4, r
        assert r["mode"] == "supervisory" and r["controller"] is None


def test_the_plan_pays_the_delay_once_each_way(by_plan):
    extra_s = by_plan[500.0]["completion_time_s"] - by_plan[0.0]["completion_time_s"]
    assert extra_s == pytest.approx(1.0, abs=0.05)  # the forward and the backward delay, once


def test_the_plan_presses_every_raster_point_from_2_mm_over_it():
    points = raster_points(3)
    plan = plan_waypoints(points)
    assert len(plan) == 9
    for (x, y), wp in zip(points, plan, strict=True):
        assert wp["position_m"] == pytest.approx([x, y, P_FULCRUM_PATCH[2] - 0.002])
        assert wp["press_n"] > 0 and wp["hold_s"] > 0


def test_bad_arguments_are_value_errors():
    with pytest.raises(ValueError, match="unknown mode"):
        run_palpation(mode="telepathy")
    with pytest.raises(ValueError, match="unknown mode"):
        run_study(["direct pd"], [0.0])
    with pytest.raises(ValueError, match="2 to 9"):
        run_study(["supervisory"], [0.0], grid_points=1)
    with pytest.raises(ValueError, match="unknown scene"):
        run_study(["supervisory"], [0.0], scene="liver")


ROWS = [
    {"mode": m, "delay_ms": d, "found": e is not None, "plan_state": None, "cpu_s": 1.0,
     "localization_error_mm": e, "completion_time_s": t, "peak_force_n": 1.4, "presses": 25}
    for m, e, t in (("direct kff", 0.3, 28.0), ("supervisory", None, 118.0))
    for d in (0.0, 500.0)
]  # fmt: skip


def test_the_table_and_the_plot(tmp_path):
    text = table(ROWS)
    assert text.count("\n") == 1 + len(ROWS)
    assert "| direct kff | 500 | 0.30 | 28.0 | 1.40 | 25 |" in text and "not found" in text
    plot_study(ROWS, str(tmp_path / "study.png"))
    assert (tmp_path / "study.png").stat().st_size > 1000
