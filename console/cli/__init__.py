"""Command-line interface: ``python -m console SUBCOMMAND``.

Each subcommand lives in its own module (``delay-study`` in ``delay_study.py``) with
``register(subparsers)``; the module sets ``func`` on its parser, which receives the parsed arguments and
returns the process exit code.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from console import __version__

#: Subcommand modules, in the order ``--help`` lists them.
SUBCOMMANDS = (
    "serve",
    "users",
    "experiment",
    "sweep",
    "delay-study",
    "palpation-study",
    "map",
    "compare",
    "reconstruct",
    "register",
    "bench",
    "emulate",
    "assets",
)

DESCRIPTION = """\
Teleoperation console for laparoscopic telesurgery research (the Berkeley/UCSF workstation of
Cavusoglu 1997): simulate the master-slave loop under delay, compare controllers, bound forces, reconstruct
tissue surfaces, and watch it all in the browser.

first steps:
  python -m console serve                     start the 3D console in the browser (http://127.0.0.1:8080)
  python -m console experiment --help         run a scripted task headless and print its metrics
  python -m console bench                     measure the speed targets on this machine
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m console",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    import importlib

    for name in SUBCOMMANDS:
        importlib.import_module(f"console.cli.{name.replace('-', '_')}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


class CliError(Exception):
    """A user-facing error: printed as ``error: ...`` with exit code 2, no traceback."""
