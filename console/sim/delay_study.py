"""The delay study: the ``press-points`` task by direct teleoperation and by supervisory control, over delay.

One cell is one headless run of :func:`console.sim.experiment.run_experiment` (one mode, one controller,
one one-way delay in both directions); the cells run in worker processes, the longest first. The table
answers the report's question of section 5.3: past which delay does sending a plan beat closing the loop
by hand?

References: Cavusoglu 1997, section 5.3; Ferrell 1965; Sheridan 1993.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import TypeVar

#: One-way delays of the study (ms).
DELAYS_MS = (0.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0)
#: The ways of doing the task: name -> (mode, controller).
MODES = {
    "direct kff": ("direct", "kff"),
    "direct kff_rsc": ("direct", "kff_rsc"),
    "direct wave": ("direct", "wave"),
    "supervisory": ("supervisory", None),
}
#: The metrics of the table, in its column order.
METRICS = ("completion_time_s", "peak_force_n", "time_over_bound_s", "path_error_mm")


@dataclass(frozen=True)
class StudyResult:
    rows: list[dict]
    seconds: float
    workers: int

    @property
    def cpu_seconds(self) -> float:
        """The processor time of the runs themselves (the wall time on an idle machine, times workers)."""
        return float(sum(r["cpu_s"] for r in self.rows))

    def to_json(self) -> dict:
        return {"rows": self.rows, "seconds": self.seconds, "cpu_seconds": self.cpu_seconds,
                "workers": self.workers}  # fmt: skip


def run_cell(name: str, delay_ms: float, seed: int = 0) -> dict:
    """One cell of the table: its metrics and whether the task was done within its cap."""
    from console.sim.experiment import run_experiment

    mode, controller = MODES[name]
    cpu0 = time.process_time()
    r = run_experiment("press-points", controller, delay_ms, {}, seed, mode=mode)
    out = {"mode": name, "delay_ms": delay_ms, "done": r["done"], "run_s": r["duration_s"],
           "cpu_s": time.process_time() - cpu0}  # fmt: skip
    out.update({k: r[k] for k in METRICS})
    return out


def _cost(name: str, delay_ms: float) -> float:
    """A guess of a cell's length, to start the longest first (direct runs pay many round trips)."""
    return (20.0 if name.startswith("direct") else 2.0) * delay_ms + (1.0 if "wave" in name else 0.0)


def run_study(
    modes: Sequence[str] = tuple(MODES),
    delays_ms: Sequence[float] = DELAYS_MS,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> StudyResult:
    """Every cell of ``modes`` x ``delays_ms`` on ``workers`` processes (1: in this one); rows in table
    order. ``progress(done, total)`` after each cell. Raises ValueError for bad arguments."""
    check_cells(modes, delays_ms, workers)
    cells = sorted(((m, float(d)) for m in modes for d in delays_ms), key=lambda c: -_cost(*c))
    t0 = time.perf_counter()
    results = run_cells(run_cell, cells, workers, progress)
    rows = [results[(m, float(d))] for m in modes for d in delays_ms]
    return StudyResult(rows, time.perf_counter() - t0, workers)


Cell = TypeVar("Cell", bound=tuple)


def run_cells(
    fn: Callable[..., dict],
    cells: Sequence[Cell],
    workers: int,
    progress: Callable[[int, int], None] | None = None,
) -> dict[Cell, dict]:
    """``fn(*cell)`` for every cell, on ``workers`` processes (1: in this one), in the cells' order of
    submission; ``progress(done, total)`` after each. ``fn`` must be importable (spawned workers)."""
    results: dict[Cell, dict] = {}
    if workers == 1:
        for c in cells:
            results[c] = fn(*c)
            if progress is not None:
                progress(len(results), len(cells))
        return results
    with ProcessPoolExecutor(min(workers, len(cells)), mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(fn, *c): c for c in cells}
        for f in as_completed(futures):
            results[futures[f]] = f.result()
            if progress is not None:
                progress(len(results), len(cells))
    return results


def check_cells(
    modes: Sequence[str], delays_ms: Sequence[float], workers: int, max_delay_ms: float = 5000.0
) -> None:
    """ValueError unless every mode is one of :data:`MODES`, every delay in [0, ``max_delay_ms``] ms and
    there is a worker at least (a study's cells, this one's or the palpation study's)."""
    for name in modes:
        if name not in MODES:
            raise ValueError(f"unknown mode {name!r}; valid: {', '.join(MODES)}")
    for d in delays_ms:
        if not (math.isfinite(d) and 0.0 <= d <= max_delay_ms):
            raise ValueError(f"delays must be in [0, {max_delay_ms:g}] ms, got {d:g}")
    if workers < 1:
        raise ValueError("workers must be at least 1")


def table(rows: list[dict]) -> str:
    """The study as a Markdown table (a completion time the task did not reach within its cap: ``>``)."""
    lines = ["| mode | delay ms | completion s | peak force N | above bound s | path error mm |",
             "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        done = f"{r['completion_time_s']:.1f}" if r["done"] else f"> {r['run_s']:.0f} (not done)"
        lines.append(f"| {r['mode']} | {r['delay_ms']:g} | {done} | {r['peak_force_n']:.2f} | "
                     f"{r['time_over_bound_s']:.3f} | {r['path_error_mm']:.2f} |")  # fmt: skip
    return "\n".join(lines)


def delay_axes(axes, delays: Sequence[float]) -> None:
    """The delay axis of a study's plots: symlog (linear below 50 ms), a tick at each delay run, a grid."""
    for ax in axes:
        ax.set_xscale("symlog", linthresh=50.0)
        ax.set_xticks(delays, [f"{d:g}" for d in delays])
        ax.minorticks_off()
        ax.set_xlabel("one-way delay (ms)")
        ax.grid(True, alpha=0.3)


def plot_study(rows: list[dict], path: str) -> None:
    """Completion time and peak force against delay, one line per mode (PNG); a cross marks a run that
    did not finish within its cap, at the cap."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_f) = plt.subplots(1, 2, figsize=(11, 4.2))
    names = list(dict.fromkeys(r["mode"] for r in rows))
    for name in names:
        mine = [r for r in rows if r["mode"] == name]
        d = [r["delay_ms"] for r in mine]
        t = [r["completion_time_s"] if r["done"] else math.nan for r in mine]
        (line,) = ax_t.plot(d, t, "o-", label=name)
        late = [(r["delay_ms"], r["run_s"]) for r in mine if not r["done"]]
        if late:
            ax_t.plot(*zip(*late, strict=True), "x", color=line.get_color(), markersize=9)
        ax_f.plot(d, [r["peak_force_n"] for r in mine], "o-", label=name)
    delay_axes((ax_t, ax_f), sorted({r["delay_ms"] for r in rows}))
    ax_t.set_ylabel("completion time (s); x: not done by the cap")
    ax_f.set_ylabel("peak contact force (N)")
    ax_t.legend()
    ax_t.set_title("press-points: three points, 2 N press, 0.5 s hold")
    ax_f.set_title("peak force (safety bound f_max_n = 5 N)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
