"""Benchmark rows for teleop: throughput of the batched 1-DOF master-slave simulation."""

from __future__ import annotations

import numpy as np

from console.bench import best_of, row

#: A sweep the size the report's comparisons need: 1000 configurations (tissue stiffness x delay).
N_CONFIGS = 1000
#: Samples per run (3 s at 1 kHz): long enough that the per-run set-up is a few percent of the total.
N_STEPS = 3000


def _sweep(controller: str, per_item_delay: bool):
    from console.sim.onedof import OneDofPlant, simulate

    k = np.geomspace(100.0, 1e4, N_CONFIGS)[:, None]
    delay = np.arange(N_CONFIGS) % 50 if per_item_delay else 20
    x_d = 0.03 * np.minimum(np.arange(N_STEPS) / 1000, 1.0)

    def run():
        simulate(
            controller,
            plant=OneDofPlant(k_env_n_per_m=k, x_wall_m=0.02),
            n_steps=N_STEPS,
            x_d=x_d,
            delay_fwd=delay,
            delay_bwd=delay,
            record_every=10,
        )

    return N_CONFIGS * N_STEPS / best_of(run, repeat=3, number=1)


@row("teleop: batched 1-DOF sim, kff", unit="sample-steps/s", op=">=", target=1e7, group="teleop")
def onedof_kff() -> float:
    """1000 configurations x 3 s at 1 kHz, one delay for the batch, every 10th sample recorded."""
    return _sweep("kff", per_item_delay=False)


@row("teleop: batched 1-DOF sim, wave", unit="sample-steps/s", op=">=", target=1e7, group="teleop")
def onedof_wave() -> float:
    """The wave law keeps two energy books per side (the reservoir): about 1.5x the work of kff."""
    return _sweep("wave", per_item_delay=False)


@row(
    "teleop: batched 1-DOF sim, kff, delay per item",
    unit="sample-steps/s",
    op=">=",
    target=5e6,
    group="teleop",
)
def onedof_kff_per_item_delay() -> float:
    """The same sweep with a different delay for each configuration (the channel gathers per item)."""
    return _sweep("kff", per_item_delay=True)
