"""The simulated workstation: snapshot contract, bumpless changes, clutch, e-stop, bad input."""

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.liveconfig import ConfigError, apply_patch, default_config
from console.sim.orientation import R_FULCRUM_MASTER
from console.sim.snapshot import check_snapshot
from console.sim.world import World, WorldParams


def run(world, n, target_offset=None):
    if target_offset is not None:
        world.set_target(world_home(world) + np.asarray(target_offset))
    xs = []
    for _ in range(n):
        world.step()
        xs.append(world.x_s.copy())
    return np.array(xs)


def world_home(world):
    if not hasattr(world, "_test_home"):
        world._test_home = world.master.position_m.copy()
    return world._test_home


@pytest.fixture
def world():
    w = World()
    world_home(w)
    return w


def test_snapshot_has_every_documented_field(world):
    run(world, 20)
    snap = world.snapshot()
    check_snapshot(snap)
    assert snap["mode"] == "following"
    assert len(snap["master"]["joints_rad"]) == 6
    assert len(snap["slave"]["actuators"]) == 6
    assert np.allclose(snap["slave"]["pose"]["position_m"], [0, 0, 0.10], atol=1e-4)


def test_slave_follows_scaled_master_motion(world):
    run(world, 1500, [0.03, 0.0, 0.0])
    moved = world.x_s - np.array([0.0, 0.0, 0.10])
    # Handle 3 cm along the master's x, scale 1:3: the tool 1 cm the same way on screen (fulcrum y).
    assert np.allclose(moved, R_FULCRUM_MASTER @ np.array([0.01, 0.0, 0.0]), atol=1e-3)
    assert np.linalg.norm(world.slave.T_measured[:3, 3] - world.x_s) < 5e-4


def test_pressing_into_tissue_gives_contact_force_and_feedback(world):
    run(world, 2000, [0.0, 0.0, -0.06])
    assert world.contact.in_contact
    f = np.linalg.norm(world.f_tissue)
    assert 0.5 <= f <= world.config.safety.f_max_n * 1.01
    # KFF-RSC feeds the contact force back: the operator feels it pushing up (master z).
    feedback = world.snapshot()["forces"]["feedback_n"]
    assert feedback[2] > 0.1


@pytest.mark.parametrize("delays", [(0, 300), (300, 0), (50, 1000)])
def test_delay_change_does_not_jump_the_slave(world, delays):
    world.handle(cmd.PatchConfig({"delay_ms": {"forward": delays[0]}}))
    run(world, 400, [0.02, 0.01, 0.0])
    world.set_target(world_home(world) + np.array([-0.02, 0.0, 0.0]))
    before = run(world, 400)
    world.handle(cmd.PatchConfig({"delay_ms": {"forward": delays[1]}}))
    after = run(world, 600)
    step_before = np.linalg.norm(np.diff(before, axis=0), axis=1).max()
    step_after = np.linalg.norm(np.diff(np.vstack([before[-1:], after]), axis=0), axis=1).max()
    # A repeated or skipped packet changes the motion's pace, never its position: no step beyond the
    # motion's own (a jump would be the whole 1.3 cm of the move).
    assert step_after <= 1.5 * step_before + 1e-5
    assert world.mode in ("following", "safety_override")
    assert world.config.delay_ms.backward == delays[1]  # linked by default


def test_controller_switch_is_bumpless(world):
    run(world, 1200, [0.0, 0.0, -0.06])
    before = world.f_s.copy()
    forces = []
    for name in ("pd", "wave", "kff", "four_channel_practical", "kff_rsc"):
        world.handle(cmd.PatchConfig({"controller": name}))
        for _ in range(100):
            world.step()
            forces.append(world.f_s.copy())
    jumps = np.linalg.norm(np.diff(np.array([before, *forces]), axis=0), axis=1)
    assert jumps.max() < 1.0  # newtons per ms, against forces of several newtons
    assert world.config.controller == "kff_rsc"


