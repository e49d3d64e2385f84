"""Benchmark rows for stability maps: cells per second in this process and on a local Dask cluster, the
parallel efficiency and per-task overhead on this machine's cores, and a peer baseline: the same linear
loop simulated cell by cell with ``scipy.signal.dlsim``, as a user would write it."""

from __future__ import annotations

import functools
import os
import time

import numpy as np

from console.bench import row

#: The benchmark's map: four controllers x 21 delays x 48 stiffnesses, 4 s cells, chunks of ~250 cells.
CONTROLLERS = ("kff", "pd", "peff", "kff_rsc")
DELAYS_MS = tuple(float(d) for d in range(0, 101, 5))
STIFFNESS = tuple(float(k) for k in np.geomspace(100.0, 1e4, 48))
CHUNK = 256
#: Cells the baseline simulates one by one (its rate is steady after a few).
BASELINE_CELLS = 20


def _grid():
    from console.sim.maps import MapGrid

    return MapGrid(CONTROLLERS, DELAYS_MS, STIFFNESS, chunk_cells=CHUNK)


def _timed_chunk(spec, *chunk):
    """A chunk and the seconds its task computed (a cluster task: module level, so it pickles)."""
    from console.sim.maps import compute_chunk

    t0 = time.perf_counter()
    compute_chunk(spec, *chunk)
    return time.perf_counter() - t0


@functools.lru_cache(maxsize=1)
def _runs() -> dict[str, float]:
    """Both runs of the benchmark's map, measured once for the rows that read them."""
    from distributed import as_completed

    from console.sim.maps import chunks, compute_chunk, local_cluster

    grid = _grid()
    spec = grid.to_json()
    todo = chunks(grid)
    compute_chunk(spec, *todo[0].args)  # imported and warm: not timed
    t0 = time.perf_counter()
    for c in todo:
        compute_chunk(spec, *c.args)
    here_s = time.perf_counter() - t0
    workers = os.cpu_count() or 1
    with local_cluster(workers) as client:
        client.run(compute_chunk, spec, *todo[0].args)  # every worker warm
        t0 = time.perf_counter()
        futures = [client.submit(_timed_chunk, spec, *c.args, pure=False) for c in todo]
        task_s = sum(f.result() for f in as_completed(futures))
        cluster_s = time.perf_counter() - t0
    return {"cells": grid.n_cells, "here_s": here_s, "cluster_s": cluster_s, "task_s": task_s,
            "workers": workers}  # fmt: skip


@row("maps: cells/s in this process", unit="cells/s", op=">=", target=600.0, group="maps")
def cells_in_process() -> float:
    """4032 cells of 4 s at 1 kHz (kff, pd, peff, kff_rsc), the two-port analysis included, one chunk after
    the other."""
    r = _runs()
    return r["cells"] / r["here_s"]


@row("maps: cells/s on a local cluster", unit="cells/s", op=">=", target=1000.0, group="maps")
def cells_on_cluster() -> float:
    """The same map on a LocalCluster of one worker process per core (2 here)."""
    r = _runs()
    return r["cells"] / r["cluster_s"]


@row("maps: parallel efficiency", unit="fraction", op=">=", target=0.7, group="maps")
def parallel_efficiency() -> float:
    """Cluster rate over (workers x in-process rate): what the cores give, a perfect split is 1."""
    r = _runs()
    return (r["here_s"] / r["cluster_s"]) / r["workers"]


@row("maps: per-task overhead", unit="fraction", op="<=", target=0.05, group="maps")
def task_overhead() -> float:
    """The workers' time on the cluster not spent computing chunks (scheduling, moving the results, the idle
    end of the run when fewer chunks than workers remain), over the time spent computing them."""
    r = _runs()
    return (r["workers"] * r["cluster_s"] - r["task_s"]) / r["task_s"]


