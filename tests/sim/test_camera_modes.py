"""The camera arm driven by the console: the hand mapped in the scope's view, the camera clutch, follow and
look-at (issue: the surgeon's view). Every check runs the world's own tick."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.kinematics.scope import aim_joints, pointing_error_rad
from console.plant import tissue as tissue_mod
from console.sim import commands as cmd
from console.sim.camera_arm import holder
from console.sim.experiment import run_experiment
from console.sim.liveconfig import ConfigError
from console.sim.orientation import R_FULCRUM_MASTER, R_VIEW_MASTER
from console.sim.world import VIDEO_UPDATES, World
from console.vision.synthetic import laparoscope_intrinsics


def _run(w: World, ticks: int) -> None:
    for _ in range(ticks):
        w.step()


def _pixel(w: World, p_fulcrum_m) -> np.ndarray:
    """Where the point lands in the scope's image (pixels, u right, v down) with its intrinsics."""
    T, _ = w.camera.pose(w.config.camera)
    x, y, z = T[:3, :3].T @ (np.asarray(p_fulcrum_m) - T[:3, 3])
    assert z > 0
    K = laparoscope_intrinsics(320, 256, fov_deg=w.config.camera.fov_deg).K
    u, v, s = K @ np.array([x, y, z])
    return np.array([u / s, v / s])


def _tip(w: World) -> np.ndarray:
    return w.slave.T_measured[:3, 3].copy()


def test_the_view_and_master_frames_make_the_lab_registration_a_camera_behind_the_surgeon():
    # R_FULCRUM_MASTER is the mapping of a camera looking from the surgeon at the site: right stays right.
    R_fulcrum_labcam = R_FULCRUM_MASTER @ R_VIEW_MASTER.T
    assert np.allclose(R_fulcrum_labcam @ R_fulcrum_labcam.T, np.eye(3))
    assert np.isclose(np.linalg.det(R_VIEW_MASTER), 1.0)
    assert np.allclose(R_VIEW_MASTER @ [1, 0, 0], [1, 0, 0])  # the surgeon's right is the image's right
    assert np.allclose(R_VIEW_MASTER @ [0, 0, 1], [0, -1, 0])  # up is up


def test_the_default_mapping_is_the_lab_registration():
    w = World()
    assert np.array_equal(w.mapping.R_slave_master, R_FULCRUM_MASTER)


@pytest.mark.parametrize("seed", range(6))
def test_a_hand_step_to_the_right_moves_the_tool_right_on_the_screen_whatever_the_scope(seed):
    rng = np.random.default_rng(seed)
    w = World()
    joints = {"pan_rad": rng.uniform(-0.3, 0.3), "tilt_rad": rng.uniform(-0.3, 0.3),
              "roll_rad": rng.uniform(-math.pi, math.pi)}  # fmt: skip
    w.handle(
        cmd.SetCamera({"lens_angle_deg": (0, 30, 45)[seed % 3], "mapping_frame": "scope", "joints": joints})
    )
    _run(w, 3000)  # the arm arrives, the mapping follows it
    assert not w.camera.moving
    before = _pixel(w, _tip(w))
    w.set_target(w.target_p + R_VIEW_MASTER.T @ np.array([0.02, 0.0, 0.0]))  # the hand along the view's +x
    _run(w, 1500)
    du, dv = _pixel(w, _tip(w)) - before
    assert du > 10.0  # pixels, on a 320-wide image
    assert abs(dv) < 0.05 * du


def test_when_the_camera_moves_the_instrument_holds_still_and_the_mapping_follows():
    w = World()
    w.handle(cmd.SetCamera({"mapping_frame": "scope"}))
    _run(w, 500)
    tip = _tip(w)
    w.handle(cmd.SetCamera({"joints": {"pan_rad": 0.3, "tilt_rad": -0.2, "roll_rad": 1.0}}))
    drift = 0.0
    for _ in range(3000):
        w.step()
        drift = max(drift, float(np.linalg.norm(_tip(w) - tip)))
    assert drift < 1e-9  # no jump while the registration follows the camera
    T, _ = w.camera.pose(w.config.camera)
    assert np.allclose(w.mapping.R_slave_master, T[:3, :3] @ R_VIEW_MASTER)
    assert w.mode == "following"


