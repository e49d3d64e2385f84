"""Benchmark rows for the loop: one full 6-DOF step, and headless speed against real time."""

from __future__ import annotations

import time

import numpy as np

from console.bench import row


def _world_in_motion():
    from console.sim.world import World

    w = World()
    home = w.master.position_m.copy()
    w.set_target(home + np.array([0.02, 0.01, -0.04]))  # moving and pressing on the tissue
    for _ in range(300):
        w.step()
    return w


@row("loop: full 6-DOF step, median", unit="us", op="<=", target=200.0, group="loop")
def full_step_median_us() -> float:
    """Master FK + Jacobian, mapping, both channels, controller, force bound, IK, monitor, servos,
    lead screws, hydraulics, parallel FK, contact: one tick of the simulated workstation."""
    w = _world_in_motion()
    times = np.empty(3000)
    for i in range(times.size):
        t0 = time.perf_counter()
        w.step()
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


@row("loop: headless speed vs real time", unit="x", op=">=", target=5.0, group="loop")
def headless_speedup() -> float:
    w = _world_in_motion()
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        w.step()
    return n * w.params.dt_s / (time.perf_counter() - t0)
