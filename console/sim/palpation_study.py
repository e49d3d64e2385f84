"""The palpation study: the raster search for an inclusion (:mod:`console.sim.palpate`) over delay, by direct
teleoperation through three controllers and by one supervisory plan.

One cell is one headless run of :func:`console.sim.palpate.run_palpation` (one mode, one one-way delay in
both directions); the cells run in worker processes, the longest first. The direct raster is paced for the
delay (each press waits out the round trip), so its time grows with the delay; the plan crosses the link
once each way.

References: Cavusoglu 1997, section 5.3 (supervisory control under delay); Wellman and Howe, MICCAI 1999.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from console.sim import delay_study
from console.sim.delay_study import delay_axes, run_cells

#: One-way delays of the study (ms).
DELAYS_MS = (0.0, 50.0, 100.0, 200.0, 500.0)
#: The ways of doing the search: name -> (mode, controller), the delay study's four.
MODES = delay_study.MODES
#: The metrics of the table, in its column order.
METRICS = ("localization_error_mm", "completion_time_s", "peak_force_n", "presses")
#: Widest raster a side (the search's own bound).
MAX_GRID = 9


@dataclass(frozen=True)
class PalpationStudy:
    rows: list[dict]
    seconds: float
    workers: int
    scene: str
    grid_points: int

    def to_json(self) -> dict:
        cpu = float(sum(r["cpu_s"] for r in self.rows))
        return {"scene": self.scene, "grid_points": self.grid_points, "rows": self.rows,
                "seconds": self.seconds, "cpu_seconds": cpu, "workers": self.workers}  # fmt: skip


def run_cell(name: str, delay_ms: float, scene: str, grid_points: int, seed: int = 0) -> dict:
    """One cell: the search's metrics, whether it found an inclusion and how long the run took."""
    from console.sim.palpate import run_palpation

    mode, controller = MODES[name]
    cpu0 = time.process_time()
    r = run_palpation(scene, controller, delay_ms, seed, grid_points=grid_points, mode=mode)
    out = {"mode": name, "delay_ms": delay_ms, "found": r["inclusion_found"],
           "plan_state": r.get("plan_state"), "cpu_s": time.process_time() - cpu0}  # fmt: skip
    out.update({k: r[k] for k in METRICS})
    return out


def _cost(name: str, delay_ms: float, *_) -> float:
    """A guess of a cell's loop time per press (s), to start the longest first: the direct raster waits
    three round trips a press, the plan's presses are slow and the delay is paid once."""
    d = delay_ms * 1e-3
    return 4.7 if name == "supervisory" else 1.1 + 6.0 * d


def run_study(
    modes: Sequence[str] = tuple(MODES),
    delays_ms: Sequence[float] = DELAYS_MS,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    scene: str = "single-inclusion",
    grid_points: int = 5,
) -> PalpationStudy:
    """Every cell of ``modes`` x ``delays_ms`` on ``workers`` processes (1: in this one); rows in table
    order. Raises ValueError for bad arguments."""
    from console.plant.palpation import SCENES

    delay_study.check_cells(modes, delays_ms, workers, max_delay_ms=2000.0)
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; valid: {', '.join(SCENES)}")
    if not 2 <= grid_points <= MAX_GRID:
        raise ValueError(f"the raster takes 2 to {MAX_GRID} points a side, got {grid_points}")
    cells = sorted(((m, float(d), scene, grid_points) for m in modes for d in delays_ms),
                   key=lambda c: -_cost(*c))  # fmt: skip
    t0 = time.perf_counter()
    results = run_cells(run_cell, cells, workers, progress)
    rows = [results[(m, float(d), scene, grid_points)] for m in modes for d in delays_ms]
    return PalpationStudy(rows, time.perf_counter() - t0, workers, scene, grid_points)


def _num(v: float | None, spec: str) -> str:
    return "not found" if v is None else format(v, spec)


def table(rows: list[dict]) -> str:
    """The study as a Markdown table."""
    lines = ["| mode | delay ms | localization error mm | completion s | peak force N | presses |",
             "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        err = _num(r["localization_error_mm"], ".2f")
        lines.append(f"| {r['mode']} | {r['delay_ms']:g} | {err} | {r['completion_time_s']:.1f} | "
                     f"{r['peak_force_n']:.2f} | {r['presses']} |")  # fmt: skip
    return "\n".join(lines)


def plot_study(rows: list[dict], path: str, title: str = "palpation search") -> None:
    """Localization error and completion time against delay, one line per mode (PNG); a search that found
    nothing is left out of the error plot (a gap in its line)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_t) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name in dict.fromkeys(r["mode"] for r in rows):
        mine = [r for r in rows if r["mode"] == name]
        d = [r["delay_ms"] for r in mine]
        err = [math.nan if r["localization_error_mm"] is None else r["localization_error_mm"] for r in mine]
        ax_e.plot(d, err, "o-", label=name)
        ax_t.plot(d, [r["completion_time_s"] for r in mine], "o-", label=name)
    delay_axes((ax_e, ax_t), sorted({r["delay_ms"] for r in rows}))
    ax_e.set_ylabel("localization error (mm)")
    ax_e.set_ylim(bottom=0.0)
    ax_t.set_ylabel("completion time (s)")
    ax_e.legend()
    ax_e.set_title(f"{title}: error of the stiffest spot")
    ax_t.set_title("time until the last press (plan: until the master knows)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
