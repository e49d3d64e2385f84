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
exact, hand on the master). A cell is analytically stable while its round trip ``2 d`` is below the margin.
At the sample time, ``analytic_stable_1khz`` is the z-domain answer for the loop the simulator runs
(:mod:`console.sim.sampled`: the simulator's sample linearized in contact, its closed-loop roots counted
outside the unit circle at the sampled round trip ``2 d + 1`` samples), so it sees what sampling does to
the loop's phase and gains, not only its extra delay. The cells where simulation and analysis
disagree are listed by :func:`disagreements`.

The dataset (:func:`run_map`) is an ``xarray.Dataset`` over those axes, kept in a Zarr store whose chunks are
the tasks' blocks, so each finished chunk is written as it arrives and nothing of it is lost when a run
stops; ``computed`` marks the written cells, and a run started again on the same store computes only the
chunks it lacks. Attributes carry the provenance: console version, the grid, the time, the chunking.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from console.sim.onedof import delay_margin_ms
from console.sim.sweep import ContactTask, simulate_cells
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
#: An axis has at most this many values (a range string is refused before it makes them).
MAX_AXIS = 10_000
#: A task simulates at most this many cells at once (its records take ~0.3 MB a cell at 4 s and 1 kHz).
MAX_TASK_CELLS = 8192
#: A chunk holds about this many cells by default (one controller, a block of stiffnesses).
CHUNK_CELLS = 1024
#: Frequency band of the transparency metric (Hz): the band of deliberate hand motion.
BAND_HZ = (0.5, 10.0)
#: The two-port's frequency grid: wide and fine enough for the crossing method over the delays of a map.
_OMEGA = np.geomspace(0.01, 1e4, 20_000)
_BAND = np.geomspace(2 * math.pi * BAND_HZ[0], 2 * math.pi * BAND_HZ[1], 40)
#: A range is ``start:stop:step`` (inclusive), ``start:stop:logN`` (N points, log-spaced) or ``a,b,c``.
_RANGE = re.compile(r"^\s*([^:]+):([^:]+):(log)?([^:]+)\s*$")


class MapError(ValueError):
    """A grid or a store that cannot be used; the message says what and how to fix it."""


def parse_axis(text: str, name: str) -> tuple[float, ...]:
    """Values of an axis from ``start:stop:step`` (inclusive of ``stop`` within rounding), ``start:stop:logN``
    (N log-spaced points) or a comma-separated list; :class:`MapError` for an empty, reversed, non-finite or
    over-long one (more than :data:`MAX_AXIS` values), before any value is made."""
    m = _RANGE.match(text)
    try:
        if m is None:
            parts = [v for v in text.split(",") if v.strip()]
            if len(parts) > MAX_AXIS:
                raise MapError(f"{name}: {len(parts):,} values, more than {MAX_AXIS:,}")
            values = tuple(float(v) for v in parts)
        else:
            values = _range(text, name, float(m[1]), float(m[2]), bool(m[3]), m[4])
    except ValueError as exc:
        if isinstance(exc, MapError):
            raise
        raise MapError(
            f"{name}: {text!r} is not a range (start:stop:step, start:stop:logN or a,b,c)"
        ) from None
    if not values:
        raise MapError(f"{name}: {text!r} gives no values")
    if not all(math.isfinite(v) for v in values):
        raise MapError(f"{name}: values must be finite, got {text!r}")
    return values


