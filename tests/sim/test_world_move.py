"""The slave's tick in one compiled call (console.sim.world_move, console.sim.command_kernel): the same
world, bit for bit, as the Python steps; taken on the quiet ticks, left to the Python steps otherwise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.plant import tissue
from console.safety import monitor_floats as fl
from console.safety.monitor import MonitorLimits, MonitorState
from console.sim import command_kernel as ck
from console.sim import commands as cmd
from console.sim import world as world_mod
from console.sim import world_move
from console.sim.world import World


def _script(w: World, k: int) -> None:
    """A session touching every branch: free motion, pressing on the tissue, a target beyond the
    workspace, a delay change, the clutch, an e-stop and its reset, a controller switch."""
    home = w._script_home
    if k == 0:
        w.set_target(home + np.array([0.02, 0.01, 0.0]))
    elif k == 300:
        w.set_target(home + np.array([0.0, 0.0, -0.06]))  # into the tissue
    elif k == 700:
        w.handle(cmd.PatchConfig({"delay_ms": {"forward": 40}}))
    elif k == 900:
        w.set_target(home + np.array([0.2, 0.0, 0.1]))  # far outside the workspace
    elif k == 1300:
        w.set_target(home + np.array([-0.01, 0.0, -0.01]))
        w.handle(cmd.Clutch(engaged=False))
    elif k == 1450:
        w.handle(cmd.Clutch(engaged=True))
    elif k == 1600:
        w.handle(cmd.EStop())
    elif k == 1700:
        w.handle(cmd.Reset())
    elif k == 1750:
        w.handle(cmd.Enable())
    elif k == 1800:
        w.handle(cmd.PatchConfig({"controller": "wave"}))
    elif k == 1900:
        w.set_target(home + np.array([0.01, -0.01, -0.07]))
        w.handle(cmd.PatchConfig({"safety": {"enabled": False}}))
    elif k == 2050:
        w.handle(cmd.PatchConfig({"safety": {"enabled": True}, "tissue": {"stiffness_n_per_m": 600}}))


def _run(monkeypatch, compiled: bool, n: int = 2200, surface=None):
    """The scripted session; with ``compiled`` False neither compiled call is made. The answers of the
    compiled tick from the command (DONE, GATE, or None: refused) and of the slave-side call."""
    answers, sides, codes = [], [], []
    slave_side, take = world_move.slave_side, world_move._take

    def move(*args, **kwargs):
        out = world_move.compiled_move(*args) if compiled else None
        answers.append(out)
        return out

    def side(*args):
        sides.append(slave_side(*args) if compiled else False)
        return sides[-1]

    monkeypatch.setattr(world_mod, "compiled_move", move)
    monkeypatch.setattr(world_move, "slave_side", side)
    monkeypatch.setattr(world_move, "_take", lambda *a: codes.append(take(*a)) or codes[-1])
    w = World()
    if surface is not None:
        w.surface = surface
    w._script_home = w.master.position_m.copy()
    for k in range(n):
        _script(w, k)
        try:
            w.step()
        except ValueError:
            pass
    monkeypatch.undo()
    return w, codes, sides


def _same_worlds(fast: World, slow: World, n: int = 2200) -> None:
    # The record: every column of every tick (positions, quaternions, actuators, forces, energy, mode).
    a, b = fast.samples.rows[: fast.samples.n], slow.samples.rows[: slow.samples.n]
    assert a.shape == b.shape and a.shape[0] == n
    assert np.array_equal(a.view(np.int64), b.view(np.int64))
    assert [e.to_json() for e in fast.events.events] == [e.to_json() for e in slow.events.events]
    for name in ("x_s", "v_s", "R_s", "f_tissue", "f_applied"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
    fs, ss = fast.slave, slow.slave
    assert fs.setpoint == ss.setpoint and fs.joints == ss.joints
    assert np.array_equal(fs.T_setpoint, ss.T_setpoint) and np.array_equal(fs.T_measured, ss.T_measured)
    assert np.array_equal(fs._servo_x, ss._servo_x) and np.array_equal(fs.target, ss.target)
    assert np.array_equal(fs.hydro.in_flight.buffer, ss.hydro.in_flight.buffer)
    assert np.array_equal(fast.monitor_state.setpoint_jp, slow.monitor_state.setpoint_jp)
    assert fast.monitor_state.last_command_time_s == slow.monitor_state.last_command_time_s
    assert fast.safety_state == slow.safety_state and fast.safety_active == slow.safety_active
    assert fast.contact.penetration_m == slow.contact.penetration_m
    assert np.array_equal(fast.contact.normal, slow.contact.normal)


def test_the_compiled_slave_side_leaves_the_world_of_the_python_steps_to_the_bit(monkeypatch):
    fast, codes, sides = _run(monkeypatch, compiled=True)
    slow, _, _ = _run(monkeypatch, compiled=False)
    _same_worlds(fast, slow)
    # The session had workspace limits, force-bound takeovers, an e-stop and its reset; the compiled calls
    # took most ticks: rate-limited setpoints log a velocity limit (the monitor's array code), refused poses
    # and an e-stop are the Python steps'.
    kinds = {e.kind for e in fast.events.events}
    assert {"workspace_limit", "force_bound", "estop", "estop_reset", "velocity_limit"} <= kinds
    assert sides.count(True) > 1500 and sides.count(False) > 50  # the e-stop: 100 ticks
    assert codes.count(ck.DONE) > 900 and codes.count(ck.GATE) > 100 and codes.count(None) > 100


@pytest.mark.parametrize(
    "surface",
    [
        tissue.ParaboloidPatch(origin_m=[0.0, 0.0, 0.125], R_fulcrum_patch=np.diag([1.0, -1.0, -1.0])),
        tissue.Plane(point_m=[0.0, 0.0, 0.115], normal=[0.1, 0.0, -1.0]),  # no float form: Python's
    ],
)
def test_other_surfaces_give_the_world_of_the_python_steps_to_the_bit(monkeypatch, surface):
    fast, _, sides = _run(monkeypatch, compiled=True, n=1200, surface=surface)
    slow, _, _ = _run(monkeypatch, compiled=False, n=1200, surface=surface)
    _same_worlds(fast, slow, 1200)
    assert fast.contact.in_contact or fast.events.total
    assert sides.count(True) > 600 if isinstance(surface, tissue.ParaboloidPatch) else True not in sides


def test_a_world_moving_and_pressing_on_the_tissue_takes_the_compiled_call_on_every_tick(monkeypatch):
    """The benchmark's world (console.bench.loop): nothing to log, so no tick needs the Python steps."""
    from console.bench.loop import _world_in_motion

    w = _world_in_motion()
    for _ in range(400):  # past its last rate-limited setpoint (a velocity-limit event)
        w.step()
    sides, codes = [], []
    slave_side, take = world_move.slave_side, world_move._take
    monkeypatch.setattr(world_move, "slave_side", lambda *a: sides.append(slave_side(*a)) or sides[-1])
    monkeypatch.setattr(world_move, "_take", lambda *a: codes.append(take(*a)) or codes[-1])
    for _ in range(1000):
        w.step()
    assert w.contact.in_contact and w.safety_state.in_contact
    assert sides == [True] * 1000 and codes == [ck.DONE] * 1000


