"""``map``: stability and transparency maps over delay x stiffness x gains, in chunks on Dask."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from pathlib import Path

from console.cli import CliError

HELP = """\
Map where each teleoperation controller is stable, how transparent it is and how hard it hits the tissue,
over a grid of one-way delays, tissue stiffnesses and gains. Every cell is the report's 1-DOF
approach-and-contact task (the task of `sweep`, same metrics); the two-port analysis's stability boundary is
computed beside it, continuous and at the sample time (the z-domain roots of the sampled loop the simulator
runs, linearized in contact), and the cells where the simulation and that boundary disagree are listed.

The grid is cut into chunks (one controller, a block of stiffnesses) and run on Dask: by default a local
cluster of --workers processes on this machine, or an existing cluster with --scheduler. Each finished
chunk is written into the --out Zarr store at once; stopping (Ctrl-C) loses nothing, and the same command
run again computes only the chunks the store lacks.

Ranges: START:STOP:STEP (inclusive), START:STOP:logN (N log-spaced points) or a comma-separated list.

Example:
  python -m console map --controllers pd,kff,kff_rsc,wave --delay-ms 0:200:5 \\
      --stiffness 100:10000:log20 --gain kp_n_per_m=500:4000:8 --out maps/kff.zarr --plot maps/

Open the result with xarray: xarray.open_zarr("maps/kff.zarr"); the browser's Maps panel lists maps run
through the REST API (POST /api/maps).
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "map", help="stability/transparency maps over delay x stiffness x gains (Dask)", description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    p.add_argument("--controllers", default="pd,kff,kff_rsc,wave", help="comma-separated controller names")
    p.add_argument("--delay-ms", default="0:100:10", help="one-way delays (ms), both directions")
    p.add_argument("--stiffness", default="100:10000:log10", help="tissue stiffnesses (N/m)")
    p.add_argument("--gain", action="append", default=[], metavar="NAME=RANGE",
                   help="a gain axis, e.g. kp_n_per_m=500:4000:8 (repeatable)")  # fmt: skip
    p.add_argument("--duration-s", type=float, default=4.0, help="length of each cell's run (s)")
    p.add_argument("--chunk-cells", type=int, default=1024,
                   help="about this many cells per task (default: %(default)s)")  # fmt: skip
    p.add_argument("--grid", metavar="JSON", help="the grid as a JSON file (instead of the axes above)")
    p.add_argument("--out", default="maps/map.zarr", help="the Zarr store to write (default: %(default)s)")
    p.add_argument("--scheduler", metavar="URL", help="an existing Dask scheduler, e.g. tcp://HOST:8786")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="local cluster processes (default: one per core); 0: in this process")  # fmt: skip
    p.add_argument("--plot", metavar="DIR", help="write overview.png, one PNG per metric and zwidth.png")
    p.add_argument("--reduce", choices=("max", "min"), default="max",
                   help="how the plots reduce the axes they do not show (default: %(default)s)")  # fmt: skip
    p.add_argument("--axes", default="delay_ms,stiffness_n_per_m", metavar="X,Y",
                   help="the two axes of the heat maps (default: %(default)s)")  # fmt: skip
    p.add_argument("--fix", action="append", default=[], metavar="AXIS=VALUE",
                   help="hold an axis the pictures do not show at its nearest value")  # fmt: skip
    p.add_argument("--force", action="store_true", help="run a grid larger than the size limit")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--summary", metavar="JSON", help="also write the summary into this file")
    p.set_defaults(func=run)


