"""Re-run a recorded operator motion through other controllers and delays, headless, and compare them.

What a re-run replays is the operator's side only: the intended handle pose and gripper of every recorded
row (the hand impedance then pulls the master toward it, as it did live), the clutch presses (read from the
recorded operating mode) and the session's own config changes that are not the comparison's subject
(scale, tissue, safety bounds, jitter, loss). Controller, gains, passivity layer and delay are the run's.
Everything else about the world starts as the recorded session started (its initial config, the seed), so
the same recording, controller and delay give the same numbers, and a re-run with the recorded controller
and delay reproduces the recording itself.

Not replayed: e-stops, resets and enables, and a tissue mesh set during the session.

References: Cavusoglu 1997, chapter 5 (the controllers compared at equal delays on one task).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass

import numpy as np

from console.record.metrics import row_metrics, trace
from console.record.reader import Recording
from console.sim.samples import MODE_CODES, columns
from console.teleop.channel import MAX_DELAY_MS  # delays a comparison accepts (ms, one way)

#: Config fields a comparison sets itself; recorded changes of these are not replayed.
RUN_FIELDS = frozenset({"controller", "gains", "tdpa", "delay_ms", "delay_linked", "running", "recording"})
#: Re-runs drain the world's rows this often (ticks), which keeps its buffer small.
DRAIN_EVERY = 1000
#: Progress is reported every this many ticks.
PROGRESS_EVERY = 500
_CLUTCHED = MODE_CODES.index("clutched")


@dataclass(frozen=True)
class Motion:
    """The operator's side of a recording: what a re-run replays, one entry per loop tick."""

    target_position_m: np.ndarray  # (n, 3) intended handle position, master base frame
    target_wxyz: np.ndarray  # (n, 4)
    gripper: np.ndarray  # (n,) 0 closed .. 1 open
    clutch: tuple[tuple[int, bool], ...]  # (tick, engaged): Clutch commands before that tick
    patches: tuple[tuple[int, dict], ...]  # (tick, patch): scenario config changes before that tick
    initial_config: dict  # LiveConfig.to_json() at the start
    dt_s: float

    @property
    def n(self) -> int:
        return len(self.gripper)


@dataclass(frozen=True)
class RunSpec:
    controller: str  # registry name, optionally with "+tdpa"
    delay_ms: float
    gains: dict | None = None  # None: defaults (the recorded gains for the recorded controller)

    @property
    def label(self) -> str:
        return f"{self.controller} @ {self.delay_ms:g} ms"


def operator_motion(rec: Recording) -> Motion:
    if rec.n == 0:
        raise ValueError("the recording holds no samples")
    p = columns(rec.rows, "target_position_m")
    q = columns(rec.rows, "target_wxyz")
    g = columns(rec.rows, "gripper_cmd")
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise ValueError("the recording has no usable operator target (non-finite target_position_m)")
    clutched = columns(rec.rows, "mode_code") == _CLUTCHED
    edges = np.flatnonzero(clutched[1:] != clutched[:-1]) + 1
    clutch = [(int(i), not bool(clutched[i])) for i in edges]
    if clutched[0]:
        clutch.insert(0, (0, False))
    patches = []
    for c in rec.configs[1:]:
        keep = {k: v for k, v in (c.get("patch") or {}).items() if k not in RUN_FIELDS}
        if keep and c["sample_index"] < rec.n:
            patches.append((int(c["sample_index"]), keep))
    g = np.where(np.isfinite(g), np.clip(g, 0.0, 1.0), 0.5)
    return Motion(
        p.copy(), q.copy(), g, tuple(clutch), tuple(patches), dict(rec.configs[0]["config"]), rec.dt_s
    )


def check_controller(name: str) -> str:
    from console.teleop.controllers import get_controller

    get_controller(name)  # ValueError naming the valid ones
    return name


