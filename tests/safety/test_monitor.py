"""The safety supervisor (report 4.3): limits, watchdog, non-finite commands, the latching e-stop, events."""

import dataclasses
import json

import numpy as np
import pytest

from console.safety.events import Event, EventLog, force_bound_event
from console.safety.monitor import Command, Measured, MonitorLimits, MonitorState, monitor_step

LIMITS = MonitorLimits(
    joint_lower=np.array([-1.0, -1.0, 0.0]),
    joint_upper=np.array([1.0, 1.0, 0.2]),
    joint_velocity_max=np.array([2.0, 2.0, 0.5]),
    workspace_lower_m=np.array([-0.1, -0.1, -0.2]),
    workspace_upper_m=np.array([0.1, 0.1, 0.0]),
    force_max_n=10.0,
)
DT = 1e-3


def _meas(q=(0.0, 0.0, 0.1), qd=(0.0, 0.0, 0.0), tip=(0.0, 0.0, -0.1), force=(0.0, 0.0, 0.0)):
    return Measured(np.array(q, float), np.array(qd, float), np.array(tip, float), np.array(force, float))


def _cmd(t, q=(0.0, 0.0, 0.1), tip=None):
    return Command(t, np.array(q, float), None if tip is None else np.array(tip, float))


def _run(ticks, state=None, limits=LIMITS):
    """Feed ``(t, command, measured, kwargs)`` ticks; return the outputs and the final state."""
    state = state or MonitorState.initial(limits)
    outs = []
    for t, cmd, meas, kw in ticks:
        out, state = monitor_step(limits, state, t, DT, cmd, meas, **kw)
        outs.append(out)
    return outs, state


def _kinds(outs):
    return [e.kind for o in outs for e in o.events]


def test_commands_within_limits_pass_unchanged():
    outs, _ = _run([(i * DT, _cmd(i * DT, (1e-3 * i, 0.0, 0.1)), _meas(), {}) for i in range(5)])
    assert all(o.mode == "following" and not o.holding for o in outs)
    np.testing.assert_allclose(outs[-1].setpoint_jp, [4e-3, 0.0, 0.1])
    assert _kinds(outs) == []


def test_joint_limit_clamps_the_setpoint_and_logs_once():
    near = _meas(q=(0.999, 0.0, 0.1))
    ticks = [(0.0, _cmd(0.0, (0.999, 0.0, 0.1)), near, {})]
    ticks += [(i * DT, _cmd(i * DT, (1.5, 0.0, 0.1)), near, {}) for i in range(1, 6)]
    outs, _ = _run(ticks)
    np.testing.assert_allclose(outs[-1].setpoint_jp, [1.0, 0.0, 0.1])
    assert _kinds(outs) == ["joint_limit"]


def test_velocity_limit_rate_limits_the_setpoint():
    ticks = [(0.0, _cmd(0.0), _meas(), {})]
    ticks += [(i * DT, _cmd(i * DT, (0.5, 0.0, 0.1)), _meas(), {}) for i in range(1, 4)]
    outs, _ = _run(ticks)
    np.testing.assert_allclose(outs[-1].setpoint_jp[0], 3 * 2.0 * DT)
    assert outs[-1].mode == "following"
    assert _kinds(outs) == ["velocity_limit"]


def test_command_outside_the_workspace_is_refused_and_the_slave_holds():
    ticks = [(0.0, _cmd(0.0, tip=(0.0, 0.0, -0.1)), _meas(), {})]
    ticks += [(i * DT, _cmd(i * DT, (0.001, 0.0, 0.1), tip=(0.3, 0.0, -0.1)), _meas(), {}) for i in (1, 2)]
    outs, _ = _run(ticks)
    assert outs[-1].holding and outs[-1].mode == "holding"
    np.testing.assert_allclose(outs[-1].setpoint_jp, [0.0, 0.0, 0.1])
    assert _kinds(outs) == ["workspace_limit"]


