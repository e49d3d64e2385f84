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


def kff_system(k_env_n_per_m: float, delay_samples: int, x_m: float, x_s: float, dt_s: float = 1e-3):
    """The 1-DOF KFF loop pressing on the tissue (console.sim.onedof's plant and default gains, the wall at
    0), sampled, as ``(A, B, C, D, x0)`` for ``scipy.signal.dlsim``: the simulator's own sample linearized in
    contact (:func:`console.sim.sampled.closed_loop`; every piece is linear there, the wall at 0 leaves no
    offset), the delays as lines of messages. Input: the hand's intended position (the hand's drive is its
    spring times it); output: the contact force. ``x0``: at rest at ``x_m``, ``x_s``, the channels holding
    those as the simulator's channels start (each side's first message: its position, and the slave's its
    contact force)."""
    from console.sim import sampled
    from console.sim.onedof import OneDofPlant
    from console.teleop.messages import F_SENSE, X

    plant = OneDofPlant(k_env_n_per_m=float(k_env_n_per_m), x_wall_m=0.0)
    master, slave = sampled.side_models("kff", None, k_env_n_per_m, plant, dt_s)
    A, B = sampled.closed_loop(master, slave, delay_samples, delay_samples)
    at = sampled.state_slices(master, slave, delay_samples)
    s_x, s_v = (at["slave"].start + slave.names.index(name) for name in ("x", "v"))
    C = np.zeros((1, A.shape[0]))
    C[0, s_x], C[0, s_v] = k_env_n_per_m, plant.b_env_n_s_per_m
    x0 = np.zeros(A.shape[0])
    x0[at["master"].start + master.names.index("x")], x0[s_x] = x_m, x_s
    forward, backward = sampled.line_slots(master, slave)
    first = {"forward": {X: x_m}, "backward": {X: x_s, F_SENSE: k_env_n_per_m * x_s}}
    for line, slots in (("forward", forward), ("backward", backward)):
        held = x0[at[line]]
        for i, slot in enumerate(slots):
            held[i :: len(slots)] = first[line].get(slot, 0.0)
    return A, B * plant.k_hand_n_per_m, C, np.zeros((1, 1)), x0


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
        A, B, C, D, x0 = kff_system(k, d, 0.02, 0.001)
        signal.dlsim((A, B, C, D, 1e-3), u, x0=x0)
    baseline = BASELINE_CELLS / (time.perf_counter() - t0)
    return cells_in_process() / baseline
