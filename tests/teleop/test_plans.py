"""The plan module on its own: the minimum-jerk profile, waypoint checks, the executor's phases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.teleop import plans
from console.teleop.courier import Courier


def test_min_jerk_profile_golden_values():
    assert plans.min_jerk(0.0) == (0.0, 0.0, 0.0)
    assert plans.min_jerk(1.0) == (1.0, 0.0, 0.0)
    s, ds, dds = plans.min_jerk(0.5)
    assert s == pytest.approx(0.5) and ds == pytest.approx(plans.MIN_JERK_PEAK) and dds == pytest.approx(0.0)


def test_min_jerk_derivatives_match_finite_differences():
    h = 1e-6
    for s in np.linspace(0.05, 0.95, 10):
        _, v0, a0 = plans.min_jerk(s)
        assert (plans.min_jerk(s + h)[0] - plans.min_jerk(s - h)[0]) / (2 * h) == pytest.approx(v0, abs=1e-6)
        assert (plans.min_jerk(s + h)[1] - plans.min_jerk(s - h)[1]) / (2 * h) == pytest.approx(a0, abs=1e-5)


def test_a_move_never_exceeds_its_speed():
    ex = plans.PlanExecutor([0.0, 0.0, 0.1], 1e-3)
    ex.start(plans.Plan(1, (plans.Waypoint((0.02, 0.0, 0.1), 0.01),)), 0.0)
    speeds = []
    for k in range(1, 4000):
        _, v, _ = ex.step(k * 1e-3, list(ex.ref[0]), 0.0, None)
        speeds.append(math.dist(v, (0, 0, 0)))
    assert max(speeds) <= 0.01 * (1 + 1e-9)
    assert max(speeds) > 0.0099
    assert ex.state == "done"  # the measured tip is the reference here: it settles at once


@pytest.mark.parametrize(
    ("raw", "field"),
    [
        ([], "waypoints"),
        ([{"position_m": [0, 0, float("nan")], "speed_m_s": 0.01}], "waypoints.0.position_m"),
        ([{"position_m": [0, 0, 0.1], "speed_m_s": 0.01, "press_n": 5.0}], "waypoints.0.press_n"),
        ([{"position_m": [0, 0, 0.1], "speed_m_s": 0.01, "tolerance_m": 0.5}], "waypoints.0.tolerance_m"),
        ([{"position_m": [0, 0, 0.1], "speed_m_s": 0.01, "hold_s": -1}], "waypoints.0.hold_s"),
        ([{"position_m": [0, 0, 0.1], "speed_m_s": True}], "waypoints.0.speed_m_s"),
    ],
)
def test_bad_waypoints_are_refused_by_name(raw, field):
    with pytest.raises(plans.PlanError) as exc:
        plans.parse_waypoints(raw, f_max_n=5.0)
    assert exc.value.field == field


def test_waypoint_results_from_a_report():
    assert plans.waypoint_results(3, "running", 1, "press") == ["reached", "running", "pending"]
    assert plans.waypoint_results(3, "running", 1, "release") == ["reached", "reached", "pending"]
    assert plans.waypoint_results(2, "done", 2, "idle") == ["reached", "reached"]
    assert plans.waypoint_results(2, "failed", 0, "stopped") == ["failed", "pending"]


def test_the_courier_keeps_order_and_delay():
    c = Courier()
    c.send(0, "a")
    c.send(1, "b")
    assert c.deliver(9, 10) == []
    assert c.deliver(10, 10) == ["a"]
    assert c.deliver(20, 5) == ["b"]
    assert len(c) == 0