def test_the_camera_clutch_moves_the_scope_and_no_instrument_joint():
    w = World()
    w.handle(cmd.SetCamera({"mode": "clutch", "mapping_frame": "scope"}))
    _run(w, 300)
    actuators, tip = np.array(w.slave.actuators_measured), _tip(w)
    centre = w.camera.pose(w.config.camera)[0] @ np.array([0.0, 0.0, 0.07, 1.0])  # 70 mm down the axis
    cam = w.handle(cmd.SetCamera({"pedal": True}))
    assert cam["pedal"] is True
    w.set_target(w.target_p + R_VIEW_MASTER.T @ np.array([0.03, 0.0, 0.0]))  # the hand to the right
    _run(w, 2000)
    assert w.mode == "clutched"
    assert np.array_equal(np.array(w.slave.actuators_measured), actuators)
    # The scope followed the hand: the view turned right, so what was in the middle is now left of it.
    assert _pixel(w, centre[:3])[0] < 160 - 20
    w.handle(cmd.SetCamera({"pedal": False}))
    _run(w, 500)
    assert np.linalg.norm(_tip(w) - tip) < 1e-9  # released without a jump
    before = _pixel(w, _tip(w))
    w.set_target(w.target_p + R_VIEW_MASTER.T @ np.array([0.02, 0.0, 0.0]))
    _run(w, 1500)
    assert _pixel(w, _tip(w))[0] - before[0] > 10.0  # and the hand maps through the new view


def test_leaving_the_clutch_mode_lets_go_of_the_pedal():
    w = World()
    w.handle(cmd.SetCamera({"mode": "clutch", "pedal": True}))
    assert w.camera_pedal
    w.handle(cmd.SetCamera({"mode": "fixed"}))
    assert not w.camera_pedal
    with pytest.raises(ConfigError, match="clutch mode"):
        w.handle(cmd.SetCamera({"pedal": True}))


def _sweep(w: World, radius_m: float = 0.06, seconds: float = 6.0) -> float:
    """The hand around a circle (the tip around one of a third the size): the fraction of camera updates
    with the tip in view."""
    home = w.target_p.copy()
    seen = []
    for k in range(round(seconds / w.params.dt_s)):
        t = k * w.params.dt_s
        a = 2 * math.pi * 0.2 * t
        w.set_target(home + min(t, 1.0) * radius_m * np.array([math.cos(a) - 1, math.sin(a), 0.0]))
        w.step()
        if k % 10 == 0:
            seen.append(w.camera_json()["tool_in_view"])
    return float(np.mean(seen))


def test_follow_keeps_the_tool_in_view_where_a_fixed_scope_loses_it():
    fixed = World()
    assert _sweep(fixed) < 0.9
    w = World()
    w.handle(cmd.SetCamera({"mode": "follow"}))
    assert _sweep(w) >= 0.99
    assert w.camera.joints != World().camera.joints


def test_follow_tracks_the_tip_as_the_video_shows_it():
    w = World()
    w.handle(cmd.SetCamera({"mode": "follow", "video_latency_ms": 200}))
    _run(w, 1000)
    assert len(w.tip_video) == VIDEO_UPDATES
    late = w._tip_in_video(200.0)  # a camera update more, and the tip 20 updates (200 ms) back
    assert np.array_equal(late, w.tip_video[-21])
    assert np.array_equal(w._tip_in_video(0.0), w.tip_video[-1])


@pytest.mark.parametrize("lens", [0, 30, 45])
def test_look_at_points_the_optical_axis_within_a_degree(lens):
    w = World()
    point = [0.02, -0.015, 0.115]
    w.handle(cmd.SetCamera({"lens_angle_deg": lens, "mode": "look_at", "look_at_m": point}))
    _run(w, 3000)
    assert not w.camera.moving
    T, _ = w.camera.pose(w.config.camera)
    assert math.degrees(pointing_error_rad(T, point)) < 1.0
    assert w.snapshot()["camera"]["pointing_error_deg"] < 1.0


def test_the_aim_is_exact_for_every_lens_and_roll():
    rng = np.random.default_rng(3)
    for lens in (0, 30, 45):
        h = holder(World().config.camera.model_copy(update={"lens_angle_deg": float(lens)}))
        for _ in range(5):
            q = World().camera.scope_joints()
            q = type(q)(0.0, 0.0, rng.uniform(0.03, 0.08), rng.uniform(-3, 3))
            p = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(0.1, 0.13)])
            aimed = aim_joints(h, q, p)
            assert pointing_error_rad(h.T_fulcrum_cam(aimed), p) < 1e-9
            assert (aimed.insertion_m, aimed.roll_rad) == (q.insertion_m, q.roll_rad)


