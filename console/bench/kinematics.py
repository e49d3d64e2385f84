"""Benchmark rows for kinematics: the per-tick costs of the control loop and the batched sweep rate."""

from __future__ import annotations

import math

import numpy as np

from console.bench import best_of, row


def _master_q() -> np.ndarray:
    return np.array([0.2, -0.15, 0.02, 0.3, 0.4, 0.5])


def _slave_pose() -> np.ndarray:
    from console.kinematics import slave

    serial = slave.SerialJoints(0.1, -0.2, 0.15, 0.1, 0.5, 0.7)
    return slave.forward_kinematics(slave.SlaveJoints(serial, slave.SlaveActuators(*[0.0] * 6)))


@row("kinematics: master FK + body Jacobian", unit="us", op="<=", target=20.0, group="kinematics")
def master_fk_jacobian() -> float:
    from console.kinematics import master

    q = _master_q()

    def step():
        master.forward_kinematics(q)
        master.body_jacobian(q)

    return best_of(step, repeat=7, number=2000) * 1e6


@row("kinematics: master FK and Jacobian, one call", unit="us", op="<=", target=20.0, group="kinematics")
def master_fk_and_jacobian() -> float:
    from console.kinematics import master

    q = _master_q()
    return best_of(lambda: master.forward_kinematics_and_jacobian(q), repeat=7, number=2000) * 1e6


@row("kinematics: batched master FK", unit="poses/s", op=">=", target=1e6, group="kinematics")
def master_fk_batched() -> float:
    from console.kinematics import master

    n = 100_000
    lo, hi = np.array(master.JOINT_LIMITS).T
    q = np.random.default_rng(0).uniform(lo, hi, size=(n, 6))
    return n / best_of(lambda: master.forward_kinematics(q), repeat=5, number=1)


@row("kinematics: slave full IK", unit="us", op="<=", target=100.0, group="kinematics")
def slave_ik() -> float:
    from console.kinematics import slave

    T = _slave_pose()
    slave.inverse_kinematics(T)  # loads the geometry once, outside the timing
    return best_of(lambda: slave.inverse_kinematics(T), repeat=7, number=1000) * 1e6


@row("kinematics: slave parallel FK (seeded)", unit="us", op="<=", target=1000.0, group="kinematics")
def slave_parallel_fk() -> float:
    from console.kinematics import slave

    joints = slave.inverse_kinematics(_slave_pose())
    # Seeded from a nearby state, as the loop does with the last solution.
    seed = slave.inverse_kinematics(_slave_pose() @ _small_turn())
    fk = slave.parallel_forward_kinematics
    return best_of(lambda: fk(joints.actuators, seed=seed), repeat=5, number=50) * 1e6


def _small_turn() -> np.ndarray:
    c, s = math.cos(0.01), math.sin(0.01)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0.001], [0, 0, 0, 1.0]])
