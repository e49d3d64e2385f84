"""Slave geometry file and link poses: the asset matches the design, the frames agree with the kinematics."""

import dataclasses
import json
import math

import numpy as np
import pytest

from console.kinematics import slave
from console.kinematics._slave_geometry import DEFAULT_GEOMETRY_PATH

GEOM = slave.default_slave_geometry()
NO_ACT = slave.SlaveActuators(*[0.0] * 6)


def state(opening=0.0, serial=(0.2, -0.15, 0.3, 0.11, 0.4, -0.9)):
    T = slave.forward_kinematics(slave.SlaveJoints(slave.SerialJoints(*serial), NO_ACT))
    return slave.inverse_kinematics(T, gripper_opening_m=opening), T


def test_shipped_geometry_file_equals_the_design():
    assert DEFAULT_GEOMETRY_PATH.is_file()
    assert slave.load_slave_geometry(DEFAULT_GEOMETRY_PATH) == slave.SlaveGeometry.design()
    assert GEOM == slave.SlaveGeometry.design()


def test_geometry_json_round_trip_keeps_every_constant():
    g = slave.SlaveGeometry.design(base_height_m=0.4, platform_radius_m=0.07, jaw_length_m=0.018)
    back = slave.SlaveGeometry.from_json(g.to_json())
    assert back == g and back.jaw_length_m == 0.018 and back.limits == g.limits
    keys = set(json.loads(g.to_json()))
    assert {"g_mf", "s1w_m", "s2w_m", "p_o1m_m", "p_o2m_m", "p_wy_m", "tool_arm_length_m", "limits"} <= keys


def test_geometry_respects_chapter_2_and_table_2_3():
    assert GEOM.tool_arm_length_m == 0.24 and GEOM.tool_diameter_m == 0.010
    assert 0.010 <= GEOM.jaw_length_m <= 0.020 and GEOM.gripper_offset_m <= 0.050
    lim = GEOM.limits
    assert lim.wrist_pitch_max_rad - lim.wrist_pitch_min_rad == pytest.approx(math.radians(90))
    assert lim.wrist_roll_max_rad - lim.wrist_roll_min_rad == pytest.approx(math.radians(270))
    assert lim.gripper_opening_max_m == 0.008


def test_invalid_geometry_is_refused():
    with pytest.raises(ValueError):
        slave.SlaveGeometry.from_json(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError):
        dataclasses.replace(GEOM, tool_arm_length_m=0.1)
    with pytest.raises(ValueError):
        dataclasses.replace(GEOM, p_wy_m=math.nan)
    with pytest.raises(ValueError):
        dataclasses.replace(GEOM, g_mf=((2, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1)))


def test_link_poses_cover_every_body_with_rigid_frames():
    poses = slave.link_poses(state()[0])
    assert tuple(poses) == slave.LINK_NAMES
    for T in poses.values():
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


def test_closed_jaw_tips_end_at_the_tool_tip():
    joints, T = state()
    poses = slave.link_poses(joints)
    tip = np.array([0, 0, GEOM.jaw_length_m, 1.0])
    for jaw in ("jaw_1", "jaw_2"):
        np.testing.assert_allclose(poses[jaw] @ tip, T[:, 3], atol=1e-15)
    np.testing.assert_allclose(
        poses["gripper"] @ np.array([0, 0, GEOM.gripper_offset_m, 1.0]), T[:, 3], atol=1e-15
    )
    np.testing.assert_allclose(poses["gripper"][:3, :3], T[:3, :3], atol=1e-15)


@pytest.mark.parametrize("opening", [0.002, 0.006, 0.008])
def test_jaw_tips_are_the_opening_apart_about_the_grasper_axis(opening):
    joints, T = state(opening)
    poses = slave.link_poses(joints)
    tips = [(poses[j] @ np.array([0, 0, GEOM.jaw_length_m, 1.0]))[:3] for j in ("jaw_1", "jaw_2")]
    assert np.linalg.norm(tips[0] - tips[1]) == pytest.approx(opening, abs=1e-15)
    mid = 0.5 * (tips[0] + tips[1]) - poses["jaw_1"][:3, 3]
    np.testing.assert_allclose(np.cross(mid, T[:3, 2]), 0.0, atol=1e-15)  # midpoint on the grasper axis


def test_tool_arm_lies_on_the_shaft_through_the_fulcrum():
    joints, _ = state()
    poses = slave.link_poses(joints)
    arm = poses["tool_arm"]
    d = joints.serial.theta_s4_m
    np.testing.assert_allclose(arm[:3, 3] + (GEOM.tool_arm_length_m - d) * arm[:3, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(poses["wrist"][:3, 3], d * arm[:3, 2], atol=1e-15)
    np.testing.assert_allclose(poses["platform"][:3, 2], arm[:3, 2], atol=1e-15)


def test_legs_run_from_their_base_joints_to_their_platform_joints():
    joints, _ = state()
    poses = slave.link_poses(joints)
    base, platform = poses["base"], poses["platform"]
    ends = {
        "p3": (np.zeros(3), np.zeros(3), joints.actuators.t_p3_m),
        "l1": (GEOM.p_o1m_m, GEOM.s1w_m, joints.actuators.l1_m),
        "l2": (GEOM.p_o2m_m, GEOM.s2w_m, joints.actuators.l2_m),
    }
    for name, (o_m, s_w, length) in ends.items():
        start, end = (base @ np.r_[o_m, 1.0])[:3], (platform @ np.r_[s_w, 1.0])[:3]
        np.testing.assert_allclose(poses[f"leg_{name}"][:3, 3], start, atol=1e-14)
        np.testing.assert_allclose(poses[f"leg_{name}_rod"][:3, 3], end, atol=1e-14)
        np.testing.assert_allclose(poses[f"leg_{name}_mid"][:3, 3], 0.5 * (start + end), atol=1e-14)
        assert np.linalg.norm(end - start) == pytest.approx(length, abs=1e-14)
        np.testing.assert_allclose(poses[f"leg_{name}"][:3, 2], (end - start) / length, atol=1e-14)


def test_zup_view_turns_the_fulcrum_z_upwards():
    T = np.array(slave.T_ZUP_FULCRUM)
    np.testing.assert_array_equal(T @ np.array([0, 0, 1.0, 0]), [0, 0, -1.0, 0])
    assert np.linalg.det(T[:3, :3]) == 1.0


def test_actuator_bounds_follow_the_limits():
    from console.kinematics.limits import SlaveLimits

    lim = SlaveLimits()
    lo, hi = lim.actuator_bounds()
    assert lo.tolist() == [lim.lead_screw_min_m] * 3 + [
        lim.tool_roll_min_rad, lim.wrist_pitch_min_rad, lim.wrist_roll_min_rad,
    ]  # fmt: skip
    assert hi.tolist() == [lim.lead_screw_max_m] * 3 + [
        lim.tool_roll_max_rad, lim.wrist_pitch_max_rad, lim.wrist_roll_max_rad,
    ]  # fmt: skip
