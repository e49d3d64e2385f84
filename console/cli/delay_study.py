"""``delay-study``: direct teleoperation against supervisory control on ``press-points``, over delay."""

from __future__ import annotations

import argparse
import json
import os
import sys

from console.cli import CliError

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
    p.add_argument("--delay-ms", default=",".join(f"{d:g}" for d in DELAYS_MS),
                   help="comma-separated one-way delays (ms)")  # fmt: skip
    p.add_argument("--modes", default=",".join(MODES), help="comma-separated modes (see above)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: the cores, at most 4)")
    p.add_argument("--plot", metavar="PNG", help="write completion time and peak force against delay")
    p.add_argument("--json", action="store_true", help="print one JSON object (rows, seconds)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from console.sim.delay_study import MODES, plot_study, run_study, table

    delays, modes = parse_cells(args, MODES)
    workers = args.workers if args.workers is not None else min(os.cpu_count() or 1, 4)
    if workers < 1:
        raise CliError("--workers must be at least 1")
    bar = tqdm(total=len(modes) * len(delays), desc="delay-study", unit="cell", file=sys.stderr,
               disable=None, leave=False)  # fmt: skip
    try:
        result = run_study(modes, delays, workers, progress=lambda done, _: bar.update(done - bar.n))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    finally:
        bar.close()
    if args.plot:
        plot_study(result.rows, args.plot)
    if args.json:
        print(json.dumps(result.to_json() | {"plot": args.plot}))
        return 0
    print(table(result.rows))
    print(f"{len(result.rows)} runs in {result.seconds:.1f} s on {result.workers} processes "
          f"({result.cpu_seconds:.0f} s of processor time)"
          + (f"; plot: {args.plot}" if args.plot else ""))  # fmt: skip
    return 0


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