def test_a_look_at_out_of_reach_moves_nothing():
    w = World()
    before = (w.config, list(w.camera.target))
    with pytest.raises(ConfigError, match="reachable cone") as err:
        w.handle(cmd.SetCamera({"mode": "look_at", "look_at_m": [0.3, 0.0, 0.1]}))
    assert err.value.field == "look_at_m"
    assert (w.config, w.camera.target) == before
    with pytest.raises(ConfigError, match="look_at_m"):  # the same through the live config
        w.handle(cmd.PatchConfig({"camera": {"mode": "look_at", "look_at_m": [0.0, 0.0, -0.3]}}))
    assert (w.config, w.camera.target) == before


def test_the_e_stop_holds_a_following_scope():
    w = World()
    w.handle(cmd.SetCamera({"mode": "follow"}))
    w.set_target(w.target_p + np.array([0.06, 0.0, 0.0]))
    _run(w, 400)
    w.handle(cmd.EStop("test"))
    _run(w, 5)
    held = list(w.camera.joints)
    _run(w, 1000)
    assert w.mode == "estop" and w.camera.joints == held and not w.camera.moving
    w.handle(cmd.Reset())
    _run(w, 1000)
    assert w.mode == "following" and w.camera.joints != held  # following again, as the instrument is


def test_the_pointing_experiment_reports_the_scope():
    fixed = run_experiment("pointing", "kff", 50.0)
    follow = run_experiment("pointing", "kff", 50.0, config_patch={"camera": {"mode": "follow"}})
    for out in (fixed, follow):
        assert 0.0 <= out["tool_in_view_fraction"] <= 1.0
        assert out["camera_pointing_error_deg"] <= out["camera_pointing_error_max_deg"]
    assert (fixed["camera_mode"], follow["camera_mode"]) == ("fixed", "follow")
    assert follow["camera_pointing_error_deg"] < fixed["camera_pointing_error_deg"]
    late = run_experiment(
        "pointing", "kff", 50.0, config_patch={"camera": {"mode": "follow", "video_latency_ms": 400}}
    )
    assert late["camera_pointing_error_deg"] > follow["camera_pointing_error_deg"]


def test_a_ray_onto_the_tissue_points_the_scope_at_where_it_meets_it():
    w = World()
    cam = w.handle(cmd.LookAtRay((0.01, 0.0, 0.0), (0.1, 0.05, 1.0)))
    point = np.array(cam["look_at_m"])
    assert cam["mode"] == "look_at"
    assert abs(tissue_mod.gap_m(w.surface, point)) < 1e-4  # on the surface
    assert np.allclose(np.cross(point - [0.01, 0.0, 0.0], [0.1, 0.05, 1.0]), 0.0, atol=1e-9)  # on the ray
    _run(w, 3000)
    assert w.snapshot()["camera"]["pointing_error_deg"] < 1.0
    before = w.config
    for origin, direction in (
        ((0, 0, 0), (1.0, 0, 0)),
        ((0, 0, 0), (0, 0, 0)),
        ((0, math.nan, 0), (0, 0, 1)),
    ):
        with pytest.raises(ValueError, match="ray"):
            w.handle(cmd.LookAtRay(origin, direction))
    assert w.config is before


def test_follow_waits_inside_its_dead_zone_and_recentres_to_two_degrees_beyond_it():
    """Hysteresis: still while the tip is within the dead zone; once beyond it, re-centring until the tip is
    within 2 degrees of the axis (FOLLOW_SETTLED_RAD), then still again."""
    from console.kinematics.scope import LIVE_SCOPE_HOME
    from console.sim.camera_control import FOLLOW_SETTLED_RAD, follow_target

    h = holder(World().config.camera)
    q = LIVE_SCOPE_HOME
    T = h.T_fulcrum_cam(q)
    dead = math.radians(12.0)

    def tip_at(angle_rad: float) -> np.ndarray:  # 70 mm down a ray this far off the optical axis
        return T[:3, 3] + 0.07 * (T[:3, :3] @ np.array([math.sin(angle_rad), 0.0, math.cos(angle_rad)]))

    assert follow_target(h, q, tip_at(math.radians(8.0)), dead, False) == (None, False)  # inside: still
    target, recentring = follow_target(h, q, tip_at(math.radians(14.0)), dead, False)
    assert recentring and target is not None
    assert pointing_error_rad(h.T_fulcrum_cam(target), tip_at(math.radians(14.0))) < math.radians(0.5)
    # Re-centring goes on inside the zone until the settled band, then stops.
    assert follow_target(h, q, tip_at(math.radians(5.0)), dead, True)[1] is True
    assert follow_target(h, q, tip_at(0.5 * FOLLOW_SETTLED_RAD), dead, True) == (None, False)
