"""The supervisor takes its inputs as arrays, lists or tuples of any float-convertible numbers, with one
answer; an unchanged tick returns the state it was given; its limits cannot be changed behind its back."""

import dataclasses

import numpy as np
import pytest

from console.safety import monitor
from console.safety.monitor import Command, Measured, MonitorLimits, MonitorState, monitor_step

DT = 1e-3
BOX = MonitorLimits(
    joint_lower=np.array([-1.0, -1.0, 0.0]),
    joint_upper=np.array([1.0, 1.0, 0.2]),
    joint_velocity_max=np.array([2.0, 2.0, 0.5]),
    workspace_lower_m=np.array([-0.1, -0.1, -0.2]),
    workspace_upper_m=np.array([0.1, 0.1, 0.0]),
    force_max_n=10.0,
)
#: As the world sets it up: no workspace box.
OPEN = MonitorLimits(BOX.joint_lower, BOX.joint_upper, BOX.joint_velocity_max, force_max_n=10.0)
BAD = (np.nan, np.inf, -np.inf)


def _same(a, b):
    (out_a, st_a), (out_b, st_b) = a, b
    np.testing.assert_array_equal(out_a.setpoint_jp, out_b.setpoint_jp)
    assert out_a.mode == out_b.mode and [e.to_json() for e in out_a.events] == [
        e.to_json() for e in out_b.events
    ]
    np.testing.assert_array_equal(st_a.setpoint_jp, st_b.setpoint_jp)
    assert (st_a.active, st_a.estop, st_a.estop_causes) == (st_b.active, st_b.estop, st_b.estop_causes)


def test_other_input_types_give_the_same_answer():
    """Integer arrays, a 2-D force, float32, np.float64 elements, lists and tuples: one answer."""
    state = MonitorState.initial(BOX)
    _, state = monitor_step(BOX, state, 0.0, DT, Command(0.0, np.array([0.0, 0.0, 0.1])), Measured(
        np.array([0.0, 0.0, 0.1]), np.zeros(3), np.array([0.0, 0.0, -0.1]), np.zeros(3)))  # fmt: skip
    ref_meas = Measured(np.array([0.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, -0.1]), np.zeros(3))
    cmd = Command(DT, np.array([1.0, 0.0, 0.0]))
    ref = monitor_step(BOX, state, DT, DT, cmd, ref_meas)
    variants = [
        Measured(np.array([0, 0, 0]), np.zeros(3, int), np.array([0.0, 0.0, -0.1]), np.zeros(3)),
        Measured(np.array([0.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, -0.1]), np.zeros((1, 3))),
        Measured(np.zeros(3, np.float32), np.zeros(3), np.array([0.0, 0.0, -0.1], np.float32), np.zeros(3)),
        Measured([np.float64(0.0)] * 3, [0.0] * 3, [0.0, 0.0, -0.1], (0.0,) * 3),
    ]
    for meas in variants:
        _same(monitor_step(BOX, state, DT, DT, Command(DT, np.array([1, 0, 0])), meas), ref)
        _same(monitor_step(BOX, state, DT, DT, Command(DT, [1.0, 0.0, 0.0]), meas), ref)
    assert ref[0].events and ref[0].events[0].kind == "velocity_limit"  # the step was rate-limited


def test_a_measurement_of_the_wrong_length_is_an_error():
    meas = Measured(np.zeros(4), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="joints"):
        monitor_step(BOX, MonitorState.initial(BOX), 0.0, DT, None, meas)


def test_an_unchanged_state_is_returned_as_it_is():
    """Between the packets of a slower master nothing changes: no new state object, a fresh output."""
    meas = Measured(np.array([0.0, 0.0, 0.1]), np.zeros(3), np.array([0.0, 0.0, -0.1]), np.zeros(3))
    cmd = Command(0.0, np.array([0.0, 0.0, 0.1]))
    _, state = monitor_step(BOX, MonitorState.initial(BOX), 0.0, DT, cmd, meas)
    out, again = monitor_step(BOX, state, DT, DT, cmd, meas)
    assert again is state and out.mode == "following"
    out.setpoint_jp[0] = 5.0  # the caller owns its output
    assert state.setpoint_jp[0] == 0.0


def test_limits_keep_read_only_copies():
    lower = np.array([-1.0, -1.0, 0.0])
    limits = dataclasses.replace(BOX, joint_lower=lower)
    lower[0] = 0.5
    assert limits.joint_lower[0] == -1.0
    with pytest.raises(ValueError):
        limits.joint_lower[0] = 0.5


@pytest.mark.parametrize("bad", BAD)
def test_a_non_finite_tip_is_a_failure_without_a_workspace_box(bad):
    """Infinite workspace bounds compare true with an infinite tip: the finiteness test comes first."""
    for tip in ([bad, 0.0, 0.0], [0.0, 0.0, bad]):
        meas = Measured(np.array([0.0, 0.0, 0.1]), np.zeros(3), np.array(tip), np.zeros(3))
        assert monitor.measured_faults(OPEN, meas) == {"non_finite_measurement": {}}
        out, state = monitor_step(OPEN, MonitorState.initial(OPEN), 0.0, DT, None, meas)
        assert out.mode == "estop" and state.estop_causes == ("non_finite_measurement",)
