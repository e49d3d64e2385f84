"""``sweep``: batched 1-DOF comparison of controllers over delays and tissue stiffnesses."""

from __future__ import annotations

import argparse
import json
import sys

from console.cli import CliError

HELP = """\
Compare teleoperation controllers on the report's 1-DOF approach-and-contact task over a grid of one-way
delays and tissue stiffnesses. Each controller's whole grid is one batched simulation (numpy batch axis),
so a few hundred configurations take about a second. Prints a table (or --json), and --plot writes a PNG of
peak contact force against delay (crosses mark configurations that are not stable).

Stability is measured as growth: once the hand holds still and the delay's round trip has passed, the
envelope of the slave's motion is fit by A e^(lambda t) over 0.5 s windows; the table's "growth 1/s" is
lambda. Stable means the motion dies out (lambda < -0.05/s, or already at rest); a growing oscillation and
a sustained one (a bouncing limit cycle) are not. Long delays need a long enough --duration-s to see two
windows after the round trip (else "n/a", not stable).

Example:
  python -m console sweep --controllers pd,kff,kff_rsc,wave --delay-ms 0,5,10,20,50,100 \\
      --stiffness 500,2000,10000 --plot sweep.png
"""


def _floats(text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CliError(f"--{what} takes comma-separated numbers, got {text!r}") from None
    if not values:
        raise CliError(f"--{what} needs at least one value")
    return values


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="compare controllers over delays and stiffnesses (batched 1-DOF)", description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    p.add_argument("--controllers", default="pd,kff,kff_rsc,wave", help="comma-separated controller names")
    p.add_argument("--delay-ms", default="0,5,10,20,50,100", help="comma-separated one-way delays (ms)")
    p.add_argument("--stiffness", default="500,2000,10000", help="comma-separated tissue stiffness (N/m)")
    p.add_argument("--duration-s", type=float, default=4.0, help="length of each run (s)")
    p.add_argument("--plot", metavar="PNG", help="write a plot of peak force against delay")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from console.sim.sweep import plot_sweep, run_sweep
    from console.teleop.controllers import CONTROLLERS

    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    for name in names:
        base = name.removesuffix("+tdpa")
        if base not in CONTROLLERS:
            raise CliError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)} (optionally +tdpa)")
    delays = _floats(args.delay_ms, "delay-ms")
    ks = _floats(args.stiffness, "stiffness")
    bar = tqdm(total=len(names), desc="sweep", unit="controller", file=sys.stderr, disable=None, leave=False)
    try:
        result = run_sweep(names, delays, ks, duration_s=args.duration_s,
                           progress=lambda f: bar.update(round(f * len(names)) - bar.n))  # fmt: skip
    except ValueError as exc:
        raise CliError(str(exc)) from None
    finally:
        bar.close()
    if args.plot:
        plot_sweep(result, args.plot)
    rows = result.rows()
    if args.json:
        print(json.dumps({"rows": rows, "seconds": result.seconds, "plot": args.plot}))
        return 0
    print(f"{'controller':<24} {'delay ms':>8} {'k N/m':>8} {'peak N':>9} {'final N':>8} {'growth 1/s':>10} "
          f"{'stable':>6}")  # fmt: skip
    for r in rows:
        stable = "yes" if r["stable"] else "NO"
        g = r["growth_rate_per_s"]
        growth = "settled" if g is None and r["stable"] else ("n/a" if g is None else f"{g:+.3f}")
        print(f"{r['controller']:<24} {r['delay_ms']:>8g} {r['stiffness_n_per_m']:>8g} "
              f"{r['peak_force_n']:>9.3g} {r['final_force_n']:>8.3g} {growth:>10} {stable:>6}")  # fmt: skip
    n = len(rows)
    print(f"{n} configurations in {result.seconds:.2f} s" + (f"; plot: {args.plot}" if args.plot else ""))
    return 0