def _range(text: str, name: str, start: float, stop: float, log: bool, step: str) -> tuple[float, ...]:
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise MapError(f"{name}: the range {text!r} needs a finite start and stop")
    if stop < start:
        raise MapError(f"{name}: the range {text!r} is reversed (stop {stop:g} < start {start:g})")
    if log:
        count = int(step)
        if count < 1 or start <= 0:
            raise MapError(f"{name}: {text!r} needs a positive start and at least one point")
        if count > MAX_AXIS:
            raise MapError(f"{name}: {text!r} asks for {count:,} values, more than {MAX_AXIS:,}")
        return tuple(float(v) for v in np.geomspace(start, stop, count))
    size = float(step)
    if not (size > 0 and math.isfinite(size)):
        raise MapError(f"{name}: the step of {text!r} must be positive and finite")
    n = (stop - start) / size
    if n + 1 > MAX_AXIS:
        raise MapError(f"{name}: {text!r} gives about {n + 1:.3g} values, more than {MAX_AXIS:,}")
    return tuple(float(start + i * size) for i in range(math.floor(n + 1e-9) + 1))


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
        if not 1e-4 <= self.dt_s <= 1e-2:
            raise MapError("dt_s must be within [1e-4, 1e-2]")
        for d in self.delay_ms:
            samples = d * 1e-3 / self.dt_s
            if abs(samples - round(samples)) > 1e-6:
                raise MapError(f"delay_ms: {d:g} ms is not a whole number of {self.dt_s * 1e3:g} ms samples")
        _check_axis("stiffness_n_per_m", self.stiffness_n_per_m, 1e-9, 1e7)
        _check_gains(self.controllers, self.gains)
        if not 0.5 <= self.duration_s <= 120.0:
            raise MapError("duration_s must be within [0.5, 120]")
        if not 1 <= self.chunk_cells <= 1_000_000:
            raise MapError("chunk_cells must be within [1, 1000000]")
        blocks(self)  # a grid no task can hold is refused now, not in a worker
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
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, MapError):
                raise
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
    """One task: controller ``ci`` over the stiffnesses ``[k_lo, k_hi)``, the delays ``[d_lo, d_hi)`` and
    every gain setting. A chunk holds all the delays of its stiffnesses when they fit (so each stiffness and
    gain setting's analysis is done once, by one task), else one stiffness and a block of delays."""

    ci: int
    k_lo: int
    k_hi: int
    d_lo: int
    d_hi: int

    @property
    def region(self) -> tuple:
        """The chunk's cells in the dataset's arrays."""
        return (self.ci, slice(self.d_lo, self.d_hi), slice(self.k_lo, self.k_hi))

    @property
    def args(self) -> tuple[int, int, int, int, int]:
        return (self.ci, self.k_lo, self.k_hi, self.d_lo, self.d_hi)


