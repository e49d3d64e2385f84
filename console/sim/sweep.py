"""Batched 1-DOF sweeps: every controller over a grid of delays and tissue stiffnesses, one numpy call each.

The task is the report's "approach and contact" in one dimension: the operator's hand pushes the master
toward a wall at ``x_wall`` and past it by ``push_m`` (at ``speed_m_s``), then holds. Once the hand holds
still (and the round trip of the delay has passed), the loop is left to itself, and whether it is stable is
a question of growth: the amplitude of the slave's velocity in successive windows of ``WINDOW_S`` is fit by
``A e^{lambda t}``, and ``growth_rate_per_s`` (lambda) is reported. A configuration counts as *stable* when
its motion dies out (``lambda < -MIN_DECAY_PER_S``, or already below ``SETTLED_M_S``), stays finite and the
slave never overshoots the wall by more than ``MAX_OVERSHOOT_M`` beyond the commanded push: a growing
oscillation (``lambda > 0``, however slowly) and a sustained one (a bouncing limit cycle, ``lambda ~ 0``)
are not. Too short a run to see two windows after the hold leaves the growth NaN and the flag false.

References: Cavusoglu 1997, section 5.2.2 (comparing controllers under delay); TELEOPERATION.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from console.config import LOOP_LATENCY_SAMPLES
from console.sim.onedof import OneDofPlant, simulate
from console.teleop import twoport, virtual_wall
from console.teleop.channel import MAX_DELAY_MS

#: Beyond the commanded push, a slave this much further into the wall is a divergence.
MAX_OVERSHOOT_M = 0.05
#: Windows over which the amplitude of the slave's motion is taken (s): a few contact periods.
WINDOW_S = 0.5
#: Motion below this speed has died out (m/s): rounding, not an oscillation.
SETTLED_M_S = 1e-7
#: A decay slower than this (1/s: the amplitude halving in ~14 s) is not told from a sustained oscillation.
MIN_DECAY_PER_S = 0.05
#: After the hold and the delay's round trip, this long is left to the transient of the push's end (s).
SETTLE_GAP_S = 0.25


@dataclass(frozen=True)
class SweepResult:
    controllers: tuple[str, ...]
    delays_ms: np.ndarray  # (D,) one-way, both directions
    stiffness_n_per_m: np.ndarray  # (K,)
    peak_force_n: np.ndarray  # (C, D, K)
    final_force_n: np.ndarray
    swing_n: np.ndarray
    position_rms_m: np.ndarray
    passivity_energy_j: np.ndarray
    stable: np.ndarray  # bool (C, D, K)
    growth_rate_per_s: np.ndarray  # (C, D, K) lambda of the motion's envelope after the hold; NaN: too short
    duration_s: float
    seconds: float
    #: (C, D, K) Colgate's condition, with the loop's latency, for the master rendering the felt stiffness
    passive_rendering: np.ndarray | None = None

    def rows(self) -> list[dict]:
        out = []
        for ci, c in enumerate(self.controllers):
            for di, d in enumerate(self.delays_ms):
                for ki, k in enumerate(self.stiffness_n_per_m):
                    out.append({
                        "controller": c, "delay_ms": float(d), "stiffness_n_per_m": float(k),
                        "peak_force_n": float(self.peak_force_n[ci, di, ki]),
                        "final_force_n": float(self.final_force_n[ci, di, ki]),
                        "swing_n": float(self.swing_n[ci, di, ki]),
                        "position_rms_m": float(self.position_rms_m[ci, di, ki]),
                        "passivity_energy_j": float(self.passivity_energy_j[ci, di, ki]),
                        "stable": bool(self.stable[ci, di, ki]),
                        "growth_rate_per_s": _finite_or_none(self.growth_rate_per_s[ci, di, ki]),
                        "passive_rendering": None if self.passive_rendering is None
                        else bool(self.passive_rendering[ci, di, ki]),
                    })  # fmt: skip
        return out


def run_sweep(
    controllers: list[str],
    delays_ms: list[float],
    stiffness_n_per_m: list[float],
    *,
    duration_s: float = 4.0,
    dt_s: float = 1e-3,
    x_wall_m: float = 0.05,
    push_m: float = 0.02,
    speed_m_s: float = 0.05,
    gains: dict[str, dict] | None = None,
    progress=None,
) -> SweepResult:
    """Simulate every (controller, delay, stiffness); each controller's grid is one batched run."""
    import time

    delays = np.asarray(delays_ms, dtype=float)
    ks = np.asarray(stiffness_n_per_m, dtype=float)
    if delays.ndim != 1 or ks.ndim != 1 or not len(delays) or not len(ks):
        raise ValueError("delays and stiffnesses must be non-empty lists")
    if np.any(delays < 0) or np.any(delays > MAX_DELAY_MS) or not np.all(np.isfinite(delays)):
        raise ValueError(f"delay_ms must be within [0, {MAX_DELAY_MS}]")
    if np.any(ks <= 0) or not np.all(np.isfinite(ks)):
        raise ValueError("stiffness_n_per_m must be positive")
    if not 0.1 <= duration_s <= 120:
        raise ValueError("duration_s must be in [0.1, 120]")
    D, K = np.meshgrid(np.rint(delays * 1e-3 / dt_s).astype(int), ks, indexing="ij")
    shape = (len(controllers), len(delays), len(ks))
    out = {k: np.zeros(shape) for k in ("peak", "final", "swing", "rms", "energy")}
    stable = np.zeros(shape, dtype=bool)
    growth = np.full(shape, np.nan)
    task = ContactTask(duration_s, dt_s, x_wall_m, push_m, speed_m_s)
    t0 = time.perf_counter()
    for ci, name in enumerate(controllers):
        cells = simulate_cells(name, (gains or {}).get(name), D, K, task)
        for key in out:
            out[key][ci] = cells[key]
        stable[ci], growth[ci] = cells["stable"], cells["growth"]
        if progress is not None:
            progress((ci + 1) / len(controllers))
    return SweepResult(
        tuple(controllers), delays, ks, out["peak"], out["final"], out["swing"], out["rms"], out["energy"],
        stable, growth, duration_s, time.perf_counter() - t0,
        passive_rendering=passive_rendering(
            controllers, ks, gains, OneDofPlant().b_master_n_s_per_m, dt_s, 2 * D[:, 0] + LOOP_LATENCY_SAMPLES
        ),
    )  # fmt: skip


