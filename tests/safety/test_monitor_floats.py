"""The supervisor's float path (console.safety.monitor_floats) against its array code, tick by tick."""

import dataclasses
import json

import numpy as np
import pytest

from console.safety import monitor, monitor_floats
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
#: Infinite bounds where the limits allow them: no lower stop, no speed limit, no force limit, half a box.
WIDE = MonitorLimits(
    joint_lower=np.array([-np.inf, -1.0, 0.0]),
    joint_upper=BOX.joint_upper,
    joint_velocity_max=np.array([np.inf, 2.0, 0.5]),
    workspace_lower_m=np.array([-np.inf, -0.1, -0.2]),
    workspace_upper_m=np.array([np.inf, 0.1, 0.0]),
)
LIMITS = {"box": BOX, "open": OPEN, "wide": WIDE}
BAD = (np.nan, np.inf, -np.inf)


def _maybe_bad(rng, a, p):
    if rng.random() < p:
        a[rng.integers(a.size)] = rng.choice(BAD)
    return a


def _as(rng, a):
    """The same numbers as the array, a list or a tuple (the float path takes all three)."""
    if a is None:
        return None
    return [a, a.tolist(), tuple(a.tolist())][rng.integers(3)]


def _ticks(rng, n):
    """Quiet ticks mostly; now and then a silence (stale or no command), a clamp, a fast step, a refused or
    non-finite command, a failure of every kind, the e-stop button, a reset."""
    ticks, q, cmd_time, silent = [], np.array([0.0, 0.0, 0.1]), 0.0, 0
    for i in range(n):
        t = (i + 1) * DT
        if silent == 0 and rng.random() < 0.01:
            silent = int(rng.integers(5, 60))  # the watchdog fires past 30 ticks
        if silent:
            silent -= 1
        else:
            cmd_time = t if rng.random() < 0.9 else cmd_time  # 10 %: the same packet again
        if not silent:  # the master stands still while silent: no jump when it resumes
            q = np.clip(
                q + rng.normal(0, 1.0, 3) * [1.0, 1.0, 0.25] * DT * 0.8, BOX.joint_lower, BOX.joint_upper
            )
        cmd_q = q.copy()
        if rng.random() < 0.03:
            cmd_q += rng.normal(0, 0.5, 3)  # beyond a joint limit
        if rng.random() < 0.03:
            cmd_q += rng.normal(0, 0.01, 3)  # faster than the velocity limit
        _maybe_bad(rng, cmd_q, 0.01)
        u = rng.random()
        tip = None if u < 0.3 else rng.uniform(-0.09, 0.09, 3) - [0.0, 0.0, 0.1]
        if tip is not None and u > 0.97:
            tip[rng.integers(3)] = rng.choice([0.3, -0.5, *BAD])
        meas_q = q + rng.normal(0, 1e-3, 3)
        if rng.random() < 0.003:
            meas_q[rng.integers(3)] += rng.choice([-1.0, 1.0]) * 0.5
        qd = rng.normal(0, 0.3, 3) * [1.0, 1.0, 0.1]
        if rng.random() < 0.003:
            qd[rng.integers(3)] = 4.0
        m_tip = rng.uniform(-0.1, 0.1, 3) - [0.0, 0.0, 0.1]
        if rng.random() < 0.003:
            m_tip[rng.integers(3)] = rng.choice([0.2, -0.4, 1e3])
        force = rng.normal(0, 1.0, 3) * rng.choice([1.0, 10.0], p=[0.995, 0.005])
        for a in (meas_q, qd, m_tip, force):
            _maybe_bad(rng, a, 0.001)
        command = None if rng.random() < 0.02 else (cmd_time, cmd_q, tip)
        kw = {"estop_pressed": bool(rng.random() < 0.002), "reset": bool(rng.random() < 0.1)}
        ticks.append((t, command, (meas_q, qd, m_tip, force), kw))
    return ticks


def _array_only(monkeypatch):
    """No float shortcut anywhere: the reference."""
    monkeypatch.setattr(monitor, "_quiet", lambda *a, **k: None)
    monkeypatch.setattr(monitor, "_all_clear", lambda *a: False)
    monkeypatch.setattr(monitor, "_within_limits", lambda *a: None)


def _events_json(events):
    return json.dumps([e.to_json() for e in events], sort_keys=True)


