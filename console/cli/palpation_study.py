"""``palpation-study``: the raster search for an inclusion over delay, by three controllers and by plan."""

from __future__ import annotations

import argparse

from console.cli import CliError
from console.cli.studies import add_cell_arguments, parse_cells, report, run_with_bar, workers_of

HELP = """\
Search a tissue patch for its stiffest spot as the delay grows: a 5 x 5 raster of presses 6 mm apart, the
tactile array building the stiffness map, its stiffest spot the estimate (see
`python -m console experiment --task palpate --help`).

Modes (--modes, comma-separated):
  direct kff       the scripted hand presses the raster through KFF, each press paced for the delay
  direct kff_rsc   the same with remote site compliance on the slave
  direct wave      the same through wave variables
  supervisory      the raster as one plan (a waypoint 2 mm over each point, pressed to 1.5 N, held 0.2 s),
                   sent through the forward delay and run by the slave

Each cell is one headless run at 1 kHz; the delays are one way, in both directions. Columns: localization
error (estimate to the true inclusion, in the surface's plane; "not found" when the map showed none),
completion time (direct: the last press; plan: when the master learns the plan is done), peak contact
force, presses that touched. The cells run in --workers processes (default: the cores, at most 4), the
longest first; the full table takes a few minutes on two cores.

Examples:
  python -m console palpation-study --plot study.png
  python -m console palpation-study --delay-ms 0,200 --modes supervisory,"direct kff" --grid 3 --json
"""


def register(subparsers) -> None:
    from console.sim.palpation_study import DELAYS_MS, MODES

    p = subparsers.add_parser(
        "palpation-study", help="the palpation search over delay: three controllers and a supervisory plan",
        description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    add_cell_arguments(p, DELAYS_MS, tuple(MODES), "write localization error and time against delay")
    p.add_argument(
        "--scene", default="single-inclusion", help="the palpation scene (default single-inclusion)"
    )
    p.add_argument("--grid", type=int, default=5, help="raster points a side, 2 to 9 (default 5)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from console.plant.palpation import SCENES
    from console.sim.palpation_study import MAX_GRID, MODES, plot_study, run_study, table

    delays, modes = parse_cells(args, MODES)
    if any(d > 2000.0 for d in delays):
        raise CliError("--delay-ms takes delays in [0, 2000] ms for the palpation study")
    if args.scene not in SCENES:
        raise CliError(f"unknown scene {args.scene!r}; valid: {', '.join(SCENES)}")
    if not 2 <= args.grid <= MAX_GRID:
        raise CliError(f"--grid takes 2 to {MAX_GRID} points a side")
    workers = workers_of(args)
    result = run_with_bar(
        "palpation-study", len(modes) * len(delays),
        lambda progress: run_study(modes, delays, workers, progress, args.scene, args.grid),
    )  # fmt: skip
    if args.plot:
        plot_study(result.rows, args.plot, f"{args.scene}, {args.grid} x {args.grid} raster")
    return report(args, result, table(result.rows))
