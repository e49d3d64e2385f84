"""Stability and transparency maps: the batched 1-DOF approach-and-contact task over a grid, in chunks, on
Dask, with the two-port analysis beside it.

A grid has named axes: ``controller``, ``delay_ms`` (one-way, both directions), ``stiffness_n_per_m`` and any
number of gains (``kp_n_per_m``, ``kf``, ...; a controller without that gain is simulated once and its
numbers repeated along the axis). It is cut into chunks of one controller and a block of stiffnesses (every
delay and gain), each one batched simulation (:func:`console.sim.sweep.simulate_cells`, the sweeps' own task
and metrics) worth a task (a few hundred milliseconds and more). A chunk's numbers depend on the chunk
alone, so a Dask run gives the numbers of an in-process run to the bit, in any order.

Per cell: ``stable``, ``growth_rate_per_s``, ``peak_force_n``, ``final_force_n``, ``position_rms_m`` (the
sweep's metrics, :mod:`console.sim.sweep`); ``transparency_error`` (the mean of ``|Z_t - Z_e| / |Z_e|`` over
:data:`BAND_HZ`, :func:`console.teleop.twoport.transparency_error` of the law's linear model with that delay;
NaN for a law without one); ``analytic_stable`` and ``analytic_stable_1khz``: the two-port boundary,
continuous and at the grid's sample time. Per controller, stiffness and gains: ``margin_ms``, the round-trip
delay at which the continuous loop first loses stability (:func:`console.teleop.twoport.loop_delay_margin_s`:
exact, hand on the master). A cell is analytically stable while its round trip ``2 d`` is below the margin;
at the sample time ``T`` the loop also waits one sample between a measurement and the far side's action and
holds both forces for a sample (half a sample each, on average), so the sampled round trip counted against
the margin is ``2 d + 2 T``: the equivalent-delay reading of the sampled loop, not its z-domain analysis
(which would also see how sampling changes the loop's gains). The cells where simulation and analysis
disagree are listed by :func:`disagreements`.

The dataset (:func:`run_map`) is an ``xarray.Dataset`` over those axes, kept in a Zarr store whose chunks are
the tasks' blocks, so each finished chunk is written as it arrives and nothing of it is lost when a run
stops; ``computed`` marks the written cells, and a run started again on the same store computes only the
chunks it lacks. Attributes carry the provenance: console version, the grid, the time, the chunking.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from console.sim.sweep import simulate_cells
from console.teleop.channel import MAX_DELAY_MS

#: Axes every map has, in the dataset's order; gain axes follow.
BASE_DIMS = ("controller", "delay_ms", "stiffness_n_per_m")
#: Per-cell variables and their fill before a chunk is written.
CELL_VARIABLES: dict[str, tuple[type, Any]] = {
    "stable": (np.int8, -1),
    "growth_rate_per_s": (np.float64, np.nan),
    "peak_force_n": (np.float64, np.nan),
    "final_force_n": (np.float64, np.nan),
    "position_rms_m": (np.float64, np.nan),
    "transparency_error": (np.float64, np.nan),
    "analytic_stable": (np.int8, -1),
    "analytic_stable_1khz": (np.int8, -1),
}
#: A grid of more cells than this needs ``force`` (CLI ``--force``).
MAX_CELLS = 500_000
#: A chunk holds about this many cells by default (one controller, a block of stiffnesses).
CHUNK_CELLS = 1024
#: Frequency band of the transparency metric (Hz): the band of deliberate hand motion.
BAND_HZ = (0.5, 10.0)
#: The two-port's frequency grid: wide and fine enough for the crossing method over the delays of a map.
_OMEGA = np.geomspace(0.01, 1e4, 20_000)
_BAND = np.geomspace(2 * math.pi * BAND_HZ[0], 2 * math.pi * BAND_HZ[1], 40)
#: The operator's hand as the simulated task has it (console.sim.onedof.OneDofPlant).
_HAND = (0.5, 8.0, 300.0)
#: A range is ``start:stop:step`` (inclusive), ``start:stop:logN`` (N points, log-spaced) or ``a,b,c``.
_RANGE = re.compile(r"^\s*([^:]+):([^:]+):(log)?([^:]+)\s*$")


class MapError(ValueError):
    """A grid or a store that cannot be used; the message says what and how to fix it."""


def parse_axis(text: str, name: str) -> tuple[float, ...]:
    """Values of an axis from ``start:stop:step`` (inclusive of ``stop`` within rounding), ``start:stop:logN``
    (N log-spaced points) or a comma-separated list; :class:`MapError` for an empty or reversed range."""
    m = _RANGE.match(text)
    try:
        if m is None:
            values = tuple(float(v) for v in text.split(",") if v.strip())
        else:
            start, stop, log, step = float(m[1]), float(m[2]), m[3], m[4]
            if stop < start:
                raise MapError(f"{name}: the range {text!r} is reversed (stop {stop:g} < start {start:g})")
            if log:
                count = int(step)
                if count < 1 or start <= 0:
                    raise MapError(f"{name}: {text!r} needs a positive start and at least one point")
                values = tuple(float(v) for v in np.geomspace(start, stop, count))
            else:
                size = float(step)
                if not size > 0:
                    raise MapError(f"{name}: the step of {text!r} must be positive")
                n = math.floor((stop - start) / size + 1e-9) + 1
                values = tuple(float(start + i * size) for i in range(n))
    except ValueError as exc:
        if isinstance(exc, MapError):
            raise
        raise MapError(
            f"{name}: {text!r} is not a range (start:stop:step, start:stop:logN or a,b,c)"
        ) from None
    if not values:
        raise MapError(f"{name}: {text!r} gives no values")
    return values


@dataclass(frozen=True)
class MapGrid:
    """The configurations of a map: controllers, one-way delays (ms), tissue stiffnesses (N/m) and gain axes
    (``(name, values)``), each cell a run of ``duration_s`` at the sample time ``dt_s``."""

    controllers: tuple[str, ...]
    delay_ms: tuple[float, ...]
    stiffness_n_per_m: tuple[float, ...]
    gains: tuple[tuple[str, tuple[float, ...]], ...] = ()
    duration_s: float = 4.0
    dt_s: float = 1e-3
    #: About this many cells per task (one controller, a block of stiffnesses): the store's chunking too.
    chunk_cells: int = CHUNK_CELLS
    force: bool = field(default=False, compare=False)

    def __post_init__(self) -> None:
        _check_controllers(self.controllers)
        _check_axis("delay_ms", self.delay_ms, 0.0, float(MAX_DELAY_MS))
        _check_axis("stiffness_n_per_m", self.stiffness_n_per_m, 1e-9, 1e7)
        _check_gains(self.controllers, self.gains)
        if not 0.5 <= self.duration_s <= 120.0:
            raise MapError("duration_s must be within [0.5, 120]")
        if not 1e-4 <= self.dt_s <= 1e-2:
            raise MapError("dt_s must be within [1e-4, 1e-2]")
        if not 1 <= self.chunk_cells <= 1_000_000:
            raise MapError("chunk_cells must be within [1, 1000000]")
        if self.n_cells > MAX_CELLS and not self.force:
            raise MapError(
                f"the grid has {self.n_cells:,} cells, more than {MAX_CELLS:,}: --force (REST: force) runs it"
            )

    @property
    def dims(self) -> tuple[str, ...]:
        return (*BASE_DIMS, *(g for g, _ in self.gains))

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self.controllers), len(self.delay_ms), len(self.stiffness_n_per_m),
                *(len(v) for _, v in self.gains))  # fmt: skip

    @property
    def n_cells(self) -> int:
        return math.prod(self.shape)

    def coords(self) -> dict[str, Any]:
        axes = {"controller": list(self.controllers), "delay_ms": list(self.delay_ms)}
        return {
            **axes,
            "stiffness_n_per_m": list(self.stiffness_n_per_m),
            **{g: list(v) for g, v in self.gains},
        }

    def to_json(self) -> dict[str, Any]:
        axes = {"controllers": list(self.controllers), "delay_ms": list(self.delay_ms)}
        gains = {g: list(v) for g, v in self.gains}
        run = {"duration_s": self.duration_s, "dt_s": self.dt_s, "chunk_cells": self.chunk_cells}
        return {**axes, "stiffness_n_per_m": list(self.stiffness_n_per_m), "gains": gains, **run}

    @classmethod
    def from_json(cls, d: dict[str, Any], *, force: bool = False) -> MapGrid:
        try:
            return cls(
                controllers=tuple(d["controllers"]), delay_ms=tuple(map(float, d["delay_ms"])),
                stiffness_n_per_m=tuple(map(float, d["stiffness_n_per_m"])),
                gains=tuple((str(g), tuple(map(float, v))) for g, v in dict(d.get("gains") or {}).items()),
                duration_s=float(d.get("duration_s", 4.0)), dt_s=float(d.get("dt_s", 1e-3)),
                chunk_cells=int(d.get("chunk_cells", CHUNK_CELLS)), force=force,
            )  # fmt: skip
        except (KeyError, TypeError) as exc:
            raise MapError(f"not a map grid: {exc}") from None

    def key(self) -> str:
        """A digest of what the numbers depend on: a store holds one grid's cells only."""
        return hashlib.sha1(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()[:16]


def _check_controllers(controllers: tuple[str, ...]) -> None:
    from console.teleop.controllers import CONTROLLERS

    if not controllers:
        raise MapError("controllers: name at least one")
    for name in controllers:
        if name not in CONTROLLERS:
            raise MapError(f"controllers: unknown {name!r}; valid: {', '.join(CONTROLLERS)}")
    if len(set(controllers)) != len(controllers):
        raise MapError("controllers: each at most once")


def _check_gains(controllers: tuple[str, ...], gains: tuple[tuple[str, tuple[float, ...]], ...]) -> None:
    """Every gain axis names a gain of some controller of the map, within that controller's range."""
    from console.teleop.controllers import CONTROLLERS, validate_gains

    names = [g for g, _ in gains]
    if len(set(names)) != len(names):
        raise MapError("gains: each gain at most once")
    for g, values in gains:
        owners = [c for c in controllers if g in {s.name for s in CONTROLLERS[c].gains_schema}]
        if not owners:
            known = sorted({s.name for c in controllers for s in CONTROLLERS[c].gains_schema})
            raise MapError(f"gains: no controller of the map has a gain {g!r}; theirs: {', '.join(known)}")
        _check_axis(g, values, -math.inf, math.inf)
        for c in owners:
            for v in values:
                try:
                    validate_gains(c, {g: v})
                except ValueError as exc:
                    raise MapError(f"gains: {exc}") from None


def _check_axis(name: str, values: Sequence[float], lo: float, hi: float) -> None:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1 or not a.size:
        raise MapError(f"{name}: give at least one value")
    if not np.all(np.isfinite(a)):
        raise MapError(f"{name}: values must be finite")
    if np.any(np.diff(a) <= 0):
        raise MapError(f"{name}: values must be strictly ascending")
    if a[0] < lo or a[-1] > hi:
        raise MapError(f"{name}: values must be within [{lo:g}, {hi:g}]")


@dataclass(frozen=True)
class Chunk:
    """One task: controller ``ci`` over the stiffnesses ``[k_lo, k_hi)`` and every other axis (so each
    stiffness and gain setting's analysis is done once, by one task)."""

    ci: int
    k_lo: int
    k_hi: int


def stiffness_block(grid: MapGrid) -> int:
    """Stiffnesses per chunk: about ``grid.chunk_cells`` cells, at least one."""
    per_k = len(grid.delay_ms) * math.prod(grid.shape[3:])
    return max(1, min(len(grid.stiffness_n_per_m), grid.chunk_cells // max(per_k, 1)))


def chunks(grid: MapGrid) -> list[Chunk]:
    block, n_k = stiffness_block(grid), len(grid.stiffness_n_per_m)
    return [
        Chunk(ci, lo, min(lo + block, n_k))
        for ci in range(len(grid.controllers))
        for lo in range(0, n_k, block)
    ]


def compute_chunk(grid_json: dict[str, Any], ci: int, k_lo: int, k_hi: int) -> dict[str, np.ndarray]:
    """The cells of one chunk: ``{variable: (D, k_hi - k_lo, *gain sizes)}``, plus ``margin_ms``
    ``(k_hi - k_lo, *gain sizes)``. A pure function of its arguments (a Dask task)."""
    from console.teleop.controllers import CONTROLLERS

    grid = MapGrid.from_json(grid_json, force=True)
    name = grid.controllers[ci]
    own = {s.name for s in CONTROLLERS[name].gains_schema}
    delays = np.asarray(grid.delay_ms)
    ks = np.asarray(grid.stiffness_n_per_m[k_lo:k_hi])
    # The controller's own gain axes vary; the others it lacks are one slot, repeated afterwards.
    axes = [np.asarray(v) if g in own else np.zeros(1) for g, v in grid.gains]
    mesh = np.meshgrid(np.rint(delays * 1e-3 / grid.dt_s).astype(int), ks, *axes, indexing="ij")
    gains = {g: m for (g, _), m in zip(grid.gains, mesh[2:], strict=True) if g in own}
    cells = simulate_cells(name, gains, mesh[0], mesh[1], duration_s=grid.duration_s, dt_s=grid.dt_s)
    out = {
        "stable": cells["stable"].astype(np.int8),
        "growth_rate_per_s": cells["growth"],
        "peak_force_n": cells["peak"],
        "final_force_n": cells["final"],
        "position_rms_m": cells["rms"],
    }
    margin, transparency = _analysis(name, gains, ks, mesh[0][0], delays)
    out["transparency_error"] = transparency
    round_trip_ms = 2.0 * (mesh[0] * grid.dt_s * 1e3)
    out["analytic_stable"] = np.where(np.isnan(margin), -1, round_trip_ms < margin).astype(np.int8)
    sampled = round_trip_ms + 2.0 * grid.dt_s * 1e3
    out["analytic_stable_1khz"] = np.where(np.isnan(margin), -1, sampled < margin).astype(np.int8)
    out["margin_ms"] = margin[0]
    full = (len(delays), len(ks), *(len(v) for _, v in grid.gains))
    return {k: np.ascontiguousarray(np.broadcast_to(v, full if k != "margin_ms" else full[1:]))
            for k, v in out.items()}  # fmt: skip


def _analysis(name: str, gains: dict, ks, delay0, delays_ms) -> tuple[np.ndarray, np.ndarray]:
    """``(margin_ms, transparency)``: the continuous round-trip margin per stiffness and gains (broadcast over
    the delays; NaN where the loop has no linear model or is unstable without delay), and the band's mean
    transparency error per cell."""
    from console.teleop import twoport as tp
    from console.teleop.controllers import CONTROLLERS

    shape = (len(delays_ms), *np.shape(delay0))
    margin = np.full(shape, np.nan)
    transparency = np.full(shape, np.nan)
    if CONTROLLERS[name].linear_model is None:
        return margin, transparency
    hand = tp.impedance(_OMEGA, *_HAND)
    for idx in np.ndindex(np.shape(delay0)):
        k = float(ks[idx[0]])
        g = {n: float(v[(0, *idx)]) for n, v in gains.items()}
        m = tp.loop_delay_margin_s(name, g, hand, tp.impedance(_OMEGA, k_n_per_m=k), _OMEGA)
        margin[(slice(None), *idx)] = m * 1e3
        z_env = tp.impedance(_BAND, k_n_per_m=k)
        for di, d in enumerate(delays_ms):
            h = tp.h_params(name, g, _BAND, delay_fwd_s=d * 1e-3, delay_bwd_s=d * 1e-3)
            transparency[(di, *idx)] = float(np.mean(tp.transparency_error(h, z_env)))
    return margin, transparency


def empty_dataset(grid: MapGrid):
    """The map's dataset before any chunk: every cell at its fill, ``computed`` false, the provenance."""
    import xarray as xr

    from console import __version__

    dims = grid.dims
    data: dict[str, tuple[tuple[str, ...], np.ndarray]] = {
        name: (dims, np.full(grid.shape, fill, dtype=dtype)) for name, (dtype, fill) in CELL_VARIABLES.items()
    }
    data["margin_ms"] = (tuple(d for d in dims if d != "delay_ms"),
                         np.full((grid.shape[0], *grid.shape[2:]), np.nan))  # fmt: skip
    data["computed"] = (dims, np.zeros(grid.shape, dtype=bool))
    attrs = {
        "title": "stability and transparency map (console.sim.maps)",
        "console_version": __version__,
        "grid": json.dumps(grid.to_json()),
        "grid_key": grid.key(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "task": "approach and contact, 1-DOF (console.sim.sweep.simulate_cells)",
        "seeds": "none: the map's runs draw no random numbers (no jitter, no loss)",
        "stiffness_block": stiffness_block(grid),
        "band_hz": list(BAND_HZ),
        "analytic_1khz": "round trip 2 d + 2 T against the continuous margin (equivalent-delay reading)",
    }
    return xr.Dataset(data, coords=grid.coords(), attrs=attrs)


def _open_store(grid: MapGrid, store: Path):
    """The store's zarr group, created for ``grid`` if it does not exist; :class:`MapError` if it holds
    another grid."""
    import zarr

    if (store / ".zgroup").exists():
        group = zarr.open_group(str(store), mode="r+")
        key = group.attrs.get("grid_key")
        if key != grid.key():
            raise MapError(f"{store} holds another map (grid {key}); give a new output or remove it")
        return group
    if store.exists() and any(store.iterdir()):
        raise MapError(f"{store} exists and is not a map store")
    ds = empty_dataset(grid)
    block = stiffness_block(grid)
    enc = {
        name: {"chunks": (1, grid.shape[1], block, *grid.shape[3:])} for name in (*CELL_VARIABLES, "computed")
    }
    enc["margin_ms"] = {"chunks": (1, block, *grid.shape[3:])}
    # Zarr's format 2: the axes' names (fixed-width strings) have no stable encoding in format 3 yet.
    ds.to_zarr(str(store), mode="w", encoding=enc, consolidated=False, zarr_format=2)
    return zarr.open_group(str(store), mode="r+")


def _write(group, chunk: Chunk, cells: dict[str, np.ndarray]) -> None:
    """One chunk's cells into the store, ``computed`` last (a chunk is done once that is written)."""
    sl = (chunk.ci, slice(None), slice(chunk.k_lo, chunk.k_hi))
    for name in CELL_VARIABLES:
        group[name][sl] = cells[name]
    group["margin_ms"][chunk.ci, chunk.k_lo : chunk.k_hi] = cells["margin_ms"]
    group["computed"][sl] = np.ones(cells["stable"].shape, dtype=bool)


def missing_chunks(grid: MapGrid, group) -> list[Chunk]:
    computed = np.asarray(group["computed"][...]) if group is not None else None
    return [c for c in chunks(grid) if computed is None or not computed[c.ci, :, c.k_lo : c.k_hi].all()]


Progress = Callable[[int, int], None]


def run_map(
    grid: MapGrid,
    client=None,
    *,
    store: str | Path | None = None,
    progress: Progress | None = None,
    stop: Callable[[], bool] | None = None,
):
    """The map of ``grid`` as an ``xarray.Dataset``: in this process (``client`` None) or on the Dask
    ``client``'s cluster, chunk by chunk. With ``store`` (a Zarr directory) each chunk is written as it
    finishes and a store from an earlier, stopped run of the same grid is completed rather than redone.
    ``progress(cells_done, cells_total)`` after each chunk; ``stop()`` true ends the run after the chunks in
    flight (the store keeps them)."""
    group = _open_store(grid, Path(store)) if store is not None else None
    ds = empty_dataset(grid) if group is None else None
    todo = missing_chunks(grid, group)
    total = grid.n_cells
    per_k = len(grid.delay_ms) * math.prod(grid.shape[3:])
    done = total - sum((c.k_hi - c.k_lo) * per_k for c in todo)
    if progress is not None:
        progress(done, total)
    spec = grid.to_json()

    def take(chunk: Chunk, cells: dict[str, np.ndarray]) -> None:
        nonlocal done
        if group is not None:
            _write(group, chunk, cells)
        elif ds is not None:
            sl = (chunk.ci, slice(None), slice(chunk.k_lo, chunk.k_hi))
            for name in CELL_VARIABLES:
                ds[name].values[sl] = cells[name]
            ds["margin_ms"].values[chunk.ci, chunk.k_lo : chunk.k_hi] = cells["margin_ms"]
            ds["computed"].values[sl] = True
        done += (chunk.k_hi - chunk.k_lo) * per_k
        if progress is not None:
            progress(done, total)

    if client is not None:
        _run_on(client, spec, todo, take, stop)
    for chunk in todo if client is None else ():
        if stop is not None and stop():
            break
        take(chunk, compute_chunk(spec, chunk.ci, chunk.k_lo, chunk.k_hi))
    return ds if group is None or store is None else _finish(group, Path(store))


def _finish(group, store: Path):
    """The store's dataset, loaded; a complete one gets its ``finished`` time (once)."""
    import xarray as xr

    out = xr.open_zarr(str(store), consolidated=False).load()
    if bool(out["computed"].all()) and "finished" not in out.attrs:
        finished = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        group.attrs.update({"finished": finished})
        out.attrs["finished"] = finished
    return out


def _run_on(client, spec: dict, todo: list[Chunk], take, stop) -> None:
    """Submit the chunks to the cluster a few at a time (so a stop leaves little in flight) and take each
    result as it completes."""
    from distributed import as_completed

    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    window = 2 * n_workers + 2
    queue = list(todo)
    running = as_completed()
    by_key: dict[str, Chunk] = {}

    def submit_next() -> None:
        chunk = queue.pop(0)
        fut = client.submit(compute_chunk, spec, chunk.ci, chunk.k_lo, chunk.k_hi, pure=False)
        by_key[fut.key] = chunk
        running.add(fut)

    while queue and len(by_key) < window:
        submit_next()
    for fut in running:
        chunk = by_key.pop(fut.key)
        take(chunk, fut.result())
        fut.release()
        if queue and not (stop is not None and stop()):
            submit_next()


def disagreements(ds, which: str = "analytic_stable_1khz") -> list[dict[str, Any]]:
    """The computed cells where the simulation and the analysis (``which``) disagree on stability, with
    their coordinates: the places to look at (a boundary cell, a limit cycle, the sampling). Cells whose run
    was too short to judge (no growth rate: :func:`undetermined`) are not listed."""
    sim, theory = ds["stable"], ds[which]
    judged = np.isfinite(ds["growth_rate_per_s"]) | (sim == 1)
    mask = ds["computed"] & (theory >= 0) & (sim >= 0) & (sim != theory) & judged
    out = []
    for idx in zip(*np.nonzero(mask.values), strict=True):
        cell = {d: ds[d].values[i].item() for d, i in zip(mask.dims, idx, strict=True)}
        cell.update(simulated_stable=bool(sim.values[idx]), analytic_stable=bool(theory.values[idx]),
                    growth_rate_per_s=float(ds["growth_rate_per_s"].values[idx]))  # fmt: skip
        out.append(cell)
    return out


def undetermined(ds) -> int:
    """Computed cells whose run ended before two windows of motion after the hold (no growth rate): not
    stable by the sweep's rule, but not judged either; a longer ``duration_s`` judges them."""
    return int((ds["computed"] & ~np.isfinite(ds["growth_rate_per_s"]) & (ds["stable"] != 1)).sum())


def local_client(workers: int):
    """A ``distributed`` client of a new ``LocalCluster`` on this machine: ``workers`` processes of one
    thread each (the chunks are numpy, one core each), no dashboard.

    Its workers keep glibc's own allocator thresholds: distributed's default ``MALLOC_TRIM_THRESHOLD_`` (64
    KiB, to hand memory back sooner) also freezes the threshold above which blocks are mapped afresh, and
    the simulator's per-sample temporaries, a few hundred KiB each, then cost a page-faulting map and unmap
    every time (a chunk ran 1.6x slower in a worker than in this process)."""
    import dask
    from distributed import Client, LocalCluster

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
    return Client(cluster)


def remote_client(address: str, timeout_s: float = 5.0):
    """A client of the scheduler at ``address`` (``tcp://HOST:8786``), or :class:`MapError` within
    ``timeout_s`` when none answers there."""
    from distributed import Client

    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise MapError(f"no Dask scheduler answers at {address} within {timeout_s:g} s ({exc})") from None