def test_a_refused_pose_is_left_to_the_python_steps_with_nothing_changed():
    w = World()
    for _ in range(50):
        w.step()
    s = w.slave
    before = (s.setpoint, s.T_setpoint.copy(), s._servo_x.copy(), s.hydro.in_flight.buffer.copy())
    bad_R = np.diag([1.0, 1.0, -1.0])  # a reflection: not a rigid pose
    assert world_move.compiled_move(w, w.x_s.copy(), bad_R, 0.004, w.t_s + 1.0) is None
    unreachable = w.x_s + np.array([0.3, 0.0, 0.0])
    assert world_move.compiled_move(w, unreachable, w.R_s.copy(), 0.004, w.t_s + 1.0) is None
    assert world_move.compiled_move(w, w.x_s.copy(), w.R_s.copy(), 1.0, w.t_s + 1.0) is None  # gripper
    assert s.setpoint is before[0] and np.array_equal(s.T_setpoint, before[1])
    assert np.array_equal(s._servo_x, before[2]) and np.array_equal(s.hydro.in_flight.buffer, before[3])
    with pytest.raises(ValueError, match="not a rigid transform"):
        w._move_slave(w.x_s.copy(), w.v_s.copy(), bad_R, 0.004, w.t_s + 1.0)


def test_a_stale_command_or_an_odd_state_is_left_to_the_python_steps():
    w = World()
    for _ in range(20):
        w.step()
    x, R = w.x_s.copy(), w.R_s.copy()
    assert world_move.compiled_move(w, x, R, 0.004, w.monitor_state.last_command_time_s) is None  # stale
    assert world_move.compiled_move(w, x.astype(np.float32), R, 0.004, w.t_s + 1.0) is None
    assert world_move.compiled_move(w, x, np.asfortranarray(R[:, ::-1]), 0.004, w.t_s + 1.0) is None
    w.estop_requested = True
    assert world_move.compiled_move(w, x, R, 0.004, w.t_s + 1.0) is None


