"""``bench``: measure the console's speed targets on this machine."""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import json
import sys

HELP = """\
Measure the console's speed targets on this machine and print a table: value, target, met or not.
Rows come from each area (kinematics, loop, streaming, REST, vision, link, recording). Use --only to pick
rows by a glob on their names, --list to see them, --json for a machine-readable result. Exit code 0 when
every measured row meets its target, 1 otherwise. Close other heavy programs first: two cores are assumed.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="measure speed targets and print a table",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument(
        "--only",
        metavar="GLOB",
        action="append",
        default=[],
        help="only rows whose name or group matches GLOB (repeatable), e.g. --only 'kinematics*'",
    )
    p.add_argument("--list", action="store_true", help="list the rows and exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from console import bench

    rows = bench.rows()
    if args.only:
        rows = [
            r
            for r in rows
            if any(fnmatch.fnmatch(r.name, g) or fnmatch.fnmatch(r.group, g) for g in args.only)
        ]
    if args.list:
        for r in rows:
            print(f"{r.group:<12} {r.name}  ({r.op} {r.target:g} {r.unit})")
        return 0
    if not rows:
        print("error: no benchmark row matches", file=sys.stderr)
        return 2
    results = []
    for r in tqdm(rows, desc="bench", unit="row", file=sys.stderr, disable=None, leave=False):
        # Servers started by a row (viser prints a banner) must not mix into the table or the JSON.
        with contextlib.redirect_stdout(sys.stderr):
            results.append(bench.measure(r))
    if args.json:
        print(
            json.dumps(
                {"rows": [res.__dict__ for res in results], "all_met": all(res.met for res in results)},
                indent=2,
            )
        )
    else:
        print(format_table(results))
    return 0 if all(res.met for res in results) else 1


def format_table(results) -> str:
    lines = ["| group | benchmark | value | target | met |", "|---|---|---|---|---|"]
    for res in results:
        value = f"error: {res.error}" if res.error else f"{res.value:.4g} {res.unit}"
        lines.append(
            f"| {res.group} | {res.name} | {value} | {res.op} {res.target:g} {res.unit} | "
            f"{'yes' if res.met else 'NO'} |"
        )
    return "\n".join(lines)
