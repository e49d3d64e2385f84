"""``experiment``: a scripted task run headless, its metrics printed as one JSON object."""

from __future__ import annotations

import argparse
import json
import math
import sys

from console.cli import CliError

HELP = """\
Run a scripted teleoperation task headless, as fast as the machine allows, and print its metrics.

Tasks:
  pointing        free-space pointing: the operator moves the handle to targets and holds
  constant-force  press on the tissue and hold a target force
  approach        approach a stiff wall and make contact (report 6.2.3: m = 1 kg, tau_m = 80 N,
                  k = 1e4 N/m, F in [0.5, 50] N, from 0.5 m at 5 m/s), with the force-bounding layer
  contact-sine    PD tracking of a sinusoid in contact, force held in [F_min, F_max] (report fig. 6.3)

The same seed gives the same numbers. Delays are one-way per direction, in milliseconds.
Examples:
  python -m console experiment --task pointing --controller wave --delay-ms 100 --json
  python -m console experiment --task approach --json
  python -m console experiment --task constant-force --controller kff --gain kf=0.5 --delay-ms 50
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="run a scripted task headless and print its metrics",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--task", required=True, help="pointing, constant-force, approach or contact-sine")
    p.add_argument("--controller", default=None, help="teleoperation controller (see --list-controllers)")
    p.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay, both directions (ms)")
    p.add_argument(
        "--gain", action="append", default=[], metavar="NAME=VALUE", help="set one gain (repeatable)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (jitter, loss, noise)")
    p.add_argument("--duration-s", type=float, default=None, help="override the task's duration")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.add_argument("--list-controllers", action="store_true", help="list controllers and their gains")
    p.set_defaults(func=run)


def parse_gains(items: list[str]) -> dict[str, float]:
    gains: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise CliError(f"--gain takes NAME=VALUE, got {item!r}")
        try:
            x = float(value)
        except ValueError:
            raise CliError(f"--gain {name}: {value!r} is not a number") from None
        if not math.isfinite(x):
            raise CliError(f"--gain {name}: must be finite")
        gains[name] = x
    return gains


def run(args: argparse.Namespace) -> int:
    from console.sim import experiment

    if args.list_controllers:
        from console.sim.liveconfig import controller_specs

        for name, ctrl in controller_specs().items():
            described = ", ".join(
                f"{g.name} [{g.min:g}, {g.max:g}] {g.unit} (default {g.default:g})" for g in ctrl.gains_schema
            )
            print(f"{name}: {described}")
        return 0
    if args.task not in experiment.TASKS:
        raise CliError(f"unknown task {args.task!r}; valid: {', '.join(experiment.TASKS)}")
    gains = parse_gains(args.gain)
    progress = _progress_bar(args.json)
    try:
        result = experiment.run_experiment(
            args.task,
            args.controller,
            args.delay_ms,
            gains,
            args.seed,
            duration_s=args.duration_s,
            progress=progress,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None
    finally:
        progress.close()
    if args.json:
        print(json.dumps(result))
    else:
        width = max(len(k) for k in result)
        for key, value in result.items():
            print(f"{key:<{width}}  {value}")
    return 0


class _progress_bar:
    """A tqdm bar on stderr (so stdout stays pure JSON), silent when stderr is not a terminal."""

    def __init__(self, quiet: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=100, desc="experiment", unit="%", file=sys.stderr, disable=None, leave=False)

    def __call__(self, fraction: float) -> None:
        self.bar.n = round(100 * min(max(fraction, 0.0), 1.0))
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()