def test_clutch_holds_the_slave_and_reengages_without_jump(world):
    run(world, 1000, [0.01, 0.0, 0.0])
    world.handle(cmd.Clutch(engaged=False))
    held = world.x_s.copy()
    xs = run(world, 800, [-0.03, 0.0, 0.0])  # the hand moves back while clutched
    assert np.linalg.norm(xs - held, axis=1).max() < 2e-4
    assert world.snapshot()["mode"] == "clutched"
    world.handle(cmd.Clutch(engaged=True))
    xs = run(world, 300)
    assert np.linalg.norm(np.diff(np.vstack([held, xs]), axis=0), axis=1).max() < 2e-4
    xs = run(world, 1500, [0.0, 0.0, 0.0])  # moving right again moves the slave right from there
    assert (R_FULCRUM_MASTER.T @ (world.x_s - held))[0] > 5e-3


def test_estop_latches_until_reset(world):
    run(world, 100)
    world.handle(cmd.EStop())
    run(world, 50, [0.03, 0.0, 0.0])
    assert world.mode == "estop"
    held = world.x_s.copy()
    run(world, 300)
    assert np.allclose(world.x_s, held, atol=1e-9)
    with pytest.raises(ValueError, match="reset it first"):
        world.handle(cmd.Enable())
    world.handle(cmd.Reset())
    run(world, 50)
    assert world.mode == "following"
    kinds = [e.kind for e in world.events.events]
    assert "estop" in kinds and "estop_reset" in kinds


@pytest.mark.parametrize(
    "patch",
    [
        {"controller": "nope"},
        {"delay_ms": {"forward": -1}},
        {"delay_ms": {"forward": float("nan")}},
        {"gains": {"kp_n_per_m": 1e9}},
        {"scale": float("inf")},
        {"safety": {"f_min_n": 10.0, "f_max_n": 5.0}},
        {"unknown": 1},
    ],
)
def test_bad_patch_changes_nothing(world, patch):
    before = world.config
    with pytest.raises(ConfigError):
        world.handle(cmd.PatchConfig(patch))
    assert world.config == before
    run(world, 10)


@pytest.mark.parametrize(
    "target",
    [
        cmd.SetMasterTarget((float("nan"), 0.0, 0.0)),
        cmd.SetMasterTarget((5.0, 0.0, 0.0)),
        cmd.SetMasterTarget((0.0, 0.0, 0.1), (0.0, 0.0, 0.0, 0.0)),
        cmd.SetMasterTarget((0.0, 0.0, 0.1), gripper=2.0),
    ],
)
def test_bad_master_target_is_refused(world, target):
    before = world.target_p.copy()
    with pytest.raises(ValueError):
        world.handle(target)
    assert np.array_equal(world.target_p, before)


def test_unreachable_target_holds_at_workspace_limit_without_nan(world):
    xs = run(world, 1500, [0.3, 0.0, 0.0])  # far beyond the cone of the trocar
    assert np.all(np.isfinite(xs))
    snap = world.snapshot()
    check_snapshot(snap)
    assert any(e["kind"] == "workspace_limit" for e in snap["safety"]["events"]) or world.workspace_limit


def test_same_seed_same_trajectory():
    a, b = World(seed=3), World(seed=3)
    for w in (a, b):
        w.handle(cmd.PatchConfig({"jitter_ms": 5, "loss": 0.1, "delay_ms": {"forward": 20}}))
        world_home(w)
        run(w, 800, [0.02, 0.0, -0.02])
    assert np.array_equal(a.x_s, b.x_s)


def test_lifting_the_tool_off_releases_the_contact_phase(world):
    run(world, 1500, [0.0, 0.0, -0.06])
    assert bool(world.safety_state.in_contact)
    run(world, 1500, [0.0, 0.0, 0.0])
    # The layer holds F_min only while the operator stays on the tissue: retracting is not pushed back.
    assert not bool(world.safety_state.in_contact)
    assert np.linalg.norm(world.f_tissue) == 0.0
    assert world.x_s[2] == pytest.approx(0.10, abs=5e-4)


