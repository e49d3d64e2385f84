"""The camera arm in the world: bounded joint speed, stops at the target, held by the e-stop, limits
refused, in the snapshot, and the instrument's numbers untouched by it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.kinematics.scope import LIVE_SCOPE_HOME
from console.sim import commands as cmd
from console.sim.camera_arm import JOINT_SPEED
from console.sim.liveconfig import ConfigError
from console.sim.samples import FIELDS
from console.sim.snapshot import check_snapshot
from console.sim.world import World


def _run(w: World, ticks: int) -> None:
    for _ in range(ticks):
        w.step()


def test_the_arm_moves_at_its_top_speed_and_stops_at_the_target():
    w = World()
    w.handle(cmd.SetCamera({"joints": {"pan_rad": 0.2, "insertion_m": 0.07}}))
    _run(w, 100)  # 0.1 s
    pan, _, ins, _ = w.camera.joints
    assert pan == pytest.approx(0.1 * JOINT_SPEED[0], rel=1e-9)
    assert ins == pytest.approx(LIVE_SCOPE_HOME.insertion_m + 0.1 * JOINT_SPEED[2], rel=1e-9)
    _run(w, round(0.2 / JOINT_SPEED[0] * 1000) + 5)
    assert w.camera.joints == [0.2, 0.0, 0.07, 0.0]
    assert not w.camera.moving
    _run(w, 50)
    assert w.camera.joints == [0.2, 0.0, 0.07, 0.0]  # no overshoot, no drift


def test_the_estop_holds_the_arm_and_refuses_a_target():
    w = World()
    w.handle(cmd.SetCamera({"joints": {"tilt_rad": -0.3}}))
    _run(w, 100)
    w.handle(cmd.EStop("test"))
    _run(w, 2)
    held = list(w.camera.joints)
    assert w.mode == "estop" and held[1] < 0.0
    _run(w, 500)
    assert w.camera.joints == held
    with pytest.raises(ValueError, match="e-stop"):
        w.handle(cmd.SetCamera({"joints": {"tilt_rad": 0.3}}))
    assert w.camera.target == held
    w.handle(cmd.SetCamera({"video_latency_ms": 50}))  # setting up the view is no motion
    assert w.config.camera.video_latency_ms == 50.0
    w.handle(cmd.Reset(home=False))
    _run(w, 200)
    assert w.camera.joints == held  # the dropped target does not resume after the reset


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"joints": {"pan_rad": 1.0}}, "joints.pan_rad"),
        ({"joints": {"insertion_m": 0.5}}, "joints.insertion_m"),
        ({"joints": {"roll_rad": math.nan}}, "joints.roll_rad"),
        ({"joints": {"elbow": 0.1}}, "joints.elbow"),
        ({"lens_angle_deg": 20}, "lens_angle_deg"),
        ({"fov_deg": 100}, "fov_deg"),
        ({"video_latency_ms": -1}, "video_latency_ms"),
        ({"mode": "look_at"}, "look_at_m"),  # a look-at needs its point
        ({"mode": "look_at", "look_at_m": [0.3, 0.0, 0.1]}, "look_at_m"),  # outside the reachable cone
        ({"mode": "look_at", "look_at_m": [0.0, 0.0, -0.2]}, "look_at_m"),  # outside the body, behind
        ({"look_at_m": [0.0, math.nan, 0.1]}, "look_at_m"),
        ({"look_at_m": [0.0, 0.1]}, "look_at_m"),
        ({"mapping_frame": "tool"}, "mapping_frame"),
        ({"follow_dead_zone_deg": 45}, "follow_dead_zone_deg"),
        ({"pedal": True}, "pedal"),  # the camera pedal drives the scope in the clutch mode only
        ({"pedal": 1}, "pedal"),
        ({"mode": "follow", "joints": {"pan_rad": 0.1}}, "joints"),  # follow drives the arm itself
        ({"mode": "orbit"}, "mode"),
        ({"zoom": 2}, "zoom"),
        # A good joint target with a bad lens angle: nothing of it is applied.
        ({"joints": {"pan_rad": 0.1}, "lens_angle_deg": 20}, "lens_angle_deg"),
    ],
)
def test_bad_camera_patches_are_refused_whole(patch, field):
    w = World()
    before = (w.config, list(w.camera.target))
    with pytest.raises(ConfigError) as err:
        w.handle(cmd.SetCamera(patch))
    assert err.value.field == field
    assert (w.config, w.camera.target) == before


def test_an_unknown_mode_says_which_modes_exist():
    with pytest.raises(ConfigError, match="the modes: fixed, clutch, follow, look_at"):
        World().handle(cmd.SetCamera({"mode": "orbit"}))


def test_the_snapshot_has_the_camera():
    w = World()
    w.handle(cmd.SetCamera({"lens_angle_deg": 30, "fov_deg": 80}))
    _run(w, 10)
    snap = w.snapshot()
    check_snapshot(snap)
    cam = snap["camera"]
    assert cam["mode"] == "fixed" and cam["lens_angle_deg"] == 30.0 and cam["fov_deg"] == 80.0
    assert cam["joints"] == LIVE_SCOPE_HOME.to_json()
    assert cam["tool_in_view"] is True
    assert len(cam["pose"]["position_m"]) == 3 and len(cam["pose"]["wxyz"]) == 4
    # The lens angle turns the camera about its x axis, at the same lens.
    w.handle(cmd.SetCamera({"lens_angle_deg": 0}))
    straight = w.snapshot()["camera"]["pose"]
    assert straight["position_m"] == cam["pose"]["position_m"] and straight["wxyz"] != cam["pose"]["wxyz"]
    w.handle(cmd.SetCamera({"lens_angle_deg": 30}))
    # Panned far aside with a narrow view, the tool leaves the picture.
    w.handle(cmd.SetCamera({"joints": {"pan_rad": -0.69}, "fov_deg": 68}))
    _run(w, 2000)
    assert w.snapshot()["camera"]["tool_in_view"] is False


def test_the_camera_moves_no_instrument_number():
    """Two worlds, one driving its camera all the while: every record column and the slave's state agree."""
    a, b = World(), World()
    b.handle(cmd.SetCamera({"joints": {"pan_rad": 0.3, "tilt_rad": -0.2, "roll_rad": 1.0}}))
    for k in range(600):
        target = a.master.position_m + np.array([0.0, 0.0, 0.02 * math.sin(k * 0.01)])
        for w in (a, b):
            w.set_target(target)
            w.step()
        if k == 300:
            b.handle(cmd.SetCamera({"joints": {"insertion_m": 0.1}, "lens_angle_deg": 45}))
    assert b.camera.moving or b.camera.joints != a.camera.joints
    n = a.samples.n
    instrument = [i for i, name in enumerate(FIELDS) if not name.startswith("camera_")]
    np.testing.assert_array_equal(a.samples.rows[:n, instrument], b.samples.rows[:n, instrument])
    np.testing.assert_array_equal(a.slave.T_measured, b.slave.T_measured)


