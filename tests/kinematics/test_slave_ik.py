"""Slave inverse kinematics: round trips over the workspace, wrist branches and singularity, typed errors."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from console.kinematics import slave
from console.kinematics.limits import WorkspaceError

GEOM = slave.default_slave_geometry()
LIM = GEOM.limits
NO_ACT = slave.SlaveActuators(*[0.0] * 6)


def serial_in_workspace(tilt, azimuth, roll, depth, pitch, wrist_roll, margin=0.999):
    """Serial joints from unit-interval draws, inside every limit (shaft tilt within the cone)."""
    phi = LIM.cone_half_angle_rad * math.sqrt(tilt) * margin
    R = Rotation.from_euler("ZYZ", [azimuth, phi, roll - azimuth])
    t1, t2, t3 = R.as_euler("ZYX")  # intrinsic: Rz(t1) Ry(t2) Rx(t3), the ball joint (3.1)
    d = LIM.insertion_min_m + (LIM.insertion_max_m - LIM.insertion_min_m) * (0.0005 + 0.999 * depth)
    t5 = LIM.wrist_pitch_min_rad + (LIM.wrist_pitch_max_rad - LIM.wrist_pitch_min_rad) * pitch
    t6 = LIM.wrist_roll_min_rad + (LIM.wrist_roll_max_rad - LIM.wrist_roll_min_rad) * wrist_roll
    return slave.SerialJoints(t1, t2, t3, d, t5 * margin, t6 * margin)


unit = st.floats(0.0, 1.0)
angle = st.floats(-math.pi, math.pi)
workspace = st.builds(serial_in_workspace, unit, angle, angle, unit, unit, unit)


def pose(serial):
    return slave.forward_kinematics(slave.SlaveJoints(serial, NO_ACT))


@settings(max_examples=150, deadline=None)
@given(workspace)
def test_ik_then_fk_returns_the_pose(serial):
    T = pose(serial)
    joints = slave.inverse_kinematics(T)
    np.testing.assert_allclose(slave.forward_kinematics(joints), T, atol=1e-12)
    assert joints.actuators.t_s5_rad == joints.serial.theta_s5_rad
    assert joints.actuators.t_s6_rad == joints.serial.theta_s6_rad


@settings(max_examples=100, deadline=None)
@given(workspace)
def test_ik_with_previous_recovers_the_joints(serial):
    prev = slave.SlaveJoints(serial, NO_ACT)
    joints = slave.inverse_kinematics(pose(serial), previous=prev)
    np.testing.assert_allclose(joints.serial[3:], serial[3:], atol=1e-9)
    np.testing.assert_allclose(pose(joints.serial), pose(serial), atol=1e-12)


@pytest.mark.parametrize("t5", [0.0, 1e-300, 1e-15, -1e-13, 1e-12, 1e-10, 1e-9, -1e-7, 1e-6, 1e-4])
@pytest.mark.parametrize("t6", [0.0, 0.4, -2.3])
def test_round_trip_near_the_wrist_singularity(t5, t6):
    serial = slave.SerialJoints(0.3, 0.2, -0.25, 0.1, t5, t6)
    T = pose(serial)
    for prev in (None, slave.SlaveJoints(serial._replace(theta_s6_rad=1.0), NO_ACT)):
        joints = slave.inverse_kinematics(T, previous=prev)
        assert all(math.isfinite(v) for v in (*joints.serial, *joints.actuators))
        np.testing.assert_allclose(slave.forward_kinematics(joints), T, atol=1e-9)


def test_singular_wrist_keeps_the_previous_roll():
    serial = slave.SerialJoints(0.3, 0.2, -0.25, 0.1, 0.0, 0.4)
    T = pose(serial)
    prev = slave.SlaveJoints(serial._replace(theta_s6_rad=-1.1), NO_ACT)
    assert slave.inverse_kinematics(T, previous=prev).serial.theta_s6_rad == -1.1
    assert slave.inverse_kinematics(T).serial.theta_s6_rad == 0.0
    joints = slave.inverse_kinematics(T, previous=prev)
    np.testing.assert_allclose(slave.forward_kinematics(joints), T, atol=1e-12)


def test_branch_without_previous_takes_the_smaller_wrist_roll():
    serial = slave.SerialJoints(0.1, 0.1, 0.1, 0.1, 0.5, 2.0)  # the other branch: t5 = -0.5, t6 = 2 - pi
    joints = slave.inverse_kinematics(pose(serial))
    assert joints.serial.theta_s5_rad == pytest.approx(-0.5, abs=1e-12)
    assert joints.serial.theta_s6_rad == pytest.approx(2.0 - math.pi, abs=1e-12)
    assert abs(joints.actuators.t_p6_rad) > 2.0  # the tool arm turned by pi instead


def test_branch_with_previous_stays_on_the_nearest_branch():
    serial = slave.SerialJoints(0.1, 0.1, 0.1, 0.1, 0.5, 2.0)
    joints = slave.inverse_kinematics(pose(serial), previous=slave.SlaveJoints(serial, NO_ACT))
    assert joints.serial.theta_s5_rad == pytest.approx(0.5, abs=1e-12)
    assert joints.serial.theta_s6_rad == pytest.approx(2.0, abs=1e-12)


def test_wrist_position_follows_3_6():
    # g^-1 (0,0,0,1) = (t4 s5 c6, -t4 s5 s6, -t4 c5) for the wrist frame (gripper offset peeled off).
    t4, t5, t6 = 0.12, 0.4, -0.7
    serial = slave.SerialJoints(0.2, -0.1, 0.3, t4, t5, t6)
    T = pose(serial)
    T_wrist = T.copy()
    T_wrist[:3, 3] -= GEOM.gripper_offset_m * T[:3, 2]
    beta = np.linalg.inv(T_wrist) @ np.array([0, 0, 0, 1.0])
    s5, c5 = math.sin(t5), math.cos(t5)
    expected = [t4 * s5 * math.cos(t6), -t4 * s5 * math.sin(t6), -t4 * c5]
    np.testing.assert_allclose(beta[:3], expected, atol=1e-15)


def _tilted(deg, depth=0.1, pitch=0.0):
    return pose(slave.SerialJoints(0.0, math.radians(deg), 0.0, depth, pitch, 0.0))


@pytest.mark.parametrize(
    ("T", "limit"),
    [
        (_tilted(33.0), "cone_half_angle_rad"),
        (_tilted(170.0), "cone_half_angle_rad"),
        (_tilted(0.0, depth=0.01), "insertion_m"),
        (_tilted(0.0, depth=0.25), "insertion_m"),
        (_tilted(10.0, pitch=1.0), "wrist_pitch_rad"),
        (np.eye(4), "cone_half_angle_rad"),  # the wrist would sit outside the patient
    ],
)
def test_pose_outside_the_workspace_raises_a_typed_error(T, limit):
    with pytest.raises(WorkspaceError) as err:
        slave.inverse_kinematics(T)
    e = err.value
    assert isinstance(e, ValueError) and e.limit == limit and not e.low <= e.value <= e.high
    assert limit in str(e)


@pytest.mark.parametrize("depth", [LIM.insertion_min_m, LIM.insertion_max_m])
@pytest.mark.parametrize("azimuth", np.linspace(-math.pi, math.pi, 7))
def test_poses_exactly_on_the_workspace_boundary_are_reachable(depth, azimuth):
    R = Rotation.from_euler("ZYZ", [azimuth, LIM.cone_half_angle_rad, -azimuth])
    serial = slave.SerialJoints(*R.as_euler("ZYX"), depth, LIM.wrist_pitch_max_rad, LIM.wrist_roll_min_rad)
    T = pose(serial)
    np.testing.assert_allclose(slave.forward_kinematics(slave.inverse_kinematics(T)), T, atol=1e-12)


@pytest.mark.parametrize("opening", [-0.001, 0.0085, 0.05])
def test_gripper_opening_outside_table_2_3_raises(opening):
    with pytest.raises(WorkspaceError) as err:
        slave.inverse_kinematics(_tilted(5.0), gripper_opening_m=opening)
    assert err.value.limit == "gripper_opening_m"


def test_lead_screw_stroke_is_enforced():
    tight = dataclasses.replace(GEOM, limits=dataclasses.replace(LIM, lead_screw_max_m=0.25))
    with pytest.raises(WorkspaceError) as err:
        slave.inverse_kinematics(_tilted(0.0, depth=0.17), geometry=tight)
    assert err.value.limit in ("t_p3_m", "l1_m", "l2_m") and err.value.high == 0.25


@pytest.mark.parametrize("where", [(0, 3), (1, 1), (2, 0), (3, 3)])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_nan_or_inf_pose_raises(where, bad):
    T = _tilted(5.0)
    T[where] = bad
    with pytest.raises(ValueError, match="finite"):
        slave.inverse_kinematics(T)


def test_nan_elsewhere_raises():
    with pytest.raises(ValueError, match="finite"):
        slave.inverse_kinematics(_tilted(5.0), gripper_opening_m=math.nan)
    bad = slave.SlaveJoints(slave.SerialJoints(0, 0, 0, 0.1, math.nan, 0), NO_ACT)
    for fn in (slave.forward_kinematics, slave.link_poses, slave.parallel_joints):
        with pytest.raises(ValueError, match="finite"):
            fn(bad)


@pytest.mark.parametrize("kind", ["scaled", "sheared", "mirrored", "last_row", "shape"])
def test_non_rigid_pose_raises(kind):
    T = _tilted(5.0)
    if kind == "scaled":
        T[:3, :3] *= 1.01
    elif kind == "sheared":
        T[0, 1] += 0.01
    elif kind == "mirrored":
        T[:3, 0] *= -1
    elif kind == "last_row":
        T[3, 0] = 0.1
    else:
        T = T[:3]
    with pytest.raises(ValueError):
        slave.inverse_kinematics(T)


rotations = st.builds(lambda v: Rotation.from_rotvec(v).as_matrix(), st.lists(angle, min_size=3, max_size=3))
positions = st.lists(st.floats(-0.4, 0.4), min_size=3, max_size=3)


@settings(max_examples=150, deadline=None)
@given(rotations, positions, st.floats(0.0, 0.01))
def test_no_nan_leaves_inverse_kinematics(R, p, opening):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    try:
        joints = slave.inverse_kinematics(T, gripper_opening_m=opening)
    except WorkspaceError as e:
        assert math.isfinite(e.value)
        return
    assert all(math.isfinite(v) for v in (*joints.serial, *joints.actuators))
    np.testing.assert_allclose(slave.forward_kinematics(joints), T, atol=1e-12)


def _wrist_angles_reference(R, p_w, previous, lim):
    """The branch rule of ``wrist_angles`` as candidate lists and ``min`` with keys (its first form)."""
    from console.kinematics._slave_serial import WRIST_SINGULAR_M

    def _wrap(angle):  # into (-pi, pi]
        a = math.remainder(angle, math.tau)
        return math.pi if a == -math.pi else a

    from console.kinematics.limits import LIMIT_TOL as tol

    px, py, pz = p_w
    bx, by, bz = (-(R[j] * px + R[3 + j] * py + R[6 + j] * pz) for j in range(3))
    rho = math.sqrt(bx * bx + by * by)  # as wrist_floats computes it
    t5 = math.atan2(rho, -bz)
    if rho <= WRIST_SINGULAR_M:
        candidates = [(t5, previous[1] if previous is not None else 0.0)]
    else:
        t6 = math.atan2(-by, bx)
        candidates = [(t5, t6), (-t5, _wrap(t6 + math.pi))]

    def inside(c):
        return (lim.wrist_pitch_min_rad - tol <= c[0] <= lim.wrist_pitch_max_rad + tol
                and lim.wrist_roll_min_rad - tol <= c[1] <= lim.wrist_roll_max_rad + tol)  # fmt: skip

    ok = [c for c in candidates if inside(c)]
    if not ok:
        t5b, t6b = min(candidates, key=lambda c: abs(c[1]))
        if not lim.wrist_pitch_min_rad - tol <= t5b <= lim.wrist_pitch_max_rad + tol:
            return "wrist_pitch_rad", t5b
        return "wrist_roll_rad", t6b
    if len(ok) == 1:
        return ok[0]
    if previous is not None:
        return min(ok, key=lambda c: abs(c[0] - previous[0]) + abs(c[1] - previous[1]))
    return min(ok, key=lambda c: abs(c[1]))


def test_wrist_angles_written_out_picks_the_branches_of_the_candidate_rule():
    """Random wrist poses (both branches, one, none, the singularity, ties), with and without a previous
    solution, on the default limits and on wide ones that admit both branches."""
    from console.kinematics._slave_serial import wrist_angles

    rng = np.random.default_rng(11)
    default = slave.default_slave_geometry().limits
    wide = dataclasses.replace(default, wrist_pitch_min_rad=-3.2, wrist_pitch_max_rad=3.2,
                               wrist_roll_min_rad=-3.2, wrist_roll_max_rad=3.2)  # fmt: skip
    for k in range(3000):
        R = tuple(Rotation.random(random_state=rng).as_matrix().ravel().tolist())
        p_w = tuple(rng.normal(size=3).tolist())
        if k % 10 == 0:  # the fulcrum on the grasper axis: the singular wrist
            s = float(rng.uniform(0.05, 0.2))
            p_w = (-s * R[2], -s * R[5], -s * R[8])
        previous = None if k % 3 == 0 else tuple(rng.uniform(-2.5, 2.5, 2).tolist())
        if k % 7 == 0 and previous is not None:  # equidistant from both branches
            previous = (0.0, previous[1])
        lim = wide if k % 2 else default
        expected = _wrist_angles_reference(R, p_w, previous, lim)
        if isinstance(expected[0], str):
            with pytest.raises(WorkspaceError) as err:
                wrist_angles(R, p_w, previous, lim)
            assert (err.value.limit, err.value.value) == expected
        else:
            assert wrist_angles(R, p_w, previous, lim) == expected


def test_joint_states_built_in_the_loop_equal_the_constructed_ones():
    T = np.eye(4)
    T[:3, 3] = [0.01, -0.02, 0.1]
    j = slave.inverse_kinematics(T, gripper_opening_m=0.003)
    built = slave.SlaveJoints(slave.SerialJoints(*j.serial), slave.SlaveActuators(*j.actuators), 0.003)
    assert j == built and hash(j) == hash(built) and repr(j) == repr(built)
    assert type(j.serial) is slave.SerialJoints and type(j.actuators) is slave.SlaveActuators
    with pytest.raises(dataclasses.FrozenInstanceError):
        j.gripper_opening_m = 0.0
    np.testing.assert_array_equal(slave.forward_floats(j.serial, slave.default_slave_geometry()),
                                  slave.forward_kinematics(j))  # fmt: skip
    with pytest.raises(TypeError):
        slave.parallel_forward_kinematics(j.actuators[:5])


def test_limit_floats_name_their_columns_and_decide_as_the_named_checks():
    """SlaveLimits.floats (what the kernels check against) holds each limit in its named column as a float,
    and the shared in-range tests refuse exactly what the range checks refuse."""
    from console.kinematics import limits as L

    lim = dataclasses.replace(slave.default_slave_geometry().limits, lead_screw_max_m=0.35)
    f = lim.floats
    assert (f[L.LIM_SCREW_MAX], f[L.LIM_CONE], f[L.LIM_GRIPPER_MAX], f[L.LIM_TOL]) == (
        0.35, lim.cone_half_angle_rad, lim.gripper_opening_max_m, L.LIMIT_TOL,
    )  # fmt: skip
    assert (f[L.LIM_PITCH_MIN], f[L.LIM_WRIST_ROLL_MAX]) == (lim.wrist_pitch_min_rad, lim.wrist_roll_max_rad)
    assert type(f) is tuple and all(type(v) is float for v in f)  # immutable, one kernel signature
    tol = L.LIMIT_TOL
    for t3 in (0.35 + 0.5 * tol, 0.35 + 2 * tol, math.nan):
        ok = L.actuated_ok(t3, 0.2, 0.2, 0.0, f)
        assert ok == (t3 <= 0.35 + tol)
    assert not L.gripper_ok(math.nan, f) and L.gripper_ok(0.004, f)
    tilt = lim.cone_half_angle_rad + 2 * tol  # just outside the cone
    assert not L.shaft_ok(math.sin(tilt), 0.0, math.cos(tilt), 0.1, f)
    assert L.shaft_ok(math.sin(tilt - 4 * tol), 0.0, math.cos(tilt - 4 * tol), 0.1, f)