@pytest.mark.parametrize("forward_ms", [0, 40])
def test_a_slow_lift_off_stays_released_while_the_master_is_out(world, forward_ms):
    """Lifting at 0.1 m/s: once the mapped master is beyond the release margin the contact phase ends and
    stays ended, though the tool grazes the surface on its way up (it used to be taken back into contact
    the next tick, the contact flipping each tick and F_min pressing on while the hand was away)."""
    from console.config import RELEASE_MARGIN_M
    from console.plant import tissue

    world.handle(cmd.PatchConfig({"delay_ms": {"forward": forward_ms}}))
    run(world, 1500, [0.0, 0.0, -0.06])
    assert bool(world.safety_state.in_contact)
    flips, was, forces, gaps = 0, True, [], []
    for k in range(1500):
        world.set_target(world_home(world) + np.array([0.0, 0.0, -0.06 + 1e-4 * min(k, 400)]))
        world.step()
        now = bool(world.safety_state.in_contact)
        flips, was = flips + (now != was), now
        forces.append(float(np.linalg.norm(world.f_tissue)))
        gaps.append(tissue.gap_m(world.surface, world.msg_from_master[:3, 0]))
    out = int(np.flatnonzero(np.array(gaps) > RELEASE_MARGIN_M)[0])
    assert flips == 1 and not was
    assert max(forces[out + 50 :]) == 0.0


def test_lifting_off_just_past_the_release_margin_leaves_the_tissue():
    """A lift to 3 mm above the surface (past the 2 mm margin, a pull too weak to drop the force below
    F_min within one tick): the release holds every tick until the tool is off, it is not re-caught."""
    w = World(WorldParams(), apply_patch(default_config(), {"controller": "kff"}))
    home = w.master.position_m.copy()
    w.set_target(home + R_FULCRUM_MASTER.T @ np.array([0.0, 0.0, 0.016]) * 3.0)  # 2.8 mm into the top
    run(w, 3000)
    assert bool(w.safety_state.in_contact)
    w.set_target(home + R_FULCRUM_MASTER.T @ np.array([0.0, 0.0, 0.009]) * 3.0)  # 3 mm above it
    run(w, 3000)
    assert np.linalg.norm(w.f_tissue) == 0.0
    assert w.slave.T_measured[2, 3] == pytest.approx(0.109, abs=5e-4)


def test_registration_matches_how_the_scene_places_the_machines():
    from console.ui.layout import R_fulcrum_master_base

    assert np.allclose(R_fulcrum_master_base(), R_FULCRUM_MASTER)


@pytest.mark.parametrize("name", ["kff", "wave", "pd"])
def test_passivity_layer_switches_on_and_off_on_any_controller(world, name):
    world.handle(cmd.PatchConfig({"controller": name, "tdpa": True}))
    run(world, 300, [0.0, 0.0, -0.06])
    assert np.all(np.isfinite(world.x_s)) and world.mode != "estop"
    world.handle(cmd.PatchConfig({"tdpa": False}))
    run(world, 100)
    assert world.snapshot()["config"]["tdpa"] is False


@pytest.mark.parametrize("dt_s", [1e-3, 0.5e-3])
def test_the_configured_delay_is_the_delay_in_time_whatever_the_sample_rate(dt_s):
    """The world converts ms to its own samples once (console.teleop.channel.delay_samples_from_ms): a
    world at 2 kHz with 10 ms configured delays by 20 samples, from its start and after a change."""
    from console.sim.liveconfig import apply_patch, default_config

    config = apply_patch(default_config(), {"delay_ms": {"forward": 10, "backward": 10}})
    w = World(WorldParams(dt_s=dt_s), config)
    assert int(w.ch_fwd.delay[0]) == int(w.ch_bwd.delay[0]) == round(10e-3 / dt_s)
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 30}}))
    assert int(w.ch_fwd.delay[0]) == round(30e-3 / dt_s)
    assert w.ch_fwd.capacity >= round(2.2 / dt_s)  # the largest delay plus jitter the config allows