def _run_config(motion: Motion, spec: RunSpec):
    from console.sim.liveconfig import apply_patch, default_config

    base = {k: v for k, v in motion.initial_config.items() if k not in ("running", "recording")}
    name, tdpa = spec.controller, False
    if name.endswith("+tdpa"):
        name, tdpa = name[: -len("+tdpa")], True
    if not (math.isfinite(spec.delay_ms) and 0.0 <= spec.delay_ms <= MAX_DELAY_MS):
        raise ValueError(f"delay {spec.delay_ms:g} ms is outside [0, {MAX_DELAY_MS:g}] ms")
    config = apply_patch(default_config(), base)
    patch: dict = {
        "controller": name,
        "tdpa": tdpa,
        "delay_ms": {"forward": spec.delay_ms, "backward": spec.delay_ms},
    }
    if spec.gains is not None:
        patch["gains"] = spec.gains
    elif name == base.get("controller"):
        patch["gains"] = dict(base.get("gains") or {})
    return apply_patch(config, patch)


@dataclass(frozen=True)
class RunRows:
    """A re-run's rows and the configs it went through (``configs[config_of_row[i]]`` for row ``i``)."""

    rows: np.ndarray
    configs: list[dict]
    config_of_row: np.ndarray


def rerun(
    motion: Motion, spec: RunSpec, *, seed: int = 0, progress: Callable[[int], None] | None = None
) -> RunRows:
    """Drive a fresh world with ``motion`` under ``spec``: its rows ``(n, WIDTH)`` and configs."""
    from console.kinematics.se3 import quaternion_wxyz_to_matrix
    from console.sim.commands import Clutch, PatchConfig
    from console.sim.world import World, WorldParams

    world = World(WorldParams(dt_s=motion.dt_s, seed=seed), _run_config(motion, spec))
    configs, starts = [world.config.to_json()], [0]
    commands: dict[int, list] = {}
    for i, engaged in motion.clutch:
        commands.setdefault(i, []).append(Clutch(engaged=engaged))
    for i, patch in motion.patches:
        commands.setdefault(i, []).append(PatchConfig(patch))
    R = quaternion_wxyz_to_matrix(motion.target_wxyz)
    chunks = []
    try:
        _drive(world, motion, R, commands, configs, starts, chunks, progress)
    finally:
        close = getattr(world, "close", None)
        if close is not None:
            close()
    of_row = np.searchsorted(np.array(starts), np.arange(motion.n), side="right") - 1
    return RunRows(np.concatenate(chunks), configs, of_row)


def _drive(world, motion: Motion, R, commands, configs, starts, chunks, progress) -> None:
    from console.sim.commands import PatchConfig

    for k in range(motion.n):
        for c in commands.get(k, ()):
            try:
                world.handle(c)
            except ValueError:
                continue  # a change the run's config refuses: the run goes on without it
            if isinstance(c, PatchConfig):
                configs.append(world.config.to_json())
                starts.append(k)
        world.set_target(motion.target_position_m[k], R[k])
        world.gripper_cmd = float(motion.gripper[k])  # the world has no setter; it reads this every tick
        world.step()
        if (k + 1) % DRAIN_EVERY == 0:
            chunks.append(world.drain_samples()["rows"])
        if progress is not None and (k + 1) % PROGRESS_EVERY == 0:
            progress(PROGRESS_EVERY)
    rest = world.drain_samples()
    if rest is not None:
        chunks.append(rest["rows"])
    if progress is not None:
        progress(motion.n % PROGRESS_EVERY)


def score(rows: np.ndarray, configs: list[dict], config_of_row: np.ndarray, dt_s: float) -> dict:
    """Metrics of rows whose config in force is ``configs[config_of_row[i]]`` (for scale and F_max)."""
    scale = np.array([float(c.get("scale", 1.0 / 3.0)) for c in configs])[config_of_row]
    f_max = np.array([float(c.get("safety", {}).get("f_max_n", 5.0)) for c in configs])[config_of_row]
    return row_metrics(rows, scale, f_max, dt_s)