@pytest.mark.parametrize(("silence_ms", "holds"), [(29, False), (31, True)])
def test_watchdog_holds_after_30_ms_of_silence(silence_ms, holds):
    """No fresh master command for 30 ms: the slave holds (dVRK, Raven II); 29 ms is still following."""
    ticks = [(0.0, _cmd(0.0), _meas(), {}), (1e-3 * silence_ms, _cmd(0.0), _meas(), {})]
    outs, _ = _run(ticks)
    assert outs[-1].holding == holds
    assert outs[-1].mode == ("link_lost" if holds else "following")
    assert _kinds(outs) == (["watchdog"] if holds else [])


def test_watchdog_clears_when_commands_flow_again():
    ticks = [(0.0, _cmd(0.0), _meas(), {})]
    ticks += [(t, _cmd(0.0), _meas(), {}) for t in (0.031, 0.032, 0.033)]
    ticks += [(0.034, _cmd(0.034, (0.001, 0.0, 0.1)), _meas(), {})]
    outs, _ = _run(ticks)
    assert _kinds(outs) == ["watchdog", "watchdog_cleared"]
    assert outs[-1].mode == "following"


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_command_is_rejected_and_the_slave_holds(bad):
    ticks = [(0.0, _cmd(0.0, (0.001, 0.0, 0.1)), _meas(), {})]
    ticks += [(i * DT, _cmd(i * DT, (bad, 0.0, 0.1)), _meas(), {}) for i in (1, 2, 3)]
    ticks += [(4 * DT, _cmd(4 * DT, (0.002, 0.0, 0.1)), _meas(), {})]
    outs, _ = _run(ticks)
    assert all(o.holding and np.all(np.isfinite(o.setpoint_jp)) for o in outs[1:4])
    np.testing.assert_allclose(outs[2].setpoint_jp, [0.001, 0.0, 0.1])
    assert outs[-1].mode == "following"
    events = [e for o in outs for e in o.events]
    assert [e.kind for e in events] == ["non_finite_command"] and events[0].severity == "error"


def test_non_finite_tip_is_rejected_too():
    outs, _ = _run([(0.0, _cmd(0.0, tip=(np.nan, 0.0, -0.1)), _meas(), {})])
    assert outs[0].holding and _kinds(outs) == ["non_finite_command"]


def test_estop_latches_until_reset_and_reset_needs_the_cause_gone():
    """Excess measured force latches the e-stop; a reset is refused while the force persists."""
    ticks = [
        (0.000, _cmd(0.000), _meas(), {}),
        (0.001, _cmd(0.001), _meas(force=(0, 0, 15.0)), {}),
        (0.002, _cmd(0.002), _meas(), {}),  # cause gone, still latched
        (0.003, _cmd(0.003), _meas(force=(0, 0, 15.0)), {"reset": True}),  # refused
        (0.004, _cmd(0.004), _meas(), {"reset": True}),  # accepted
        (0.005, _cmd(0.004), _meas(), {}),  # a command from before the reset is stale
        (0.006, _cmd(0.006, (0.001, 0.0, 0.1)), _meas(), {}),
    ]
    outs, state = _run(ticks)
    assert [o.mode for o in outs] == [
        "following",
        "estop",
        "estop",
        "estop",
        "holding",
        "holding",
        "following",
    ]
    assert _kinds(outs) == ["estop", "reset_refused", "estop_reset"]
    estop = outs[1].events[0]
    assert estop.severity == "critical" and estop.values["causes"] == ["force_limit"]
    assert not state.estop


def test_operator_estop_needs_the_button_released_before_reset():
    ticks = [
        (0.000, _cmd(0.000), _meas(), {"estop_pressed": True}),
        (0.001, _cmd(0.001), _meas(), {"estop_pressed": True, "reset": True}),
        (0.002, _cmd(0.002), _meas(), {"reset": True}),
    ]
    outs, _ = _run(ticks)
    assert [o.mode for o in outs] == ["estop", "estop", "holding"]
    assert _kinds(outs) == ["estop", "reset_refused", "estop_reset"]