def test_a_tissue_stiffer_than_the_bounds_range_is_flagged_in_state_events_and_gui():
    """The force bound is exact for tissue up to safety_k_max_n_per_m (1e4 N/m); the tissue may be set to
    1e5 N/m, where the same law overshoots: the state, an event and the status say that the bound is not
    guaranteed, and say it no more once the tissue is back in range."""
    from console.safety import SafetyParams, SafetyState, step, upper_speed_m_s
    from console.safety.contact_model import step_contact
    from console.ui.status import status_markdown

    # Why the flag: the world's slave (0.5 kg, 20 N) at the approach speed, pushing, on the sampled 1-DOF
    # plant: exact at k_max, overshot beyond it (at 1e5 N/m: 31 N against 5 N).
    p = SafetyParams(m_kg=0.5, tau_max_n=20.0, k_min_n_per_m=100.0, k_max_n_per_m=1e4, f_min_n=0.5,
                     f_max_n=5.0, substeps=1)  # fmt: skip
    peaks = {}
    for k in (1e4, 5e4):
        x, v, state, peak = -0.001, float(upper_speed_m_s(p, 0.0)), SafetyState.initial(), 0.0
        for _ in range(1000):
            tau, state, _ = step(p, state, v, k * max(x, 0.0), 20.0, 1e-3)
            x, v, x_hi, _ = (float(a) for a in step_contact(np.array(x), np.array(v), tau, 1e-3, 0.5, k))
            peak = max(peak, k * max(x_hi, 0.0))
        peaks[k] = peak
    assert peaks[1e4] <= 5.0 * (1 + 1e-9) and peaks[5e4] > 1.5 * 5.0

    w = World()
    snap = w.snapshot()
    assert snap["safety"]["guaranteed"] is True and snap["safety"]["k_range_n_per_m"] == [100.0, 1e4]
    w.handle(cmd.PatchConfig({"tissue": {"stiffness_n_per_m": 5e4}}))
    w.step()
    snap = w.snapshot()
    assert snap["safety"]["guaranteed"] is False
    event = snap["safety"]["events"][-1]
    assert event["kind"] == "bound_not_guaranteed" and event["values"]["stiffness_n_per_m"] == 5e4
    snap["loop"] = {"rate_hz": 1000.0, "step_p99_ms": 1.0, "compute_p99_ms": 0.1, "overruns": 0, "ticks": 1}
    assert "not guaranteed" in status_markdown(snap)
    w.handle(cmd.PatchConfig({"tissue": {"stiffness_n_per_m": 2000}}))
    assert w.snapshot()["safety"]["guaranteed"] is True
    w.handle(cmd.PatchConfig({"safety": {"enabled": False}}))
    assert w.snapshot()["safety"]["guaranteed"] is False  # off: nothing is guaranteed