def run_one(motion: Motion, spec: RunSpec, seed: int = 0, progress=None, trace_hz: float = 100.0) -> dict:
    """Re-run and score one controller-delay pair; JSON-ready. A pair whose simulation fails is kept
    with its ``error`` (metrics and trace None), so one broken pair does not lose a whole table."""
    try:
        run = rerun(motion, spec, seed=seed, progress=progress)
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}"
        failed = {"gains": spec.gains, "metrics": None, "trace": None, "error": error}
        return {"controller": spec.controller, "delay_ms": spec.delay_ms, **failed}
    return {
        "controller": spec.controller,
        "delay_ms": spec.delay_ms,
        "gains": run.configs[0]["gains"],
        "metrics": score(run.rows, run.configs, run.config_of_row, motion.dt_s),
        "trace": trace(run.rows, motion.dt_s, trace_hz),
    }


def recorded_result(rec: Recording, trace_hz: float = 100.0) -> dict:
    """The recorded session scored like a re-run (its first config names the controller and delay)."""
    first = rec.configs[0]["config"]
    return {
        "controller": first.get("controller") + ("+tdpa" if first.get("tdpa") else ""),
        "delay_ms": float(first.get("delay_ms", {}).get("forward", 0.0)),
        "gains": first.get("gains", {}),
        "metrics": score(rec.rows, [c["config"] for c in rec.configs], rec.config_index(), rec.dt_s),
        "trace": trace(rec.rows, rec.dt_s, trace_hz),
    }


# comparisons -------------------------------------------------------------------------------------------
_counter = None


def _init_worker(counter, nice: int) -> None:
    global _counter
    _counter = counter
    if nice > 0:
        os.nice(nice)


def _count(k: int) -> None:
    with _counter.get_lock():
        _counter.value += k


def _worker(motion: Motion, spec: RunSpec, seed: int, trace_hz: float) -> dict:
    return run_one(motion, spec, seed, _count if _counter is not None else None, trace_hz)


def compare(
    rec: Recording,
    controllers: Sequence[str],
    delays_ms: Sequence[float],
    *,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[float], None] | None = None,
    trace_hz: float = 100.0,
    duration_s: float | None = None,
    nice: int = 0,
) -> dict:
    """Every controller at every delay on the recorded motion; ``progress(fraction)`` as it goes.

    ``workers > 1`` runs pairs in parallel processes (each pair is one single-threaded simulation);
    ``nice > 0`` runs them in processes of that lower priority (beside a live console), one per worker.
    ``duration_s`` compares only the recording's beginning. Raises ValueError for unknown controllers,
    bad delays or a recording without samples.
    """
    if not controllers or not delays_ms:
        raise ValueError("give at least one controller and one delay")
    for name in controllers:
        check_controller(name)
    if duration_s is not None:
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError("duration_s must be positive")
        rec = rec.head(round(duration_s / rec.dt_s))
    motion = operator_motion(rec)
    specs = [RunSpec(c, float(d)) for c in controllers for d in delays_ms]
    for s in specs:
        _run_config(motion, s)  # every pair's config is valid before any runs
    total = len(specs) * motion.n
    done = 0

    def tick(k: int) -> None:
        nonlocal done
        done += k
        if progress is not None:
            progress(min(done / total, 1.0))

    if nice <= 0 and (workers <= 1 or len(specs) == 1):
        runs = [run_one(motion, s, seed, tick, trace_hz) for s in specs]
    else:
        n = max(1, min(workers, len(specs)))
        runs = _parallel(motion, specs, seed, n, trace_hz, progress, total, nice)
    if progress is not None:
        progress(1.0)
    return {
        "recording": rec.path.name if rec.path is not None else None,
        "samples": rec.n,
        "duration_s": rec.duration_s,
        "truncated": rec.truncated,
        "seed": seed,
        "recorded": recorded_result(rec, trace_hz),
        "runs": runs,
    }


def _parallel(motion, specs, seed, workers, trace_hz, progress, total, nice) -> list[dict]:
    ctx = mp.get_context("spawn")  # the caller may run threads (the console's servers): never fork them
    counter = ctx.Value("q", 0)
    with ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_init_worker, initargs=(counter, nice)
    ) as pool:
        futures = [pool.submit(_worker, motion, s, seed, trace_hz) for s in specs]
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            if progress is not None:
                progress(min(counter.value / total, 1.0))
        return [f.result() for f in futures]  # in spec order; a worker's exception is raised here
