"""``compare``: re-run a recorded operator motion through controllers and delays and compare the metrics."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from console.cli import CliError
from console.teleop.channel import MAX_DELAY_MS

HELP = """\
Take the operator's intended motion from a recording (made by `serve`) and run it again, headless, through
every controller at every delay; print the report's task metrics side by side with the recorded session:
completion time, peak force, sum of squared forces, errors, tracking and force RMS, passivity energy.

RECORDING is a path, or the id of a recording in --recordings-dir. Each pair starts from the session's
initial config (tissue, scale, safety, seed) with its own controller (default gains; the recorded gains for
the recorded controller) and the same one-way delay both ways. Controllers take "+tdpa" for the passivity
layer (e.g. wave+tdpa). The same recording and arguments give the same numbers.

Examples:
  python -m console compare recordings/session-20250101T120000Z.mcap --controllers pd,kff --delay-ms 0,100
  python -m console compare session-20250101T120000Z.mcap --controllers pd,peff,kff,wave \\
      --delay-ms 0,50,200 --plot compare.png --json > compare.json
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "compare",
        help="re-run a recorded motion through controllers and delays and compare them",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("recording", metavar="RECORDING", help="recording file (.mcap) or its id")
    p.add_argument(
        "--controllers", default="pd,peff,kff,wave", help="comma-separated (default pd,peff,kff,wave)"
    )
    p.add_argument("--delay-ms", default="0", help="comma-separated one-way delays in ms (default 0)")
    p.add_argument(
        "--recordings-dir", default="recordings", help="where ids are looked up (default recordings/)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the re-runs (jitter, loss); default 0")
    p.add_argument("--duration-s", type=float, default=None, help="compare only the first seconds")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default: one per core)")
    p.add_argument("--plot", metavar="OUT.png", default=None, help="write overlaid plots (PNG) here")
    p.add_argument("--json", action="store_true", help="print one JSON object (with the plot traces)")
    p.set_defaults(func=run)


def _list(text: str, what: str) -> list[str]:
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise CliError(f"--{what} is empty")
    return items


def _delays(text: str) -> list[float]:
    out = []
    for item in _list(text, "delay-ms"):
        try:
            d = float(item)
        except ValueError:
            raise CliError(f"--delay-ms: {item!r} is not a number") from None
        if not (math.isfinite(d) and 0.0 <= d <= MAX_DELAY_MS):
            raise CliError(f"--delay-ms: {item} is outside [0, {MAX_DELAY_MS}] ms")
        out.append(d)
    return out


def _resolve(recording: str, directory: str) -> Path:
    path = Path(recording)
    if path.exists() or os.sep in recording or "/" in recording:
        return path
    candidate = Path(directory) / recording
    return candidate if candidate.exists() else path


def run(args: argparse.Namespace) -> int:
    from console.record import RecordingError, compare, format_table, plot_comparison, read_recording
    from console.record.channels import finite
    from console.record.rerun import check_controller

    controllers = _list(args.controllers, "controllers")
    for name in controllers:
        try:
            check_controller(name)
        except ValueError as exc:
            raise CliError(str(exc)) from None
    delays = _delays(args.delay_ms)
    if args.duration_s is not None and not (math.isfinite(args.duration_s) and args.duration_s > 0):
        raise CliError("--duration-s must be positive")
    if args.workers is not None and args.workers < 1:
        raise CliError("--workers must be at least 1")
    path = _resolve(args.recording, args.recordings_dir)
    try:
        rec = read_recording(path)
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    if rec.n == 0:
        raise CliError(f"{path}: the recording holds no samples")
    if rec.note:
        print(f"warning: {path}: {rec.note}", file=sys.stderr)
    pairs = len(controllers) * len(delays)
    workers = args.workers or min(os.cpu_count() or 1, pairs)
    span = min(rec.duration_s, args.duration_s or rec.duration_s)
    bar = _Bar(f"{pairs} re-runs of {span:.1f} s")
    try:
        result = compare(
            rec,
            controllers,
            delays,
            seed=args.seed,
            workers=workers,
            progress=bar,
            duration_s=args.duration_s,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None
    finally:
        bar.close()
    if args.plot:
        try:
            result["plot"] = str(plot_comparison(result, args.plot))
        except OSError as exc:
            raise CliError(f"--plot {args.plot}: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(finite(result), allow_nan=False))
    else:
        cut = " (cut short: not closed cleanly)" if rec.truncated else ""
        print(f"{path}: {result['samples']} samples ({result['duration_s']:.2f} s) compared{cut}")
        print(format_table(result))
        if args.plot:
            print(f"plot: {result['plot']}")
    failed = [r for r in result["runs"] if r["metrics"] is None]
    for r in failed:
        print(
            f"error: the re-run of {r['controller']} at {r['delay_ms']:g} ms failed: {r['error']}",
            file=sys.stderr,
        )
    return 1 if failed else 0


class _Bar:
    """tqdm on stderr (stdout stays pure JSON); silent when stderr is not a terminal."""

    def __init__(self, desc: str):
        from tqdm import tqdm

        self.bar = tqdm(total=100, desc=desc, unit="%", file=sys.stderr, disable=None, leave=False)

    def __call__(self, fraction: float) -> None:
        n = round(100 * min(max(fraction, 0.0), 1.0))
        if n != self.bar.n:
            self.bar.n = n
            self.bar.refresh()

    def close(self) -> None:
        self.bar.close()