def blocks(grid: MapGrid) -> tuple[int, int]:
    """``(delays, stiffnesses)`` per chunk: about ``grid.chunk_cells`` cells; :class:`MapError` when the gain
    axes alone give one delay and stiffness more than :data:`MAX_TASK_CELLS` cells (a task's memory)."""
    per_cell_row = math.prod(grid.shape[3:])  # the gain settings of one delay and stiffness
    if per_cell_row > MAX_TASK_CELLS:
        raise MapError(f"gains: {per_cell_row:,} gain settings per delay and stiffness, more than a task "
                       f"holds ({MAX_TASK_CELLS:,}); give the gain axes fewer values")  # fmt: skip
    n_d, n_k = len(grid.delay_ms), len(grid.stiffness_n_per_m)
    per_k = n_d * per_cell_row
    if per_k <= grid.chunk_cells:
        return n_d, max(1, min(n_k, grid.chunk_cells // per_k))
    return max(1, grid.chunk_cells // per_cell_row), 1


def chunks(grid: MapGrid) -> list[Chunk]:
    d_block, k_block = blocks(grid)
    n_d, n_k = len(grid.delay_ms), len(grid.stiffness_n_per_m)
    return [
        Chunk(ci, k, min(k + k_block, n_k), d, min(d + d_block, n_d))
        for ci in range(len(grid.controllers))
        for k in range(0, n_k, k_block)
        for d in range(0, n_d, d_block)
    ]


def compute_chunk(
    grid_json: dict[str, Any], ci: int, k_lo: int, k_hi: int, d_lo: int = 0, d_hi: int | None = None
) -> dict[str, np.ndarray]:
    """The cells of one chunk (:class:`Chunk`): ``{variable: (d_hi - d_lo, k_hi - k_lo, *gain sizes)}``,
    plus ``margin_ms`` ``(k_hi - k_lo, *gain sizes)``. A pure function of its arguments (a Dask task)."""
    from console.teleop.controllers import CONTROLLERS

    grid = MapGrid.from_json(grid_json, force=True)
    name = grid.controllers[ci]
    own = {s.name for s in CONTROLLERS[name].gains_schema}
    delays = np.asarray(grid.delay_ms[d_lo:d_hi])
    ks = np.asarray(grid.stiffness_n_per_m[k_lo:k_hi])
    # The controller's own gain axes vary; the others it lacks are one slot, repeated afterwards.
    axes = [np.asarray(v) if g in own else np.zeros(1) for g, v in grid.gains]
    mesh = np.meshgrid(np.rint(delays * 1e-3 / grid.dt_s).astype(int), ks, *axes, indexing="ij")
    gains = {g: m for (g, _), m in zip(grid.gains, mesh[2:], strict=True) if g in own}
    task = ContactTask(duration_s=grid.duration_s, dt_s=grid.dt_s)
    cells = simulate_cells(name, gains, mesh[0], mesh[1], task)
    out = {
        "stable": cells["stable"].astype(np.int8),
        "growth_rate_per_s": cells["growth"],
        "peak_force_n": cells["peak"],
        "final_force_n": cells["final"],
        "position_rms_m": cells["rms"],
    }
    margin, transparency, sampled = _analysis(name, gains, ks, mesh[0], grid.dt_s)
    out["transparency_error"] = transparency
    round_trip_ms = 2.0 * (mesh[0] * grid.dt_s * 1e3)
    modelled = CONTROLLERS[name].linear_model is not None
    out["analytic_stable"] = _flags(modelled, margin, round_trip_ms)
    out["analytic_stable_1khz"] = sampled
    out["margin_ms"] = margin[0]
    full = (len(delays), len(ks), *(len(v) for _, v in grid.gains))
    return {k: np.ascontiguousarray(np.broadcast_to(v, full if k != "margin_ms" else full[1:]))
            for k, v in out.items()}  # fmt: skip


def _flags(modelled: bool, margin_ms: np.ndarray, round_trip_ms: np.ndarray) -> np.ndarray:
    """Analytic stability per cell: 1 while the round trip is below the margin (a neutral loop, margin 0, is
    stable at no delay only), 0 beyond it and everywhere for a loop unstable without delay (margin NaN), -1
    (no answer) for a law without a linear model."""
    if not modelled:
        return np.full(np.shape(round_trip_ms), -1, dtype=np.int8)
    with np.errstate(invalid="ignore"):
        stable = (round_trip_ms < margin_ms) | ((round_trip_ms == 0) & (margin_ms == 0))
    return np.where(np.isnan(margin_ms), False, stable).astype(np.int8)


def _analysis(name: str, gains: dict, ks, delay_samples: np.ndarray, dt_s: float):
    """``(margin_ms, transparency, sampled)`` per cell (``delay_samples``: the chunk's one-way delays): the
    continuous round-trip margin per stiffness and gains (broadcast over the delays; NaN where the loop
    has no linear model or is unstable without delay), the band's mean transparency error, and the sampled
    loop's stability at the sample time (:func:`console.sim.sampled.stable`, -1 without a linear model)."""
    from console.sim import sampled as zdomain
    from console.teleop import twoport as tp
    from console.teleop.controllers import CONTROLLERS

    shape = np.shape(delay_samples)
    margin = np.full(shape, np.nan)
    transparency = np.full(shape, np.nan)
    flags = np.full(shape, -1, dtype=np.int8)
    if CONTROLLERS[name].linear_model is None:
        return margin, transparency, flags
    delays = np.asarray(delay_samples).reshape(shape[0], -1)[:, 0]
    for idx in np.ndindex(shape[1:]):
        k = float(ks[idx[0]])
        g = {n: float(v[(0, *idx)]) for n, v in gains.items()}
        margin[(slice(None), *idx)] = delay_margin_ms(name, g, k, _OMEGA)
        flags[(slice(None), *idx)] = zdomain.stable(name, g, k, 2 * delays + 1, dt_s=dt_s)
        z_env = tp.impedance(_BAND, k_n_per_m=k)
        for di, d in enumerate(delays * dt_s):
            h = tp.h_params(name, g, _BAND, delay_fwd_s=d, delay_bwd_s=d)
            transparency[(di, *idx)] = float(np.mean(tp.transparency_error(h, z_env)))
    return margin, transparency, flags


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
        "chunk_blocks": json.dumps(dict(zip(("delay_ms", "stiffness_n_per_m"), blocks(grid), strict=True))),
        "band_hz": list(BAND_HZ),
        "analytic_1khz": "z-domain roots of the sampled loop in contact (console.sim.sampled)",
    }
    return xr.Dataset(data, coords=grid.coords(), attrs=attrs)


def _open_store(grid: MapGrid, store: Path):
    """The store's zarr group, created for ``grid`` if it does not exist (whole or not at all: it is made
    beside and renamed into place); :class:`MapError` if it holds another grid or is no store."""
    import shutil
    import tempfile

    import zarr

    if store.exists() and not store.is_dir():
        raise MapError(f"{store} is a file, not a map store")
    if (store / ".zgroup").exists():
        try:
            group = zarr.open_group(str(store), mode="r+")
            key = group.attrs.get("grid_key")
            whole = all(name in group for name in (*CELL_VARIABLES, "margin_ms", "computed"))
        except Exception as exc:  # a store zarr cannot read
            raise MapError(f"{store} is not a map store zarr can open ({exc})") from None
        if key != grid.key() or not whole:
            raise MapError(f"{store} holds another map (grid {key}); give a new output or remove it")
        return group
    if store.exists() and any(store.iterdir()):
        raise MapError(f"{store} exists and is not a map store")
    d_block, k_block = blocks(grid)
    gains = grid.shape[3:]
    enc = {name: {"chunks": (1, d_block, k_block, *gains)} for name in (*CELL_VARIABLES, "computed")}
    enc["margin_ms"] = {"chunks": (1, k_block, *gains)}
    store.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{store.name}.", dir=store.parent))
    try:
        # Zarr's format 2: the axes' names (fixed-width strings) have no stable encoding in format 3 yet.
        empty_dataset(grid).to_zarr(
            str(tmp / "store"), mode="w", encoding=enc, consolidated=False, zarr_format=2
        )
        if store.exists():
            store.rmdir()  # empty (checked above)
        (tmp / "store").rename(store)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return zarr.open_group(str(store), mode="r+")


def _write(target, chunk: Chunk, cells: dict[str, np.ndarray]) -> None:
    """One chunk's cells into ``target`` (the zarr group, or the arrays of an in-memory dataset),
    ``computed`` last: a chunk is done once that is written. Every delay block of a stiffness writes the
    same ``margin_ms``."""
    sl = chunk.region
    for name in CELL_VARIABLES:
        target[name][sl] = cells[name]
    target["margin_ms"][chunk.ci, chunk.k_lo : chunk.k_hi] = cells["margin_ms"]
    target["computed"][sl] = np.ones(cells["stable"].shape, dtype=bool)


def missing_chunks(grid: MapGrid, group) -> list[Chunk]:
    computed = np.asarray(group["computed"][...]) if group is not None else None
    return [c for c in chunks(grid) if computed is None or not computed[c.region].all()]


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
    ds = None
    if group is None:
        ds = empty_dataset(grid)
        target: Any = {name: ds[name].values for name in ds.data_vars}
    else:
        target = group
    todo = missing_chunks(grid, group)
    per_cell_row = math.prod(grid.shape[3:])

    def size(c: Chunk) -> int:
        return (c.k_hi - c.k_lo) * (c.d_hi - c.d_lo) * per_cell_row

    done = grid.n_cells - sum(size(c) for c in todo)
    if progress is not None:
        progress(done, grid.n_cells)

    def take(chunk: Chunk, cells: dict[str, np.ndarray]) -> None:
        nonlocal done
        _write(target, chunk, cells)
        done += size(chunk)
        if progress is not None:
            progress(done, grid.n_cells)

    spec = grid.to_json()
    if client is not None:
        _run_on(client, spec, todo, take, stop)
    for chunk in todo if client is None else ():
        if stop is not None and stop():
            break
        take(chunk, compute_chunk(spec, *chunk.args))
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
        fut = client.submit(compute_chunk, spec, *chunk.args, pure=False)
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


@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator[Any]:
    """``with local_cluster(n) as client``: a ``distributed`` client of a new ``LocalCluster`` on this
    machine, ``workers`` processes of one thread each (the chunks are numpy, one core each), no dashboard;
    the cluster and its processes end with the block (a client closed alone leaves a cluster it was handed
    running).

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
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def remote_client(address: str, timeout_s: float = 5.0):
    """A client of the scheduler at ``address`` (``tcp://HOST:8786``), or :class:`MapError` within
    ``timeout_s`` when none answers there."""
    from distributed import Client

    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise MapError(f"no Dask scheduler answers at {address} within {timeout_s:g} s ({exc})") from None
    except ValueError as exc:  # not an address distributed can use
        raise MapError(f"{address!r} is not a Dask scheduler address (tcp://HOST:8786): {exc}") from None
