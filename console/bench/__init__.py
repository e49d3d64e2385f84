"""Benchmarks: ``python -m console bench``.

Speed and memory targets are checked here, never by timed unit tests. Each area registers its rows in a
module of this package (listed in :data:`MODULES`) with :func:`row`; the runner measures them in order and
prints a table (or JSON) with the value, the target and whether it is met.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass

#: Modules that register benchmark rows, measured in this order.
MODULES = (
    "console.bench.kinematics",
    "console.bench.teleop",
    "console.bench.palpation",
    "console.bench.maps",
    "console.bench.loop",
    "console.bench.vision",
    "console.bench.api",
    "console.bench.auth",
    "console.bench.ui",
    "console.bench.plans",
    "console.bench.page",
    "console.bench.operator",
    "console.bench.record",
    "console.bench.link",
)


@dataclass(frozen=True)
class Row:
    """One benchmark row: ``measure()`` returns the value in ``unit``; met when ``value <op> target``."""

    name: str
    unit: str
    op: str  # "<=" or ">="
    target: float
    measure: Callable[[], float]
    group: str


@dataclass(frozen=True)
class Result:
    name: str
    group: str
    unit: str
    op: str
    target: float
    value: float
    met: bool
    seconds: float
    error: str | None = None


_ROWS: list[Row] = []


def row(name: str, *, unit: str, op: str, target: float, group: str):
    """Decorator: register ``measure() -> float`` as a benchmark row."""
    if op not in ("<=", ">="):
        raise ValueError(f"op must be '<=' or '>=', got {op!r}")

    def deco(fn: Callable[[], float]) -> Callable[[], float]:
        _ROWS.append(Row(name, unit, op, float(target), fn, group))
        return fn

    return deco


def rows() -> list[Row]:
    for mod in MODULES:
        importlib.import_module(mod)
    return list(_ROWS)


def measure(r: Row) -> Result:
    t0 = time.perf_counter()
    try:
        value = float(r.measure())
        error = None
    except Exception as exc:  # a failing row is reported, the others still run
        value, error = float("nan"), f"{type(exc).__name__}: {exc}"
    met = error is None and (value <= r.target if r.op == "<=" else value >= r.target)
    return Result(r.name, r.group, r.unit, r.op, r.target, value, met, time.perf_counter() - t0, error)


def best_of(fn: Callable[[], None], *, repeat: int, number: int) -> float:
    """Best mean seconds per call of ``fn`` over ``repeat`` rounds of ``number`` calls (timeit style)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best
