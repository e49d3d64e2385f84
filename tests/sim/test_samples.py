"""The 1 kHz record: every tick one row, nothing dropped, values equal to the world's state."""

import numpy as np

from console.kinematics import se3
from console.kinematics.se3 import quat_wxyz
from console.sim import commands as cmd
from console.sim.orientation import R_FULCRUM_MASTER
from console.sim.samples import FIELDS, MODE_CODES, WIDTH, SampleBuffer, columns
from console.sim.world import World


def test_every_tick_is_one_row_with_the_worlds_values():
    w = World()
    w.set_target(w.master.position_m + np.array([0.01, 0.0, -0.01]))
    rows = []
    for _ in range(7):
        for _ in range(13):
            w.step()
        rows.append(w.drain_samples()["rows"])
    rows = np.vstack(rows)
    assert rows.shape == (91, WIDTH) == (91, len(FIELDS))
    assert np.allclose(np.diff(columns(rows, "time_s")), 1e-3)
    assert np.allclose(columns(rows, "slave_setpoint_position_m")[-1], w.x_s)
    assert np.allclose(columns(rows, "environment_force_n")[-1], w.f_tissue)
    assert np.allclose(columns(rows, "target_position_m")[-1], w.target_p)
    last = rows[-1:]
    assert np.array_equal(columns(last, "master_joints_rad")[0], w.master.state.q_si)
    assert np.array_equal(columns(last, "slave_position_m")[0], w.slave.T_measured[:3, 3])
    assert np.array_equal(columns(last, "actuators")[0], w.slave.actuators_measured)
    assert np.array_equal(columns(last, "actuators_setpoint")[0], w.slave.target)
    feedback = -w.config.scale * (R_FULCRUM_MASTER.T @ w.f_m)
    assert np.allclose(columns(last, "feedback_force_n")[0], feedback, rtol=1e-12, atol=1e-15)
    assert np.array_equal(columns(last, "commanded_force_n")[0], w.f_s)
    assert np.array_equal(columns(last, "applied_force_n")[0], w.f_applied)
    assert columns(last, "passivity_energy_j")[0] == w.energy_j
    assert columns(last, "mode_code")[0] == MODE_CODES.index(w.mode)
    assert np.allclose(columns(last, "slave_wxyz")[0], quat_wxyz(w.slave.T_measured[:3, :3]))


def test_config_changes_and_events_come_with_the_chunk():
    w = World()
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 40}}))
    w.handle(cmd.EStop())
    w.step()
    chunk = w.drain_samples()
    assert chunk["config_changes"][0]["config"]["delay_ms"]["forward"] == 40
    assert any(e["kind"] == "estop" for e in chunk["events"])
    w.step()
    assert w.drain_samples()["events"] == [] or all(e["kind"] != "estop" for e in w.drain_samples() or [])


def test_buffer_grows_instead_of_dropping_rows():
    b = SampleBuffer(capacity=4)
    for i in range(10):
        b.row()[0] = i
    out = b.drain()
    assert out[:, 0].tolist() == list(range(10))
    assert b.drain() is None


def test_scalar_quaternion_equals_the_batched_one():
    rng = np.random.default_rng(1)
    for _ in range(500):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = se3.quaternion_wxyz_to_matrix(q)
        assert np.allclose(quat_wxyz(R), se3.matrix_to_quaternion_wxyz(R), atol=1e-12)
    for R in (np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])):
        assert np.allclose(quat_wxyz(R), se3.matrix_to_quaternion_wxyz(R), atol=1e-12)


def test_scalar_rotation_matrix_equals_the_batched_one():
    from console.kinematics.se3 import matrix_from_wxyz

    rng = np.random.default_rng(2)
    for _ in range(500):
        q = rng.normal(size=4)
        assert np.allclose(
            matrix_from_wxyz(q), se3.quaternion_wxyz_to_matrix(q / np.linalg.norm(q)), atol=1e-12
        )


def test_the_camera_arms_joints_are_recorded_every_tick_as_it_moves():
    from console.kinematics.scope import JOINT_NAMES

    w = World()
    w.handle(cmd.SetCamera({"joints": {"pan_rad": 0.2, "insertion_m": 0.09}}))
    recorded, joints = [], []
    for _ in range(50):
        w.step()
        joints.append(list(w.camera.joints))
        recorded.append(w.drain_samples()["rows"])
    rows = np.vstack(recorded)
    groups = [f"camera_{name}" for name in JOINT_NAMES]
    assert groups == ["camera_pan_rad", "camera_tilt_rad", "camera_insertion_m", "camera_roll_rad"]
    table = np.stack([columns(rows, g) for g in groups], axis=1)
    assert np.array_equal(table, np.array(joints))
    assert np.all(np.diff(table[:, 0]) > 0) and np.all(np.diff(table[:, 2]) > 0)  # moving toward the target
    assert table[-1].tolist() == list(w.snapshot()["camera"]["joints"].values())  # the snapshot's, too