def _assert_same(a, b):
    (out_a, state_a), (out_b, state_b) = a, b
    np.testing.assert_array_equal(out_a.setpoint_jp, out_b.setpoint_jp)
    assert out_a.setpoint_jp.dtype == out_b.setpoint_jp.dtype == float
    assert (out_a.mode, out_a.holding) == (out_b.mode, out_b.holding)
    assert _events_json(out_a.events) == _events_json(out_b.events)
    for f in dataclasses.fields(MonitorState):
        va, vb = getattr(state_a, f.name), getattr(state_b, f.name)
        if f.name == "setpoint_jp":
            assert (va is None) == (vb is None)
            if va is not None:
                np.testing.assert_array_equal(va, vb)
                assert va.dtype == vb.dtype
        elif f.name == "log":  # the same log before the tick (the caller's state), so the same tail
            assert (va.capacity, va.total, len(va.events)) == (vb.capacity, vb.total, len(vb.events))
            assert va.events[: -len(out_a.events) or None] == vb.events[: -len(out_b.events) or None]
        else:
            assert va == vb, f.name
    assert not np.shares_memory(out_a.setpoint_jp, state_a.setpoint_jp)


@pytest.mark.parametrize("name", list(LIMITS))
def test_monitor_step_equals_the_array_code_tick_by_tick(name, monkeypatch):
    """From the same state, every tick: the float path (and the floats entry point with arrays, lists or
    tuples) gives the array code's setpoint, mode, events and state, to the bit."""
    limits, rng = LIMITS[name], np.random.default_rng(31)
    quiet = []
    spy = monitor_floats.quiet_tick

    def counting(*a):
        quiet.append(spy(*a) is not None)
        return spy(*a)

    state, kinds = MonitorState.initial(limits), set()
    for t, command, meas, kw in _ticks(rng, 4000):
        cmd = None if command is None else Command(*command)
        with monkeypatch.context() as m:
            m.setattr(monitor_floats, "quiet_tick", counting)
            fast = monitor_step(limits, state, t, DT, cmd, Measured(*meas), **kw)
        c_time, c_q, c_tip = (None, None, None) if command is None else command
        floats = monitor.monitor_step_floats(
            limits, state, t, DT, c_time, _as(rng, c_q), _as(rng, c_tip), *(_as(rng, a) for a in meas), **kw
        )
        with monkeypatch.context() as m:
            _array_only(m)
            ref = monitor_step(limits, state, t, DT, cmd, Measured(*meas), **kw)
        _assert_same(fast, ref)
        _assert_same(floats, ref)
        kinds |= {e.kind for e in ref[0].events}
        state = ref[1]
    assert 0.6 * len(quiet) < sum(quiet) < len(quiet)  # both paths exercised
    expected = {"estop", "estop_reset", "watchdog", "watchdog_cleared", "joint_limit", "velocity_limit"}
    assert expected <= kinds


def test_other_input_types_take_the_array_code_and_agree(monkeypatch):
    """Integer arrays, 2-D force, float32, np.float64 elements: no float shortcut, same answer."""
    state = MonitorState.initial(BOX)
    _, state = monitor_step(BOX, state, 0.0, DT, Command(0.0, np.array([0.0, 0.0, 0.1])), Measured(
        np.array([0.0, 0.0, 0.1]), np.zeros(3), np.array([0.0, 0.0, -0.1]), np.zeros(3)))  # fmt: skip
    variants = [
        Measured(np.array([0, 0, 0]), np.zeros(3, int), np.array([0.0, 0.0, -0.1]), np.zeros(3)),
        Measured(np.array([0.0, 0.0, 0.1]), np.zeros(3), np.array([0.0, 0.0, -0.1]), np.zeros((1, 3))),
        Measured(np.zeros(3, np.float32), np.zeros(3), np.array([0.0, 0.0, -0.1], np.float32), np.zeros(3)),
        Measured([np.float64(0.0)] * 3, [0.0] * 3, [0.0, 0.0, -0.1], [0.0] * 3),
    ]
    for meas in variants:
        cmd = Command(DT, np.array([1, 0, 0]))
        assert monitor._quiet(BOX, state, DT, DT, cmd.time_s, cmd.setpoint_jp, None, meas.joints,
                              meas.joint_velocity, meas.tip_position_m, meas.force_n) is None  # fmt: skip
        fast = monitor_step(BOX, state, DT, DT, cmd, meas)
        with monkeypatch.context() as m:
            _array_only(m)
            _assert_same(fast, monitor_step(BOX, state, DT, DT, cmd, meas))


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
    """Infinite workspace bounds compare true with an infinite tip; the float shortcut must not."""
    for tip in ([bad, 0.0, 0.0], [0.0, 0.0, bad]):
        meas = Measured(np.array([0.0, 0.0, 0.1]), np.zeros(3), np.array(tip), np.zeros(3))
        assert monitor.measured_faults(OPEN, meas) == {"non_finite_measurement": {}}
        out, state = monitor_step(OPEN, MonitorState.initial(OPEN), 0.0, DT, None, meas)
        assert out.mode == "estop" and state.estop_causes == ("non_finite_measurement",)
