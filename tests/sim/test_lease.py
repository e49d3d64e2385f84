"""The loop's side of roles and the control lease: who may send what, one holder for motion, the robot
holding when the lease ends, and the audit trail in the drained record (what recordings keep)."""

from __future__ import annotations

import numpy as np
import pytest

from console.auth.roles import Actor
from console.sim import commands as cmd
from console.sim import lease
from console.sim.world import World

OTTO = Actor("otto", "operator", "browser #1", 1)
INA = Actor("ina", "instructor", "rest")
OLGA = Actor("olga", "observer", "browser #2", 2)


def _signed(w: World, actor: Actor, command):
    return w.handle(cmd.Signed(actor, command))


def _target(w: World) -> cmd.SetMasterTarget:
    return cmd.SetMasterTarget(tuple(w.master.position_m + np.array([0.0, 0.0, 0.01])))


def test_the_audit_trail_goes_with_the_drained_rows_and_a_drag_is_one_event():
    w = World()
    _signed(w, OTTO, cmd.TakeLease())
    for _ in range(50):  # a drag: fifty targets, one stream
        _signed(w, OTTO, _target(w))
        w.step()
    _signed(w, INA, cmd.PatchConfig({"delay_ms": {"forward": 20}}))
    events = w.drain_samples()["events"]
    audit = [e for e in events if e["kind"] == "audit"]
    assert [e["values"]["command"] for e in audit] == ["SetMasterTarget", "PatchConfig"]
    assert audit[0]["values"]["user"] == "otto" and audit[1]["values"]["role"] == "instructor"
    assert audit[1]["values"]["patch"] == {"delay_ms": {"forward": 20}}
    assert any(e["kind"] == "lease" and e["values"]["user"] == "otto" for e in events)


def test_a_take_over_holds_the_robot_until_the_new_holder_enables():
    w = World()
    _signed(w, OTTO, cmd.TakeLease())
    with pytest.raises(lease.LeaseRequired):
        _signed(w, INA, cmd.TakeLease())  # without take_over
    _signed(w, INA, cmd.TakeLease(take_over=True))
    w.step()
    assert w.mode == "holding" and w.lease.holder == INA
    with pytest.raises(lease.LeaseRequired) as err:
        _signed(w, OTTO, cmd.Enable())
    assert err.value.extra["holder"]["user"] == "ina"
    _signed(w, INA, cmd.Enable())
    w.step()
    assert w.mode == "following"


def test_a_lease_nobody_renews_ends_and_the_robot_holds(monkeypatch):
    w = World()
    _signed(w, OTTO, cmd.TakeLease())
    now = lease.time.monotonic()
    monkeypatch.setattr(lease.time, "monotonic", lambda: now + lease.LEASE_TIMEOUT_S + 1.0)
    for _ in range(1001):  # the tick looks once a second; the mode says so the tick after
        w.step()
    assert w.lease is None and w.mode == "holding"
    assert any("not renewed" in e.message for e in w.events.events)


def test_a_browser_that_leaves_gives_its_lease_back():
    w = World()
    _signed(w, OTTO, cmd.TakeLease())
    lease.release_client(w, 7, "another browser left")
    assert w.lease is not None
    lease.release_client(w, 1, "the browser left")
    assert w.lease is None and w.holding


def test_refusals_change_nothing_and_the_e_stop_is_everyones():
    w = World()
    before = (w.config, w.target_p.copy(), w.lease)
    for actor, command, error in (
        (OLGA, _target(w), lease.AccessDenied),
        (OTTO, _target(w), lease.LeaseRequired),  # an operator takes the lease first
        (OTTO, cmd.PatchConfig({"gains": {"kp_n_per_m": 900.0}}), lease.AccessDenied),
        (OLGA, cmd.TakeLease(), lease.AccessDenied),
    ):
        with pytest.raises(error):
            _signed(w, actor, command)
    assert (w.config, w.lease) == (before[0], before[2]) and np.array_equal(w.target_p, before[1])
    with pytest.raises(ValueError, match="signed command inside"):
        _signed(w, INA, cmd.Signed(INA, cmd.EStop("x")))
    _signed(w, OLGA, cmd.EStop("an observer saw something"))
    w.step()
    assert w.mode == "estop"


def test_operators_tune_only_when_the_config_allows():
    w = World()
    _signed(w, OTTO, cmd.TakeLease())
    gains = cmd.PatchConfig({"gains": {"kp_n_per_m": 900.0}})
    with pytest.raises(lease.AccessDenied):
        _signed(w, OTTO, gains)
    _signed(w, INA, cmd.PatchConfig({"operators_may_tune": True}))
    _signed(w, OTTO, gains)
    assert w.config.gains["kp_n_per_m"] == 900.0
    with pytest.raises(lease.AccessDenied):  # the delay stays the instructor's
        _signed(w, OTTO, cmd.PatchConfig({"delay_ms": {"forward": 50}}))
