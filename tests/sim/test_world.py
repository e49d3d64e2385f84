"""The simulated workstation: snapshot contract, bumpless changes, clutch, e-stop, bad input."""

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.liveconfig import ConfigError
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
    assert world.config.delay_backward_ms == delays[1]  # linked by default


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
