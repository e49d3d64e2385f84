"""``delay-study``: direct teleoperation against supervisory control on ``press-points``, over delay."""

from __future__ import annotations

import argparse

from console.cli.studies import add_cell_arguments, parse_cells, report, run_with_bar, workers_of

HELP = """\
Compare direct teleoperation and supervisory control as the delay grows, on the press-points task: reach
three points of the tissue, press each to 2 N, hold 0.5 s (see `python -m console experiment --help`).

Modes (--modes, comma-separated):
  direct kff       KFF through the delayed loop, by a scripted move-and-wait operator (Ferrell 1965):
                   it moves part of the way at 20 mm/s, waits a round trip for the console's
                   confirmation, looks at the delayed video, corrects; presses by the force it feels
  direct kff_rsc   the same with remote site compliance on the slave
  direct wave      the same through wave variables (b from the controller's defaults)
  supervisory      the three points as one plan: sent through the forward delay, run by the slave

Each cell is one headless run at 1 kHz; the delays are one way, in both directions. Columns:
completion time (until the master knows the task is done, round trips included), peak contact force,
time the contact force spent above the safety bound f_max_n (5 N), path error (tool tip off the straight
segments between the points, while moving between them). A run that does not finish within its cap
(30 s plus 20 round trips) shows "> cap (not done)".

The cells run in --workers processes (default: the cores), the longest first; expect about two minutes
for the full table on two cores.

Examples:
  python -m console delay-study --plot study.png
  python -m console delay-study --delay-ms 0,500 --modes supervisory,"direct kff" --json
"""


def register(subparsers) -> None:
    from console.sim.delay_study import DELAYS_MS, MODES

    p = subparsers.add_parser(
        "delay-study", help="direct teleoperation against supervisory control over delay (press-points)",
        description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    add_cell_arguments(p, DELAYS_MS, tuple(MODES), "write completion time and peak force against delay")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from console.sim.delay_study import MODES, plot_study, run_study, table

    delays, modes = parse_cells(args, MODES)
    workers = workers_of(args)
    result = run_with_bar(
        "delay-study", len(modes) * len(delays), lambda progress: run_study(modes, delays, workers, progress)
    )
    if args.plot:
        plot_study(result.rows, args.plot)
    return report(args, result, table(result.rows), f" ({result.cpu_seconds:.0f} s of processor time)")