def _limits(rng) -> MonitorLimits:
    lo = rng.uniform(-1.0, 0.0, 6)
    hi = lo + rng.uniform(0.5, 2.0, 6)
    if rng.random() < 0.2:
        lo[rng.integers(6)] = -math.inf
    w_lo, w_hi = np.array([-0.1, -0.1, 0.0]), np.array([0.1, 0.1, 0.2])
    if rng.random() < 0.2:
        w_lo, w_hi = np.full(3, -math.inf), np.full(3, math.inf)
    return MonitorLimits(
        joint_lower=lo, joint_upper=hi, joint_velocity_max=rng.uniform(0.1, 2.0, 6),
        workspace_lower_m=w_lo, workspace_upper_m=w_hi,
        force_max_n=math.inf if rng.random() < 0.2 else 8.0,
    )  # fmt: skip


def test_the_monitors_fresh_gate_decides_as_its_quiet_tick():
    """3000 random ticks with a fresh command, in and out of every bound: the compiled gate gives the
    quiet tick's setpoint to the bit, or declines exactly when the quiet tick does."""
    rng = np.random.default_rng(7)
    declined = 0
    limits = None
    for trial in range(3000):
        limits = _limits(rng) if trial % 50 == 0 else limits
        lf = limits._floats
        lo, hi = limits.joint_lower, limits.joint_upper
        mid = np.where(np.isfinite(lo), (lo + hi) / 2, hi - 0.5)
        q = mid + rng.normal(0, 0.15, 6)
        qd = rng.normal(0, 0.3, 6) * limits.joint_velocity_max
        tip = rng.normal([0, 0, 0.1], 0.03)
        force = rng.normal(0, 2.0, 3)
        cmd_q = q + rng.normal(0, 1e-4, 6) + rng.normal(0, 0.05, 6) * (rng.random() < 0.1)
        cmd_tip = rng.normal([0, 0, 0.1], 0.03)
        hold = None if rng.random() < 0.1 else q + rng.normal(0, 1e-4, 6)
        for arr in (q, qd, tip, force, cmd_q, cmd_tip):
            if rng.random() < 0.02:
                arr[rng.integers(arr.size)] = rng.choice([math.nan, math.inf, -math.inf])
        state = MonitorState(last_command_time_s=0.5, setpoint_jp=hold)
        want = fl.quiet_tick(lf, state, 1.0, 1e-3, 1.0, cmd_q, cmd_tip, q, qd, tip, force)
        got = fl.fresh_gate_compiled(
            q, qd, tip, force, cmd_q, cmd_tip, q if hold is None else hold, 1e-3, lf.gate
        )
        if want is None:
            declined += 1
            assert got.size == 0, trial
        else:
            assert want[1] == "following" and got.size == 6, trial
            assert np.array_equal(got.view(np.int64), want[0].view(np.int64)), trial
    assert 600 < declined < 2400, declined  # both answers well represented


def test_the_slave_sides_arguments_hand_the_kernel_the_arms_own_delay_line():
    """The kernel advances the hydraulic line in place: the one the arm holds, at the slot it reads."""
    w = World()
    for _ in range(30):
        w.step()
    hold = world_move._monitor_hold(w, 0.004, w.t_s + 1.0)
    args = world_move._side_args(w, w.f_s, False, [1.0, 0.0, 0.0, 0.0], 0.004, hold)
    assert args[world_move._SIDE_LINE] is w.slave._hydro_floats()[0]
    assert args[world_move._SIDE_CMD] == 0.004 and args[world_move._SIDE_CMD + 7] is hold


def test_an_error_inside_the_compiled_call_leaves_the_python_steps_the_world_as_it_was(monkeypatch):
    """A kernel that raises (a division by zero deep in a solve) hands the tick to the Python steps with
    the hydraulic line as it was, so they raise the same error from the same state."""
    w = World()
    for _ in range(50):
        w.step()
    line_before = w.slave._hydro_floats()[0].copy()

    calls = []

    def raising(*args):
        calls.append(args[world_move._SIDE_LINE])
        args[world_move._SIDE_LINE][:] = 99.0  # written, as the arm's step writes it, then the error
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(world_move.sk, "step", raising)
    assert world_move.slave_side(w, w.f_s.copy(), False, [1.0, 0.0, 0.0, 0.0], 0.004, w.t_s + 1.0) is False
    assert len(calls) == 1 and calls[0] is w.slave._hydro_floats()[0]
    assert np.array_equal(w.slave._hydro_floats()[0], line_before)