def kff_state_space(k_env_n_per_m: float, delay_samples: int, dt_s: float = 1e-3):
    """The 1-DOF KFF loop pressing on the tissue (console.sim.onedof's plant and sample order, default
    gains, the wall at 0), sampled, as ``(A, B, C, D)`` for ``scipy.signal.dlsim``: the devices by their exact
    zero-order-hold step, the delays as shift registers: the master's position and velocity reach the slave
    ``d`` samples later, the contact force reaches the master ``d + 1`` samples later (the master reads before
    the slave sends). Input: the hand's intended position; output: the contact force. State: ``x_m, v_m,
    x_s, v_s``, then ``d`` (x_m, v_m) pairs (newest first), then ``d + 1`` forces (newest first)."""
    from console.sim.onedof import OneDofPlant, zoh_coefficients
    from console.teleop.controllers import validate_gains

    p, g = OneDofPlant(), validate_gains("kff", None)
    kp, kd, kf, k = g["kp_n_per_m"], g["kd_n_s_per_m"], g["kf"], float(k_env_n_per_m)
    m_m, b_m = p.m_master_kg + p.m_hand_kg, p.b_master_n_s_per_m + p.b_hand_n_s_per_m
    cm = [float(c) for c in zoh_coefficients(m_m, b_m, p.k_hand_n_per_m, dt_s)]
    cs = [float(c) for c in zoh_coefficients(p.m_slave_kg, p.b_slave_n_s_per_m, k, dt_s)]
    d = int(delay_samples)
    f0 = 4 + 2 * d
    n = f0 + d + 1
    A, B = np.zeros((n, n)), np.zeros((n, 1))
    xm_d, vm_d = (4 + 2 * (d - 1), 5 + 2 * (d - 1)) if d else (0, 1)  # what the slave reads now
    fe_d = f0 + d  # what the master reads now
    # Master: u = k_h x_d - kf f_e(sent d + 1 samples ago)   (the hand's spring is in the master's dynamics)
    A[0, 0], A[0, 1], A[1, 0], A[1, 1] = cm[0], cm[1], cm[2], cm[3]
    A[0, fe_d] -= cm[4] * kf
    A[1, fe_d] -= cm[5] * kf
    B[0, 0], B[1, 0] = cm[4] * p.k_hand_n_per_m, cm[5] * p.k_hand_n_per_m
    # Slave: u = kp (x_m(t - T) - x_s) + kd (v_m(t - T) - v_s)   (the tissue is in the slave's dynamics)
    A[2, 2], A[2, 3] = cs[0] - cs[4] * kp, cs[1] - cs[4] * kd
    A[3, 2], A[3, 3] = cs[2] - cs[5] * kp, cs[3] - cs[5] * kd
    A[2, xm_d] += cs[4] * kp
    A[2, vm_d] += cs[4] * kd
    A[3, xm_d] += cs[5] * kp
    A[3, vm_d] += cs[5] * kd
    # Shift registers: the newest slot takes the present value, each older one the slot before it.
    if d:
        A[4, 0], A[5, 1] = 1.0, 1.0
    for i in range(1, d):
        A[4 + 2 * i, 4 + 2 * (i - 1)] = A[5 + 2 * i, 5 + 2 * (i - 1)] = 1.0
    A[f0, 2] = k
    for i in range(1, d + 1):
        A[f0 + i, f0 + i - 1] = 1.0
    C = np.zeros((1, n))
    C[0, 2] = k
    return A, B, C, np.zeros((1, 1))


def kff_initial_state(k_env_n_per_m: float, delay_samples: int, x_m: float, x_s: float) -> np.ndarray:
    """At rest at ``x_m``, ``x_s``, the channels holding those (as the simulator's channels start)."""
    d = int(delay_samples)
    x0 = np.zeros(4 + 3 * d + 1)
    x0[0], x0[2] = x_m, x_s
    x0[4 : 4 + 2 * d : 2] = x_m
    x0[4 + 2 * d :] = k_env_n_per_m * x_s
    return x0


@row("maps: speed over scipy.signal.dlsim per cell", unit="x", op=">=", target=1.0, group="maps")
def over_dlsim() -> float:
    """In-process cells/s over the cells/s of the linear KFF loop simulated cell by cell (4 s at 1 kHz)
    with ``scipy.signal.dlsim``, building each cell's state space too: the peer a user would write."""
    from scipy import signal

    n = 4000
    u = np.full((n, 1), 0.02)
    t0 = time.perf_counter()
    for i in range(BASELINE_CELLS):
        k, d = STIFFNESS[i % len(STIFFNESS)], int(DELAYS_MS[i % len(DELAYS_MS)])
        A, B, C, D = kff_state_space(k, d)
        signal.dlsim((A, B, C, D, 1e-3), u, x0=kff_initial_state(k, d, 0.02, 0.001))
    baseline = BASELINE_CELLS / (time.perf_counter() - t0)
    return cells_in_process() / baseline