def grid_from_args(args: argparse.Namespace):
    from console.sim.maps import MapError, MapGrid, parse_axis

    try:
        if args.grid:
            try:
                spec = json.loads(Path(args.grid).read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise CliError(f"--grid {args.grid}: {exc}") from None
            return MapGrid.from_json(spec, force=args.force)
        gains = []
        for item in args.gain:
            name, sep, text = item.partition("=")
            if not sep or not name.strip():
                raise CliError(f"--gain takes NAME=RANGE, got {item!r}")
            gains.append((name.strip(), parse_axis(text, name.strip())))
        names = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
        delays, ks = parse_axis(args.delay_ms, "--delay-ms"), parse_axis(args.stiffness, "--stiffness")
        return MapGrid(names, delays, ks, tuple(gains), duration_s=args.duration_s,
                       chunk_cells=args.chunk_cells, force=args.force)  # fmt: skip
    except MapError as exc:
        raise CliError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from console.sim.maps import MapError, disagreements, local_cluster, remote_client, run_map, undetermined

    grid = grid_from_args(args)
    pictures = _pictures(args, grid) if args.plot else None
    _exit_with_parent()
    if args.workers < 0:
        raise CliError("--workers must be 0 or more")
    bar = tqdm(total=grid.n_cells, desc="map", unit="cell", file=sys.stderr, disable=None, smoothing=0.1)
    t0 = time.perf_counter()
    try:
        with contextlib.ExitStack() as stack:
            client = None
            if args.scheduler:
                client = stack.enter_context(contextlib.closing(remote_client(args.scheduler)))
            elif args.workers > 0:
                client = stack.enter_context(local_cluster(args.workers))
            ds = run_map(grid, client, store=args.out, progress=lambda done, total: bar.update(done - bar.n))
    except MapError as exc:
        raise CliError(str(exc)) from None
    except KeyboardInterrupt:
        bar.close()
        print(f"stopped: {bar.n:,} of {grid.n_cells:,} cells are in {args.out}; the same command finishes it",
              file=sys.stderr)  # fmt: skip
        return 130
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    plots = []
    if args.plot:
        from console.sim.map_plots import plot_all

        plots = [str(p) for p in plot_all(ds, args.plot, reduce=args.reduce, **(pictures or {}))]
    diff = disagreements(ds)
    summary = {
        "out": args.out, "cells": grid.n_cells, "seconds": round(seconds, 2),
        "cells_per_s": round(grid.n_cells / seconds, 1) if seconds > 0 else None,
        "stable_fraction": float((ds["stable"] == 1).mean()), "disagreements": len(diff),
        "undetermined": undetermined(ds),
        "disagreeing_cells": diff[:20], "plots": plots,
    }  # fmt: skip
    if args.summary:
        Path(args.summary).write_text(json.dumps(summary), encoding="utf-8")
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary, diff)
    return 0


def _pictures(args: argparse.Namespace, grid) -> dict:
    """``--axes`` and ``--fix`` checked against the grid before anything runs."""
    axes = tuple(a.strip() for a in args.axes.split(","))
    dims = [d for d in grid.dims if d != "controller"]
    if len(axes) != 2 or axes[0] == axes[1] or not set(axes) <= set(dims):
        raise CliError(f"--axes takes two different axes of the map, X,Y; its axes: {', '.join(dims)}")
    fix = {}
    for item in args.fix:
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = None
        if not sep or name not in dims or number is None:
            raise CliError(
                f"--fix takes AXIS=VALUE with an axis of the map ({', '.join(dims)}), got {item!r}"
            )
        fix[name] = number
    return {"axes": axes, "fix": fix or None}


def _print_summary(summary: dict, diff: list[dict]) -> None:
    print(f"{summary['cells']:,} cells in {summary['seconds']:.1f} s -> {summary['out']}")
    print(f"stable: {summary['stable_fraction']:.0%} of the cells; simulation and 1 kHz two-port disagree on "
          f"{len(diff)}")  # fmt: skip
    if summary["undetermined"]:
        print(f"{summary['undetermined']:,} cells too short to judge: give a longer --duration-s")
    flags = ("simulated_stable", "analytic_stable", "growth_rate_per_s")
    for cell in diff[:10]:
        axes = [(k, v) for k, v in cell.items() if k not in flags]
        where = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in axes)
        sim = "stable" if cell["simulated_stable"] else "unstable"
        print(f"  {where}: simulated {sim}, growth {cell['growth_rate_per_s']:.3g}/s")
    for path in summary["plots"]:
        print(f"wrote {path}")


def _exit_with_parent() -> None:
    """A map started by the console's REST API (``CONSOLE_EXIT_WITH_PARENT``: its process id) ends with it,
    its whole process group (the local cluster) too; ``CONSOLE_NICE`` lowers its priority by that much."""
    from console.lifetime import exit_with_parent

    nice = os.environ.get("CONSOLE_NICE")
    if nice and nice.isdigit():
        os.nice(int(nice))  # below the console's loop and servers; the local cluster's workers inherit it
    parent = os.environ.get("CONSOLE_EXIT_WITH_PARENT")
    if parent and parent.isdigit():
        exit_with_parent(int(parent), group=True)