@dataclass(frozen=True)
class ContactTask:
    """The approach-and-contact task: the hand pushes ``push_m`` past the wall at ``x_wall_m`` at
    ``speed_m_s`` and holds, for ``duration_s`` at the sample time ``dt_s``."""

    duration_s: float = 4.0
    dt_s: float = 1e-3
    x_wall_m: float = 0.05
    push_m: float = 0.02
    speed_m_s: float = 0.05


def simulate_cells(
    name: str,
    gains: dict | None,
    delay_samples: np.ndarray,
    stiffness_n_per_m: np.ndarray,
    task: ContactTask = ContactTask(),
) -> dict[str, np.ndarray]:
    """The approach-and-contact ``task`` for one controller over a batch of cells, one batched run: one-way
    delays (samples, both directions), tissue stiffnesses and the gains (scalars or arrays) broadcast to the
    batch. Returns the batch's ``peak``, ``final`` and ``swing`` contact force (N), ``rms`` position error
    (m), ``energy`` (J), ``growth`` (1/s) and ``stable`` (see the module docstring). A cell's numbers depend
    on that cell alone, whatever else is in the batch."""
    D = np.asarray(delay_samples)
    K = np.asarray(stiffness_n_per_m, dtype=float)
    batch = np.broadcast_shapes(D.shape, K.shape, *(np.shape(v) for v in (gains or {}).values()))
    D, K = np.broadcast_to(D, batch), np.broadcast_to(K, batch)
    axis_gains = {
        g: np.asarray(v, dtype=float)[..., None] if np.ndim(v) else v for g, v in (gains or {}).items()
    }
    dt_s, x_wall_m, push_m, speed_m_s = task.dt_s, task.x_wall_m, task.push_m, task.speed_m_s
    n = round(task.duration_s / dt_s)
    t = np.arange(n) * dt_s
    x_d = np.minimum(speed_m_s * t, x_wall_m + push_m)
    plant = OneDofPlant(k_env_n_per_m=K[..., None], x_wall_m=x_wall_m)
    t_hold = (x_wall_m + push_m) / speed_m_s
    # Each delay's own start of the free motion: the hand holds, and the round trip has passed.
    t_from = t_hold + 2.0 * D * dt_s + SETTLE_GAP_S
    r = simulate(name, axis_gains, plant, n_steps=n, dt_s=dt_s,
                 x_d=x_d.reshape(n, *(1,) * (len(batch) + 1)), delay_fwd=D, delay_bwd=D)  # fmt: skip
    f = r.f_e[..., 0]
    tail = f[-n // 4 :]
    over = np.nanmax(r.x_s[..., 0], axis=0) > x_wall_m + push_m + MAX_OVERSHOOT_M
    finite = np.all(np.isfinite(f), axis=0)
    rate, settled = growth_rate(r.v_s[..., 0], dt_s * (len(t) // len(r.v_s)), t_from)
    return {
        "peak": np.nanmax(np.abs(f), axis=0),
        "final": tail.mean(axis=0),
        "swing": tail.max(axis=0) - tail.min(axis=0),
        "rms": np.sqrt(np.mean((r.x_m - r.x_s)[..., 0] ** 2, axis=0)),
        "energy": r.energy_j[-1][..., 0],
        "growth": rate,
        "stable": finite & ~over & (settled | (rate < -MIN_DECAY_PER_S)),
    }


def passive_rendering(controllers, stiffness_n_per_m, gains, b_master_n_s_per_m, dt_s, latency_samples):
    """``(C, D, K)``: whether the master (damping ``b``) renders each law's felt stiffness on each tissue
    passively at the sample time with each latency ``d`` (samples from a master position to its force, per
    delay): Colgate with latency, ``b > K_felt T (1/2 + d)`` (:func:`console.teleop.virtual_wall.
    colgate_kmax`, :func:`console.teleop.twoport.felt_stiffness_n_per_m`). Where it does not, what the
    sweep sees is the sampled wall as much as the law."""
    felt = np.array([
        [twoport.felt_stiffness_n_per_m(c, (gains or {}).get(c), float(k)) for k in stiffness_n_per_m]
        for c in controllers
    ])  # fmt: skip
    k_max = virtual_wall.colgate_kmax(b_master_n_s_per_m, 0.0, dt_s, np.asarray(latency_samples))
    return felt[:, None, :] < np.asarray(k_max)[None, :, None]


def growth_rate(v: np.ndarray, dt_s: float, t_from_s) -> tuple[np.ndarray, np.ndarray]:
    """``(lambda, settled)`` of records ``v`` ``(n_samples, *batch)`` sampled every ``dt_s`` from 0: the
    least-squares slope (1/s) of the log of the peak ``|v|`` in successive windows of :data:`WINDOW_S` from
    ``t_from_s`` (per element, broadcasting over the batch) on, and whether that motion is below
    :data:`SETTLED_M_S` in the last window. NaN where fewer than two windows fit; a settled element's windows
    below the floor are left out of the fit (their log is rounding)."""
    n = v.shape[0]
    w = max(round(WINDOW_S / dt_s), 1)
    start = np.broadcast_to(np.ceil(np.asarray(t_from_s) / dt_s).astype(int), v.shape[1:])
    n_win = (n - start) // w
    max_win = int(n_win.max()) if n_win.size else 0
    amp = np.full((max(max_win, 1), *v.shape[1:]), np.nan)
    speed = np.abs(v)
    for i in range(max_win):
        lo = start + i * w
        ok = i < n_win
        idx = np.clip(lo[..., None] + np.arange(w), 0, n - 1)  # (*batch, w)
        window = np.take_along_axis(np.moveaxis(speed, 0, -1), idx, axis=-1)
        amp[i] = np.where(ok, window.max(axis=-1), np.nan)
    last = np.take_along_axis(amp, np.clip(n_win - 1, 0, None)[None], axis=0)[0]
    settled = (n_win >= 1) & (last < SETTLED_M_S)
    t_mid = (np.arange(amp.shape[0])[:, None] + 0.5) * w * dt_s
    t_mid = t_mid.reshape(-1, *([1] * (amp.ndim - 1)))
    use = np.isfinite(amp) & (amp >= SETTLED_M_S)
    y = np.log(np.where(use, amp, 1.0))
    k = use.sum(axis=0)
    tm = np.where(use, t_mid, 0.0)
    mean_t = tm.sum(axis=0) / np.maximum(k, 1)
    mean_y = np.where(use, y, 0.0).sum(axis=0) / np.maximum(k, 1)
    dt_c = np.where(use, t_mid - mean_t, 0.0)
    slope = (dt_c * np.where(use, y - mean_y, 0.0)).sum(axis=0) / np.maximum((dt_c**2).sum(axis=0), 1e-300)
    rate = np.where(k >= 2, slope, np.nan)
    return np.where(settled & ~(k >= 2), -np.inf, rate), settled


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def plot_sweep(result: SweepResult, path: str) -> None:
    """Peak contact force against delay, one panel per controller, one line per stiffness (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(result.controllers)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n + 1, 3.4), sharey=True, squeeze=False)
    for ci, (ax, name) in enumerate(zip(axes[0], result.controllers, strict=True)):
        for ki, k in enumerate(result.stiffness_n_per_m):
            peak = result.peak_force_n[ci, :, ki]
            line = ax.plot(result.delays_ms, peak, marker="o", label=f"k = {k:g} N/m")[0]
            bad = ~result.stable[ci, :, ki]
            ax.plot(result.delays_ms[bad], peak[bad], "x", color=line.get_color(), markersize=10)
        ax.set_title(name)
        ax.set_xlabel("one-way delay (ms)")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("peak contact force (N)\n(x: not stable: growing or sustained)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