@pytest.mark.parametrize(
    ("meas", "cause"),
    [
        (_meas(q=(np.nan, 0.0, 0.1)), "non_finite_measurement"),
        (_meas(q=(1.1, 0.0, 0.1)), "joint_limit"),
        (_meas(qd=(0.0, 3.5, 0.0)), "overspeed"),
        (_meas(tip=(0.0, 0.0, 0.05)), "workspace"),
        (_meas(force=(8.0, 8.0, 0.0)), "force_limit"),
    ],
)
def test_each_measured_failure_latches_the_estop(meas, cause):
    outs, state = _run([(0.0, _cmd(0.0), _meas(), {}), (DT, _cmd(DT), meas, {})])
    assert outs[-1].mode == "estop" and outs[-1].holding
    assert state.estop_causes == (cause,)
    assert np.all(np.isfinite(outs[-1].setpoint_jp))


def test_measurement_within_the_margin_is_not_a_failure():
    """A joint 1 % of its range past the limit (a controller overshoot) is tolerated; 2 % is the margin."""
    outs, _ = _run([(0.0, _cmd(0.0), _meas(q=(1.02, 0.0, 0.1)), {})])
    assert outs[0].mode == "following"


def test_estop_holds_where_the_robot_is():
    ticks = [(0.0, _cmd(0.0, (0.3, 0.0, 0.1)), _meas(q=(0.0, 0.0, 0.1)), {})]
    ticks += [(DT, _cmd(DT, (0.3, 0.0, 0.1)), _meas(q=(0.1, 0.0, 0.1), force=(0, 0, 20.0)), {})]
    outs, _ = _run(ticks)
    np.testing.assert_allclose(outs[-1].setpoint_jp, [0.1, 0.0, 0.1])


def test_monitor_event_log_is_bounded_with_a_total():
    limits = dataclasses.replace(LIMITS, event_capacity=8)
    ticks = []
    for i in range(40):  # alternate bad and good commands: one rising edge every other tick
        q = (np.nan, 0.0, 0.1) if i % 2 else (0.0, 0.0, 0.1)
        ticks.append((i * DT, _cmd(i * DT, q), _meas(), {}))
    _, state = _run(ticks, limits=limits)
    assert len(state.log.events) == 8 and state.log.total == 20 and state.log.dropped == 12
    assert state.log.events[-1].time_s == pytest.approx(39 * DT)


def test_event_log_keeps_the_newest_and_counts_all():
    log = EventLog(capacity=4)
    for i in range(10):
        log = log.append(Event(float(i), "watchdog", f"tick {i}", {"i": i}, "error"))
    assert [e.time_s for e in log.events] == [6.0, 7.0, 8.0, 9.0]
    assert log.total == 10 and log.dropped == 6
    assert [e["time_s"] for e in log.to_json(2)["events"]] == [8.0, 9.0]
    with pytest.raises(ValueError):
        EventLog(capacity=0)


def test_events_are_frozen_json_ready_and_checked():
    values = {"q": np.array([1.0, 2.0])}
    e = Event(1.5, "joint_limit", "clamped", values, "warning")
    values["q"] = "changed"
    assert e.values["q"] == [1.0, 2.0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        e.time_s = 2.0
    with pytest.raises(TypeError):
        e.values["q"] = 0
    j = e.to_json()
    assert set(j) >= {"time_s", "kind", "message", "values"} and json.loads(json.dumps(j)) == j
    with pytest.raises(ValueError):
        Event(0.0, "joint_limit", "x", {}, "fatal")
    with pytest.raises(ValueError):
        Event(0.0, "unheard_of", "x", {}, "info")


def test_force_bound_event_names_the_side():
    e = force_bound_event(0.1, 30.0, -80.0, 1.0, 10.0)
    assert e.kind == "force_bound" and e.values["side"] == "upper"
    assert force_bound_event(0.1, -30.0, 80.0, -1.0, 1.0).values["side"] == "lower"


def test_limits_are_checked():
    with pytest.raises(ValueError):
        dataclasses.replace(LIMITS, joint_upper=np.array([1.0, -2.0, 0.2]))
    with pytest.raises(ValueError):
        dataclasses.replace(LIMITS, joint_velocity_max=np.array([1.0, 1.0]))
    with pytest.raises(ValueError):
        dataclasses.replace(LIMITS, watchdog_s=0.0)
