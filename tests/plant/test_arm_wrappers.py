"""The loop's wrappers of the plants (console.sim.master_arm, console.sim.slave_arm) against the pure
plant steps they stand for: same equations, parameters converted once, element-wise parts in floats."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from console.kinematics import master as master_kin
from console.plant import leadscrew, pid
from console.plant import master as master_plant
from console.plant.leadscrew import LeadScrewParams
from console.sim.master_arm import MasterArm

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
        np.testing.assert_array_equal(arm.twist_body(), twist)
        np.testing.assert_array_equal(arm.velocity_m_per_s(), arm.rotation @ twist[:3])
        arm.velocity_m_per_s()[:] = np.nan  # callers get copies
        assert np.all(np.isfinite(arm.velocity_m_per_s()))


def test_slave_arm_measurements_are_the_screw_and_hydraulic_states():
    from console.sim.slave_arm import SlaveArm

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
    """Default (tuple) parameters run the servos and screws on floats; array-valued ones the array steps."""
    from console.sim.slave_arm import SlaveArm, default_servo

    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    fast = SlaveArm(DT, T.copy())
    ref = SlaveArm(
        DT, T.copy(), servo=_as_arrays(default_servo()), screw_params=_as_arrays(LeadScrewParams())
    )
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
        fast.step()
        ref.step()
        for a, b in zip((*fast.screws, *fast.servo_state), (*ref.screws, *ref.servo_state), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        assert fast.actuators_measured == pytest.approx(ref.actuators_measured, abs=1e-12)
        np.testing.assert_allclose(fast.actuator_velocity(), ref.actuator_velocity(), rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.T_measured, ref.T_measured, rtol=0, atol=1e-12)


def test_slave_arm_seeded_with_its_last_stage_pose_measures_as_the_joint_state_seed(monkeypatch):
    """SlaveArm starts each forward solve from its last solved stage pose; re-deriving the start from the
    joint state (the public seed) must give the same measured pose to the solver's tolerance."""
    from console.kinematics import slave as slave_kin
    from console.sim.slave_arm import SlaveArm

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