def test_a_tissue_the_master_cannot_render_passively_is_flagged_in_state_and_gui():
    """Colgate's condition with the loop's latency, b > K T (1/2 + d), at the handle: the master's least
    damping there (~0.37 N s/m through the joints that carry the force) and the loop's 2 samples from a
    position to its force allow 149 N/m felt at 1 kHz (747 N/m without latency), less with delay. The
    default (KFF+RSC at scale 1/3 on 500 N/m) is felt at 32 N/m; KFF at scale 1 on a 1e4 N/m tissue at
    1667 N/m (its PD in series): not passive."""
    from console.teleop import twoport, virtual_wall
    from console.ui.status import status_markdown

    w = World()
    r = w.snapshot()["rendering"]
    assert r["passive"] is True and r["sample_time_s"] == w.params.dt_s
    b = r["handle_damping_n_s_per_m"]
    assert 0.3 < b < 0.5
    assert r["latency_samples"] == 2
    assert r["max_passive_stiffness_n_per_m"] == pytest.approx(2 * b / (5 * w.params.dt_s))
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 10, "backward": 10}}))
    delayed = w.snapshot()["rendering"]
    assert delayed["latency_samples"] == 22
    assert delayed["max_passive_stiffness_n_per_m"] == pytest.approx(2 * b / (45 * w.params.dt_s))
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 0, "backward": 0}}))
    assert virtual_wall.handle_damping_n_s_per_m(np.eye(3), [0.2, 0.5, 3.0]) == pytest.approx(0.2)
    stiff = {"controller": "kff", "gains": {}, "scale": 1.0, "tissue": {"stiffness_n_per_m": 1e4}}
    w.handle(cmd.PatchConfig(stiff))
    snap = w.snapshot()
    r = snap["rendering"]
    assert r["felt_stiffness_n_per_m"] == pytest.approx(twoport.felt_stiffness_n_per_m("kff", None, 1e4))
    assert r["felt_stiffness_n_per_m"] == pytest.approx(1666.67, rel=1e-3)
    assert r["passive"] is False
    snap["loop"] = {"rate_hz": 1000.0, "step_p99_ms": 1.0, "compute_p99_ms": 0.1, "overruns": 0, "ticks": 1}
    assert "not passive" in status_markdown(snap)
    w.handle(cmd.PatchConfig({"controller": "pd", "gains": {}}))
    assert w.snapshot()["rendering"] == {**r, "felt_stiffness_n_per_m": 0.0, "passive": True}  # no feedback


def test_resuming_after_an_estop_without_homing_does_not_move_the_tip():
    """reset {"home": false}: the Cartesian setpoint is re-seated on the measured pose (it drifted under the
    brake while the joints were held), so the tool stays where it is when motion resumes."""
    w = World()
    w.set_target(w.master.position_m + np.array([0.01, 0.0, -0.01]))
    for _ in range(400):
        w.step()
    w.handle(cmd.EStop())
    for _ in range(300):
        w.step()
    assert w.mode == "estop"
    before = w.slave.T_measured[:3, 3].copy()
    w.handle(cmd.Reset(home=False))
    tips = []
    for _ in range(30):
        w.step()
        tips.append(w.slave.T_measured[:3, 3].copy())
    assert w.mode == "following"
    assert np.max(np.linalg.norm(np.array(tips) - before, axis=1)) < 2e-4


def test_a_pause_of_the_simulated_arms_resumes_without_a_hold():
    import time

    w = World()
    w.handle(cmd.PatchConfig({"running": False}))
    time.sleep(0.05)
    w.handle(cmd.PatchConfig({"running": True}))
    w.step()
    assert w.mode == "following"
    assert not any(e.kind == "loop_stall" for e in w.events.latest(10))


def test_a_target_moved_while_paused_does_not_make_the_slave_jump_on_start():
    """Pause, move the master target 10 mm, Start: the handle catches up with the target while the mapping
    stays frozen (as under the clutch), so the tool stays within 0.5 mm (it moved ~5 mm at once before);
    the next motion moves it again."""
    w = World()
    for _ in range(300):
        w.step()
    tip0 = w.slave.T_measured[:3, 3].copy()
    w.handle(cmd.PatchConfig({"running": False}))
    w.handle(cmd.SetMasterTarget(tuple(w.target_p + np.array([0.01, 0.0, 0.0])), (1.0, 0.0, 0.0, 0.0)))
    w.handle(cmd.PatchConfig({"running": True}))
    tips = []
    for _ in range(400):
        w.step()
        tips.append(w.slave.T_measured[:3, 3].copy())
    assert np.max(np.linalg.norm(np.array(tips) - tip0, axis=1)) < 0.5e-3
    assert w.resync_until_s is None and w.mode == "following"
    w.handle(cmd.SetMasterTarget(tuple(w.target_p + np.array([0.01, 0.0, 0.0])), (1.0, 0.0, 0.0, 0.0)))
    for _ in range(500):
        w.step()
    assert np.linalg.norm(w.slave.T_measured[:3, 3] - tips[-1]) > 2e-3
