"""The loop's wrappers of the plants (console.devices.master_arm, console.devices.slave_arm) against the pure
plant steps they stand for: same equations, parameters converted once, element-wise parts in floats."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from console.devices.master_arm import HandParams, MasterArm
from console.kinematics import master as master_kin
from console.kinematics.se3 import exp_so3, log_so3
from console.plant import hydraulics, leadscrew, pid
from console.plant import master as master_plant
from console.plant.leadscrew import LeadScrewParams

DT = 1e-3


def test_gravity_torque_of_one_arm_equals_the_batched_form():
    g = master_plant.ArmGravity()
    rng = np.random.default_rng(20)
    q = rng.uniform(-0.5, 0.5, (200, 6))
    batch = master_plant.gravity_torque(g, q)
    for i in range(len(q)):
        np.testing.assert_allclose(master_plant.gravity_torque(g, q[i]), batch[i], rtol=0, atol=1e-15)


def test_master_arm_plant_step_equals_the_pure_master_step():
    """Random joints (some beyond the soft stops), velocities and torques (some saturating)."""
    arm = MasterArm()
    p = arm.params
    rng = np.random.default_rng(21)
    lo, hi = np.array(p.q_min_si), np.array(p.q_max_si)
    for _ in range(300):
        q = rng.uniform(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        qd = rng.normal(0, 0.5, 6)
        arm.state = master_plant.MasterState(q, qd)
        arm.T_base_handle, arm.J_b = master_kin.forward_kinematics_and_jacobian(q)
        J = arm.J_b.copy()
        tau_h, tau_m = rng.normal(0, 0.3, 6), rng.normal(0, 2.0, 6) * np.array(p.torque_limit_si)
        state, saturated = arm._plant_step(tau_h, tau_m, DT)
        added = J.T @ arm.hand_inertia @ J
        ref, out = master_plant.step(
            p, master_plant.MasterState(q, qd), master_plant.MasterInputs(tau_h, tau_m, added), DT
        )
        np.testing.assert_allclose(state.q_si, ref.q_si, rtol=0, atol=1e-12)
        np.testing.assert_allclose(state.qd_si, ref.qd_si, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(saturated, out.saturated)
        T, J_new = master_kin.forward_kinematics_and_jacobian(state.q_si)
        np.testing.assert_array_equal(arm.T_base_handle, T)
        np.testing.assert_array_equal(arm.J_b, J_new)


def test_master_arm_velocity_follows_every_new_state():
    """The twist and velocity are cached per state; a step or an assigned state must refresh them."""
    arm = MasterArm()
    rng = np.random.default_rng(23)
    for k in range(50):
        if k % 5 == 0:  # a device link assigns measured joints directly
            q = rng.uniform(-0.3, 0.3, 6)
            arm.state = master_plant.MasterState(q, rng.normal(0, 0.5, 6))
            arm.T_base_handle, arm.J_b = master_kin.forward_kinematics_and_jacobian(q)
        else:
            arm.step(arm.position_m + rng.normal(0, 0.01, 3), arm.rotation, rng.normal(0, 1, 3), 0.0, DT)
        twist = arm.J_b @ arm.state.qd_si
        np.testing.assert_allclose(arm.twist_body(), twist, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(arm.velocity_m_per_s(), arm.rotation @ twist[:3], rtol=1e-12, atol=1e-15)
        arm.velocity_m_per_s()[:] = np.nan  # callers get copies
        assert np.all(np.isfinite(arm.velocity_m_per_s()))


def _log_so3_array(R):
    """The array form of :func:`log_so3` the float one replaced."""
    cos = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    angle = math.acos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * w
    if angle > math.pi - 1e-6:
        k = int(np.argmax(np.diag(R)))
        axis = R[:, k] + np.eye(3)[k]
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * math.sin(angle)) * w


def _master_step_in_arrays(arm, target_p, target_R, f_dev, roll, dt):
    """One master step from the arm's published arrays, as the loop computed it on arrays: the hand's
    impedance and the device force through ``J_b^T``, then the pure plant step with ``J^T M_h J`` added."""
    q, qd = arm.state
    T, J, h = arm.T_base_handle, arm.J_b, arm.hand
    R = T[:3, :3]
    twist = J @ qd
    f_hand = h.stiffness_n_per_m * (target_p - T[:3, 3]) - h.damping_n_s_per_m * (R @ twist[:3])
    m_hand = (
        h.rot_stiffness_nm_per_rad * _log_so3_array(R.T @ target_R) - h.rot_damping_nm_s_per_rad * twist[3:]
    )
    tau_h = J.T @ np.concatenate([R.T @ f_hand, m_hand])
    tau_m = J.T @ np.concatenate([R.T @ f_dev, np.zeros(3)])
    tau_m[5] += roll
    inputs = master_plant.MasterInputs(tau_h, tau_m, J.T @ arm.hand_inertia @ J)
    state, out = master_plant.step(arm.params, master_plant.MasterState(q, qd), inputs, dt)
    return state, out.saturated, f_hand


def _random_rotation(rng, max_angle=math.pi):
    axis = rng.normal(size=3)
    return exp_so3(axis / np.linalg.norm(axis) * rng.uniform(0, max_angle))


def test_log_so3_equals_the_array_form():
    rng = np.random.default_rng(25)
    rotations = [np.eye(3), exp_so3([1e-8, 0, 0]), exp_so3([0, 0, math.pi]), exp_so3([0, math.pi - 1e-7, 0])]
    rotations += [np.diag([-1.0, -1.0, 1.0]), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])]
    rotations += [_random_rotation(rng) for _ in range(500)]
    for R in rotations:
        np.testing.assert_allclose(log_so3(R), _log_so3_array(R), rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="shape"):
        log_so3(np.eye(4))


def test_master_arm_step_equals_the_array_step_on_random_states():
    """Random joints (some beyond the soft stops), velocities, targets (orientation errors up to 3 rad) and
    device forces (some saturating the motors): the float step against the array one, one step each."""
    arm = MasterArm()
    p = arm.params
    rng = np.random.default_rng(26)
    lo, hi = np.array(p.q_min_si), np.array(p.q_max_si)
    saturations = 0
    for k in range(300):
        q = rng.uniform(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        arm.state = master_plant.MasterState(q, rng.normal(0, 0.5, 6))
        arm.T_base_handle, arm.J_b = master_kin.forward_kinematics_and_jacobian(q)
        if k % 3:  # a float state left by a step, not an assigned one
            arm.step(arm.position_m, arm.rotation, np.zeros(3), 0.0, DT)
        target_p = arm.position_m + rng.normal(0, 0.03, 3)
        # Within a few mrad of pi log_so3 turns the last-bit rounding of R^T R_target (numpy's product or
        # the floats') into a visible difference; the log itself is compared there on the same matrix.
        target_R = arm.rotation @ _random_rotation(rng, max_angle=3.0)
        f_dev, roll = rng.normal(0, 8.0, 3), rng.normal(0, 0.05)
        ref, saturated, f_hand = _master_step_in_arrays(arm, target_p, target_R, f_dev, roll, DT)
        arm.step(target_p, target_R, f_dev, roll, DT)
        np.testing.assert_allclose(arm.state.q_si, ref.q_si, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(arm.state.qd_si, ref.qd_si, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(arm.saturated, saturated)
        np.testing.assert_allclose(arm.hand_force_base_n, f_hand, rtol=1e-12, atol=1e-12)
        T, J = master_kin.forward_kinematics_and_jacobian(arm.state.q_si)
        np.testing.assert_array_equal(arm.T_base_handle, T)
        np.testing.assert_array_equal(arm.J_b, J)
        saturations += int(saturated.any())
    assert 30 < saturations < 270


def test_master_arm_trajectory_equals_the_array_trajectory():
    """A hand pulling the handle around and a feedback force for 1000 ticks: the two stay together."""
    arm, ref = MasterArm(), MasterArm()
    home_p, home_R = arm.position_m.copy(), arm.rotation.copy()
    for k in range(1000):
        t = k * DT
        target_p = home_p + 0.03 * np.array([math.sin(3 * t), math.cos(2 * t) - 1, -math.sin(t)])
        target_R = home_R @ exp_so3([0.4 * math.sin(2 * t), 0.2, -0.3 * t])
        f_dev = np.array([2.0 * math.sin(5 * t), -1.0, 4.0 * math.cos(t)])
        state, saturated, f_hand = _master_step_in_arrays(ref, target_p, target_R, f_dev, 0.01, DT)
        ref.state, ref.saturated, ref.hand_force_base_n = state, saturated, f_hand
        ref.T_base_handle, ref.J_b = master_kin.forward_kinematics_and_jacobian(state.q_si)
        arm.step(target_p, target_R, f_dev, 0.01, DT)
    np.testing.assert_allclose(arm.state.q_si, ref.state.q_si, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(arm.state.qd_si, ref.state.qd_si, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(arm.T_base_handle, ref.T_base_handle, rtol=0, atol=1e-12)
    assert np.linalg.norm(arm.position_m - home_p) > 0.005  # it moved


def test_master_arm_publishes_arrays_of_its_float_state():
    arm = MasterArm()
    arm.step(arm.position_m + 0.01, arm.rotation, np.ones(3), 0.0, DT)
    assert type(arm.state) is master_plant.MasterState
    for a in (*arm.state, arm.T_base_handle, arm.J_b, arm.hand_force_base_n, arm.saturated):
        assert isinstance(a, np.ndarray)
    assert arm.saturated.dtype == bool and arm.state.q_si.dtype == float
    assert arm.position_m.base is arm.T_base_handle or arm.position_m.base is arm.T_base_handle.base
    assert arm.state is arm.state and arm.T_base_handle is arm.T_base_handle  # built once per step


def test_master_arm_with_an_assigned_state_steps_from_it():
    """A device link may assign the joints alone: the step then uses them with the pose and Jacobian it
    had, as the array step did."""
    arm = MasterArm()
    arm.step(arm.position_m + 0.01, arm.rotation, np.zeros(3), 0.0, DT)
    arm.state = master_plant.MasterState(arm.state.q_si + 0.01, np.full(6, 0.1))
    target_p, f_dev = arm.position_m + 0.02, np.array([0.5, 0.0, -0.5])
    ref, _, _ = _master_step_in_arrays(arm, target_p, arm.rotation, f_dev, 0.0, DT)
    arm.step(target_p, arm.rotation, f_dev, 0.0, DT)
    np.testing.assert_allclose(arm.state.qd_si, ref.qd_si, rtol=1e-12, atol=1e-12)


def test_master_arm_without_a_positive_definite_inertia_falls_back_to_the_general_solver():
    params = master_plant.MasterParams(
        inertia_si=(4.3e-3, 4.3e-3, 0.15, 0.0, 0.0, 0.0), damping_si=(0.0,) * 6
    )
    arm = MasterArm(params, HandParams(inertia_kg_m2=0.0))
    with pytest.raises(np.linalg.LinAlgError):
        arm.step(arm.position_m, arm.rotation, np.zeros(3), 0.0, DT)
    assert np.all(arm.state.q_si == 0.0)


def test_master_arm_refuses_an_assigned_jacobian_that_is_not_the_masters():
    """The kernel's products leave out the master Jacobian's structural zeros: any other matrix is refused
    when assigned, and the arm keeps its own."""
    arm = MasterArm()
    J = arm.J_b.copy()
    with pytest.raises(ValueError, match="body Jacobian"):
        arm.J_b = np.ones((6, 6))
    np.testing.assert_array_equal(arm.J_b, J)
    with pytest.raises(ValueError, match="shape"):
        arm.J_b = np.zeros((5, 6))
    arm.step(arm.position_m, arm.rotation, np.zeros(3), 0.0, DT)


def test_master_arm_accepts_lists_and_numpy_scalars():
    arm, ref = MasterArm(), MasterArm()
    p, R = arm.position_m + 0.01, arm.rotation.copy()
    arm.step(p.tolist(), R.tolist(), [0.1, 0.2, 0.3], np.float64(0.01), np.float64(DT))
    ref.step(p, R, np.array([0.1, 0.2, 0.3]), 0.01, DT)
    np.testing.assert_array_equal(arm.state.qd_si, ref.state.qd_si)
    assert arm.state.qd_si.dtype == np.float64 and arm.state.qd_si.flags.c_contiguous


def test_slave_arm_measurements_are_the_screw_and_hydraulic_states():
    from console.devices.slave_arm import SlaveArm

    T = np.eye(4)
    T[:3, 3] = [0.01, -0.02, 0.1]
    arm = SlaveArm(DT, T)
    T[:3, 3] = [0.012, -0.018, 0.105]
    arm.solve(T, 0.004)
    arm.apply(np.array(arm.actuators_setpoint))
    for _ in range(30):
        arm.step()
    x, v, y = arm.screws.x_load_si, arm.screws.v_load_si, arm.hydro.position_si
    assert arm.actuators_measured == [float(a) for a in (*x, y[0], y[1])]
    assert all(type(a) is float for a in arm.actuators_measured)
    np.testing.assert_array_equal(arm.actuator_velocity(), [*v, *arm._hydro_rate])


def _as_arrays(params):
    fields = dataclasses.fields(params)
    return dataclasses.replace(params, **{f.name: np.asarray(getattr(params, f.name)) for f in fields})


def test_slave_arm_float_servos_equal_the_array_steps():
    """Default (tuple) parameters run the servos, screws and hydraulics on floats; array-valued ones the
    array steps."""
    from console.devices.slave_arm import SlaveArm, default_servo

    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    fast = SlaveArm(DT, T.copy())
    hydro = hydraulics.HydraulicParams()
    ref = SlaveArm(
        DT, T.copy(), servo=_as_arrays(default_servo()), screw_params=_as_arrays(LeadScrewParams()),
        hydraulic_params=dataclasses.replace(hydro, position_min_si=np.array(hydro.position_min_si)),
    )  # fmt: skip
    rng = np.random.default_rng(24)
    for k in range(400):
        if k % 50 == 0:
            T[:3, 3] = np.array([0.0, 0.0, 0.1]) + rng.uniform(-0.01, 0.01, 3)
            for arm in (fast, ref):
                arm.solve(T, 0.004)
                arm.apply(np.array(arm.actuators_setpoint))
        if k == 200:  # a device link may assign the states (emulator start-up)
            for arm in (fast, ref):
                arm.screws = leadscrew.init(arm.screw_params, arm.screws.x_load_si + 1e-5)
                arm.servo_state = pid.init(arm.screws.x_load_si)
                arm.hydro = hydraulics.init(arm.hydraulic_params, DT, arm.hydro.position_si + 1e-3)
        fast.step()
        ref.step()
        for a, b in zip((*fast.screws, *fast.servo_state), (*ref.screws, *ref.servo_state), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(fast.hydro.position_si, ref.hydro.position_si)
        np.testing.assert_array_equal(fast.hydro.in_flight.buffer, ref.hydro.in_flight.buffer)
        assert fast.hydro.in_flight.head == ref.hydro.in_flight.head
        assert fast.actuators_measured == pytest.approx(ref.actuators_measured, abs=1e-12)
        np.testing.assert_allclose(fast.actuator_velocity(), ref.actuator_velocity(), rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.T_measured, ref.T_measured, rtol=0, atol=1e-12)


_NO_DELAY_RATE_LIMITED = {"sections": (), "viscous_bladder_delay_s": 0.0, "rate_limit_si": (2.0, 2.0, 0.05)}


@pytest.mark.parametrize(
    "lines", [{}, _NO_DELAY_RATE_LIMITED], ids=["default-lines", "no-delay-rate-limited"]
)
def test_slave_arm_compiled_tick_equals_its_python_steps_to_the_bit(lines):
    """The compiled tick (console.devices.measure_kernel) against the same arm stepping in Python: the same
    servo, line and stage states, measured joints and pose, bit for bit; also past a lead screw's stroke,
    where the kernel leaves the decision to the Python checks (the last pose is kept). With the default
    lines, and with lines of no delay (an empty delay line) and a rate limit."""
    from console.devices.slave_arm import SlaveArm

    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    hp = dataclasses.replace(hydraulics.HydraulicParams(), **lines)
    fast, ref = SlaveArm(DT, T.copy(), hydraulic_params=hp), SlaveArm(DT, T.copy(), hydraulic_params=hp)
    ref._step_compiled = lambda target: False  # the array steps and the Python stage solve
    rng = np.random.default_rng(25)
    kept = 0
    for k in range(900):
        if k % 50 == 0 and k < 500:
            T[:3, 3] = np.array([0.0, 0.0, 0.1]) + rng.uniform(-0.02, 0.02, 3)
            opening = rng.uniform(0.0, 0.008)
            for arm in (fast, ref):
                arm.solve(T, opening)
                arm.apply(np.array(arm.actuators_setpoint))
        if k == 500:  # a lead screw driven past its stroke
            for arm in (fast, ref):
                arm.apply(np.array(arm.actuators_setpoint) + np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0]))
        before = fast.T_measured
        fast.step()
        ref.step()
        kept += fast.T_measured is before
        np.testing.assert_array_equal(fast._servo_array(), ref._servo_array())
        np.testing.assert_array_equal(fast.hydro.in_flight.buffer, ref.hydro.in_flight.buffer)
        np.testing.assert_array_equal(fast.hydro.position_si, ref.hydro.position_si)
        assert fast.hydro.in_flight.head == ref.hydro.in_flight.head
        assert fast.actuators_measured == ref.actuators_measured
        np.testing.assert_array_equal(fast.actuator_velocity(), ref.actuator_velocity())
        assert fast.joints == ref.joints and fast._stage == ref._stage
        assert fast._stage.exact == ref._stage.exact and fast._stage.shaft == ref._stage.shaft
        np.testing.assert_array_equal(fast.T_measured, ref.T_measured)
    assert kept > 50  # the stroke was left: poses kept by the Python checks


def test_slave_arm_seeded_with_its_last_stage_pose_measures_as_the_joint_state_seed(monkeypatch):
    """SlaveArm starts each forward solve from its last solved stage pose; re-deriving the start from the
    joint state (the public seed) must give the same measured pose to the solver's tolerance."""
    from console.devices.slave_arm import SlaveArm
    from console.kinematics import slave as slave_kin

    def run():
        T = np.eye(4)
        T[:3, 3] = [0.0, 0.0, 0.1]
        arm = SlaveArm(DT, T.copy())
        T[:3, 3] = [0.02, -0.01, 0.12]
        arm.solve(T, 0.004)
        arm.apply(np.array(arm.actuators_setpoint))
        poses = []
        for _ in range(600):
            arm.step()
            poses.append(arm.T_measured.copy())
        return np.array(poses)

    fast = run()
    monkeypatch.setattr(
        SlaveArm, "_stage_seed", lambda self: slave_kin.parallel_joints(self.joints, self.geometry)
    )
    np.testing.assert_allclose(fast, run(), rtol=0, atol=1e-12)
    assert np.ptp(fast[:, 2, 3]) > 0.01  # it moved


def test_slave_arm_with_array_valued_servo_parameters_takes_the_array_steps():
    from console.devices.slave_arm import SlaveArm

    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    arm = SlaveArm(DT, T)
    arm.screw_params = _as_arrays(LeadScrewParams())  # a sweep's arrays: no float form
    assert not arm._step_compiled(arm.target)
    arm.step()
    assert np.all(np.isfinite(arm.actuators_measured))


def test_slave_arm_measured_pose_is_the_forward_kinematics_of_its_joints():
    """The measured pose is built from the stage solve's ball rotation, not from its angles: the same pose
    to the last bits."""
    from console.devices.slave_arm import SlaveArm
    from console.kinematics import slave as slave_kin

    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    arm = SlaveArm(DT, T.copy())
    T[:3, 3] = [0.02, -0.01, 0.12]
    arm.solve(T, 0.004)
    arm.apply(np.array(arm.actuators_setpoint))
    for _ in range(300):
        arm.step()
        ref = slave_kin.forward_kinematics(arm.joints, arm.geometry)
        np.testing.assert_allclose(arm.T_measured, ref, rtol=0, atol=1e-12)
        assert arm.T_measured[3].tolist() == [0.0, 0.0, 0.0, 1.0]