def test_a_reset_with_home_brings_the_arm_home_too():
    w = World()
    w.handle(cmd.SetCamera({"joints": {"pan_rad": 0.2, "roll_rad": 0.5}}))
    _run(w, 300)
    assert w.camera.joints[0] > 0.0
    w.handle(cmd.Reset(home=True))
    _run(w, 5)
    home = [LIVE_SCOPE_HOME.pan_rad, LIVE_SCOPE_HOME.tilt_rad, LIVE_SCOPE_HOME.insertion_m,
            LIVE_SCOPE_HOME.roll_rad]  # fmt: skip
    assert w.camera.joints == pytest.approx(home, abs=1e-12) and not w.camera.moving


def test_the_lens_keeps_clear_of_the_tissue():
    """A joint target that would put the lens within 5 mm of the tissue is refused; the targets the
    console computes are drawn back along the shaft to 5 mm."""
    from dataclasses import replace

    from console.sim import camera_arm

    w = World()
    with pytest.raises(ConfigError, match="from the tissue") as err:
        w.handle(cmd.SetCamera({"joints": {"insertion_m": 0.14}}))  # 17 mm inside the default bump
    assert err.value.field == "joints.insertion_m"
    assert w.camera.target == w.camera.joints  # nothing moves
    w.handle(cmd.SetCamera({"joints": {"insertion_m": 0.1}}))  # 20 mm clear: taken
    deep = replace(LIVE_SCOPE_HOME, insertion_m=0.16)
    drawn = camera_arm.clear_of_tissue(deep, w.surface)
    assert drawn.pan_rad == deep.pan_rad and drawn.tilt_rad == deep.tilt_rad
    assert camera_arm.lens_gap_m(drawn, w.surface) == pytest.approx(camera_arm.LENS_CLEARANCE_M, abs=1e-6)
    assert camera_arm.clear_of_tissue(LIVE_SCOPE_HOME, w.surface) == LIVE_SCOPE_HOME  # clear: unchanged
