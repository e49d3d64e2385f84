"""What the study commands (``delay-study``, ``palpation-study``) share: the cells' arguments, the worker
processes with a progress bar, and the table or JSON they print."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence

from console.cli import CliError


def add_cell_arguments(p: argparse.ArgumentParser, delays_ms: Sequence[float], modes: Sequence[str],
                       plot_help: str) -> None:  # fmt: skip
    """``--delay-ms``, ``--modes``, ``--workers``, ``--plot`` and ``--json``."""
    p.add_argument("--delay-ms", default=",".join(f"{d:g}" for d in delays_ms),
                   help="comma-separated one-way delays (ms)")  # fmt: skip
    p.add_argument("--modes", default=",".join(modes), help="comma-separated modes (see above)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: the cores, at most 4)")
    p.add_argument("--plot", metavar="PNG", help=plot_help)
    p.add_argument("--json", action="store_true", help="print one JSON object (rows, seconds)")


def parse_cells(args: argparse.Namespace, known) -> tuple[list[float], list[str]]:
    """The delays and modes asked for, or CliError."""
    try:
        delays = [float(v) for v in args.delay_ms.split(",") if v.strip()]
    except ValueError:
        raise CliError(f"--delay-ms takes comma-separated numbers, got {args.delay_ms!r}") from None
    if not delays:
        raise CliError("--delay-ms needs at least one value")
    if any(not (0.0 <= d <= 5000.0) for d in delays):
        raise CliError("--delay-ms takes delays in [0, 5000] ms")
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not modes:
        raise CliError("--modes needs at least one mode")
    for m in modes:
        if m not in known:
            raise CliError(f"unknown mode {m!r}; valid: {', '.join(known)}")
    return delays, modes


def workers_of(args: argparse.Namespace) -> int:
    """``--workers``, by default the cores (at most 4); CliError below 1."""
    workers = args.workers if args.workers is not None else min(os.cpu_count() or 1, 4)
    if workers < 1:
        raise CliError("--workers must be at least 1")
    return workers


def run_with_bar(name: str, cells: int, run: Callable[[Callable[[int, int], None]], object]):
    """``run(progress)`` with a progress bar of ``cells`` on stderr; its ValueError as a CliError."""
    from tqdm import tqdm

    bar = tqdm(total=cells, desc=name, unit="cell", file=sys.stderr, disable=None, leave=False)
    try:
        return run(lambda done, _total: bar.update(done - bar.n))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    finally:
        bar.close()


def report(args: argparse.Namespace, result, table: str, extra: str = "") -> int:
    """The study's JSON (``--json``) or its table and a line of how long it took; exit status 0."""
    if args.json:
        print(json.dumps(result.to_json() | {"plot": args.plot}))
        return 0
    print(table)
    print(f"{len(result.rows)} runs in {result.seconds:.1f} s on {result.workers} processes{extra}"
          + (f"; plot: {args.plot}" if args.plot else ""))  # fmt: skip
    return 0
