"""Supervisory control in the headless world: plans through the delayed link, run on the slave under the
force bound, refused whole; shared control's confirmation of the last command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.liveconfig import ConfigError
from console.sim.world import World
from console.teleop.plans import PlanError

#: The default bump's top is at z = 0.112 m (fulcrum frame), under the resting tip at 0.10 m.
ABOVE_TOP = [0.0, 0.0, 0.111]


def supervisory_world(delay_ms: int = 0, **safety) -> World:
    w = World()
    patch: dict = {"delay_ms": {"forward": delay_ms}, "mode": "supervisory"}
    if safety:
        patch["safety"] = safety
    w.handle(cmd.PatchConfig(patch))
    for _ in range(50):
        w.step()
    return w


def run(w: World, n: int, until=None) -> dict:
    """``n`` ticks (or fewer, once ``until(w)``), sampling at 1 kHz the measured tip and the normal force."""
    tips, forces, phases = [], [], []
    for _ in range(n):
        w.step()
        tips.append(w.slave.T_measured[:3, 3].copy())
        forces.append(w.supervisory.executor.f_normal_n)
        phases.append(w.supervisory.executor.phase)
        if until is not None and until(w):
            break
    return {"tips": np.array(tips), "forces": np.array(forces), "phases": phases}


def plan_state(w: World) -> str:
    return w.snapshot()["plan"]["state"]


def finished(w: World) -> bool:
    return plan_state(w) in ("done", "aborted", "failed")


@pytest.mark.parametrize("delay_ms", [0, 2000])
def test_a_plan_reaches_every_waypoint_within_tolerance(delay_ms):
    w = supervisory_world(delay_ms)
    waypoints = [
        {"position_m": [0.008, 0.0, 0.104], "speed_m_s": 0.02, "tolerance_m": 1e-3},
        {"position_m": [0.0, 0.006, 0.1], "speed_m_s": 0.02, "tolerance_m": 5e-4, "hold_s": 0.1},
    ]
    rec = w.handle(cmd.SubmitPlan(waypoints))
    assert rec["state"] == "queued"
    out = run(w, 12_000 + 2 * delay_ms, until=finished)
    plan = w.snapshot()["plan"]
    assert plan["state"] == "done", plan
    assert [p["state"] for p in plan["waypoints"]] == ["reached", "reached"]
    for wp in waypoints:
        gap = np.linalg.norm(out["tips"] - np.asarray(wp["position_m"]), axis=1).min()
        assert gap <= wp["tolerance_m"]
    # Both directions of the link: the slave got it a forward delay after it was sent, the master learnt
    # of its end a backward delay after the slave finished.
    d = delay_ms * 1e-3
    assert plan["slave"]["received_s"] - plan["master"]["sent_s"] == pytest.approx(d, abs=2e-3)
    assert plan["master"]["finished_s"] - plan["slave"]["finished_s"] == pytest.approx(d, abs=2e-3)


def test_a_press_reaches_its_force_and_never_exceeds_the_bound():
    w = supervisory_world(0, f_max_n=2.5)
    waypoints = [{"position_m": ABOVE_TOP, "speed_m_s": 0.01, "press_n": 2.0, "hold_s": 0.5}]
    w.handle(cmd.SubmitPlan(waypoints))
    out = run(w, 15_000, until=finished)
    assert plan_state(w) == "done"
    pressing = np.array([p in ("press", "hold") for p in out["phases"]])
    assert out["forces"][pressing].max() <= 1.01 * 2.5
    held = out["forces"][np.array([p == "hold" for p in out["phases"]])]
    assert len(held) >= 500
    assert np.all(np.abs(held - 2.0) <= 0.2)
    assert w.snapshot()["plan"]["waypoints"][0]["peak_force_n"] == pytest.approx(2.0, abs=0.2)
    assert out["forces"][-1] < 0.05  # released: off the tissue


def test_an_abort_during_a_press_releases_within_the_bound():
    w = supervisory_world(300)
    w.handle(cmd.SubmitPlan([{"position_m": ABOVE_TOP, "speed_m_s": 0.01, "press_n": 3.0, "hold_s": 30.0}]))
    run(w, 20_000, until=lambda w: w.supervisory.executor.phase == "hold")
    assert w.supervisory.executor.phase == "hold"
    aborted = w.handle(cmd.AbortPlan(1))
    assert aborted["master"]["abort_requested_s"] is not None
    out = run(w, 300)  # the abort is still on its way: the press goes on
    assert out["phases"][-2] == "hold"
    out = run(w, 6_000, until=lambda w: finished(w) and w.supervisory.executor.phase == "stopped")
    plan = w.snapshot()["plan"]
    assert plan["state"] == "aborted" and plan["failure"] == "aborted"
    assert out["forces"].max() <= 1.01 * w.config.safety.f_max_n
    assert out["forces"][-1] < 0.05  # released: the tool left the tissue


def test_a_lost_link_during_a_plan_holds_the_slave():
    w = supervisory_world(100)
    w.handle(cmd.SubmitPlan([{"position_m": [0.02, 0.0, 0.1], "speed_m_s": 0.01}]))
    run(w, 1000)
    assert w.supervisory.executor.phase == "approach"
    w.slave.link_health = lambda: {"status": "lost", "kind": "udp"}
    run(w, 100)
    held = w.slave.T_measured[:3, 3].copy()
    out = run(w, 1000)
    assert w.mode == "link_lost"
    assert np.linalg.norm(out["tips"] - held, axis=1).max() < 2e-4
    assert w.supervisory.executor.state == "aborted"
    assert w.snapshot()["plan"]["failure"] == "the link was lost: the slave holds"
    assert np.linalg.norm(held - np.array([0.02, 0.0, 0.1])) > 5e-3  # it stopped short


@pytest.mark.parametrize(
    ("waypoints", "index", "field"),
    [
        ([{"position_m": [0.0, 0.0, 0.105], "speed_m_s": 0.01},
          {"position_m": [0.1, 0.0, 0.1], "speed_m_s": 0.01}], 1, "position_m"),  # outside the trocar cone
        ([{"position_m": [0.0, 0.0, 0.13], "speed_m_s": 0.01}], 0, "position_m"),  # inside the tissue
        ([{"position_m": ABOVE_TOP, "speed_m_s": 0.01, "press_n": 6.0}], 0, "press_n"),  # above the bound
        ([{"position_m": [0.0, 0.0, 0.085], "speed_m_s": 0.01, "press_n": 1.0}], 0, "press_n"),  # far
        ([{"position_m": [0.0, 0.0, 0.105], "speed_m_s": 2.0}], 0, "speed_m_s"),
        ([{"position_m": [0.0, 0.0, 0.105]}], 0, "speed_m_s"),
        ([{"position_m": [0.0, 0.0, 0.2], "speed_m_s": 0.01}], 0, "position_m"),  # beyond the insertion
    ],
)  # fmt: skip
def test_a_refused_plan_names_the_waypoint_and_changes_nothing(waypoints, index, field):
    w = supervisory_world(0)
    before = json.dumps(w.snapshot(), sort_keys=True)
    with pytest.raises(PlanError) as exc:
        w.handle(cmd.SubmitPlan(waypoints))
    assert exc.value.index == index
    assert exc.value.field == f"waypoints.{index}.{field}"
    assert json.dumps(w.snapshot(), sort_keys=True) == before
    assert w.supervisory.records == {}


def test_plans_run_in_the_supervisory_mode_only_and_one_at_a_time():
    w = World()
    with pytest.raises(ValueError, match="supervisory"):
        w.handle(cmd.SubmitPlan([{"position_m": [0.0, 0.0, 0.105], "speed_m_s": 0.01}]))
    w.handle(cmd.PatchConfig({"mode": "supervisory"}))
    w.handle(cmd.SubmitPlan([{"position_m": [0.0, 0.0, 0.105], "speed_m_s": 0.01}]))
    with pytest.raises(ValueError, match="abort it"):
        w.handle(cmd.SubmitPlan([{"position_m": [0.0, 0.0, 0.105], "speed_m_s": 0.01}]))
    with pytest.raises(ConfigError, match="abort it first"):
        w.handle(cmd.PatchConfig({"mode": "direct"}))
    assert w.handle(cmd.AbortPlan(1))["state"] == "aborted"  # still queued: it ends at once
    w.handle(cmd.PatchConfig({"mode": "direct"}))
    assert w.holding  # back to teleoperation after an Enable


def test_an_estop_ends_the_plan_at_once():
    w = supervisory_world(500)
    w.handle(cmd.SubmitPlan([{"position_m": [0.02, 0.0, 0.1], "speed_m_s": 0.01}]))
    run(w, 1500)
    w.handle(cmd.EStop())
    run(w, 2)
    assert w.mode == "estop" and w.supervisory.executor.state == "aborted"
    run(w, 600)
    assert w.snapshot()["plan"]["failure"] == "e-stop"


def test_shared_mode_confirms_the_last_command_after_the_round_trip():
    w = World()
    w.handle(cmd.PatchConfig({"mode": "shared", "delay_ms": {"forward": 200}}))
    home = w.master.position_m.copy()
    w.set_target(home + np.array([0.01, 0.0, 0.0]))
    run(w, 300)
    assert not w.snapshot()["assist"]["confirmed"]
    run(w, 3000, until=lambda w: w.snapshot()["assist"]["confirmed"])
    assist = w.snapshot()["assist"]
    assert assist["confirmed"]
    assert assist["round_trip_s"] >= 0.4 - 2e-3
    assert assist["handle_settled_s"] > assist["target_moved_s"]


def test_a_plan_is_refused_while_the_robot_holds_and_changes_nothing():
    w = supervisory_world()
    w.stalled(0.2)  # the loop stood still past the watchdog: it holds until Enable
    assert w.mode == "holding"
    before = w.snapshot()["plan"]
    with pytest.raises(ValueError, match="Enable first"):
        w.handle(cmd.SubmitPlan([{"position_m": [0.008, 0.0, 0.104], "speed_m_s": 0.02}]))
    assert w.snapshot()["plan"] == before
    w.handle(cmd.Enable())
    w.step()
    assert (
        w.handle(cmd.SubmitPlan([{"position_m": [0.008, 0.0, 0.104], "speed_m_s": 0.02}]))["state"]
        == "queued"
    )


def test_a_refused_plan_leaves_the_recording_as_it_would_have_been(tmp_path):
    """Two recorded sessions of the same world, a plan running in both; in one, a plan refused before it (a
    waypoint inside the tissue): the files read back the same rows, bit for bit, and the same events."""
    from console.record import Recorder, read_recording
    from console.sim.samples import FIELDS
    from tests.record.sessions import fake_link_snapshot

    good = [{"position_m": [0.004, 0.0, 0.105], "speed_m_s": 0.02}]
    bad = [
        {"position_m": [0.0, 0.0, 0.105], "speed_m_s": 0.01},
        {"position_m": [0.0, 0.0, 0.13], "speed_m_s": 0.01},
    ]

    def session(path, refuse_at: int | None):
        w = supervisory_world(20)
        recorder = Recorder(path=path, config=w.config.to_json(), snapshot=fake_link_snapshot,
                            flush_rows=100).start()  # fmt: skip
        for k in range(600):
            if k == refuse_at:
                with pytest.raises(PlanError):
                    w.handle(cmd.SubmitPlan(bad))
            if k == 100:
                w.handle(cmd.SubmitPlan(good))
            w.step()
            if k % 10 == 9:
                recorder.sink(w.drain_samples())
        recorder.close()
        assert recorder.error is None, recorder.error
        return read_recording(path)

    plain, refused = session(tmp_path / "plain.mcap", None), session(tmp_path / "refused.mcap", 50)
    assert plain.n == refused.n >= 600
    assert np.array_equal(plain.rows, refused.rows, equal_nan=True)
    x = plain.rows[:, FIELDS.index("slave_position_m.0")]
    assert x[-1] - x[0] > 1e-3  # the good plan moved the slave meanwhile
    assert [(e["kind"], e["message"]) for e in plain.events] == [
        (e["kind"], e["message"]) for e in refused.events
    ]
