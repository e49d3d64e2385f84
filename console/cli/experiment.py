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
  palpate         raster palpation of a tissue patch (--scene) with a tactile array on the tool: 25
                  presses, the stiffness map from the taxels, the stiffest spot as the inclusion found
                  (localization_error_mm, completion_time_s, peak_force_n, presses)
  press-points    reach three points of the tissue, press each to 2 N and hold 0.5 s, then the next:
                  --mode direct: teleoperation through --controller by a move-and-wait operator (moves
                  part of the way, waits a round trip for the confirmation, corrects; presses by the
                  delayed force it feels); --mode supervisory: the three points as one plan the slave
                  runs. Metrics: completion_time_s (until the master knows the task is done),
                  peak_force_n, time_over_bound_s (contact force above the safety bound f_max_n),
                  path_error_mm (tool tip off the straight segments between the points).
                  --duration-s caps the run (default 30 s plus 20 round trips)

The same seed gives the same numbers. Delays are one-way per direction, in milliseconds.
Every 6-DOF task also reports the robot-held scope: tool_in_view_fraction (how often the instrument tip
was inside the circular field of view) and camera_pointing_error_deg (mean angle from the optical axis to
the tip, or to the look-at point; _max_deg its largest), at the camera's 100 Hz.

Camera:
  --camera fixed|follow   fixed: the scope holds its home pose; follow: it re-centres the tip once it is
                          more than the dead zone (12 degrees) off the axis, at the arm's joint speeds,
                          tracking the tip as its video shows it (--video-latency-ms old)
  --mapping-frame scope   map the hand in the scope's view (hand right = tool right on the screen)
                          instead of the lab's fixed registration

Examples:
  python -m console experiment --task pointing --controller wave --delay-ms 100 --json
  python -m console experiment --task approach --json
  python -m console experiment --task constant-force --controller kff --gain kf=0.5 --delay-ms 50
  python -m console experiment --task pointing --camera follow --video-latency-ms 100 --json
  python -m console experiment --task palpate --scene single-inclusion --delay-ms 100 --json
  python -m console experiment --task press-points --mode supervisory --delay-ms 500 --json
  python -m console experiment --task press-points --mode direct --controller kff --delay-ms 500 --json
"""

#: Camera modes a scripted run can use (clutch needs a pedal and look_at a point: the REST API has both).
CAMERA_MODES = ("fixed", "follow")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="run a scripted task headless and print its metrics",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--task",
        required=True,
        help="pointing, constant-force, approach, contact-sine, palpate or press-points",
    )
    p.add_argument(
        "--scene",
        default="single-inclusion",
        help="palpate's tissue: uniform, single-inclusion, two-inclusions, vessel or random (--seed)",
    )
    p.add_argument(
        "--mode", default="direct", choices=("direct", "supervisory"),
        help="press-points: teleoperate (direct, default) or send one plan (supervisory)",
    )  # fmt: skip
    p.add_argument("--controller", default=None, help="teleoperation controller (see --list-controllers)")
    p.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay, both directions (ms)")
    p.add_argument(
        "--gain", action="append", default=[], metavar="NAME=VALUE", help="set one gain (repeatable)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (jitter, loss, noise)")
    p.add_argument("--duration-s", type=float, default=None, help="override the task's duration")
    p.add_argument("--camera", default="fixed", choices=CAMERA_MODES, help="camera mode (default fixed)")
    p.add_argument(
        "--video-latency-ms", type=float, default=0.0,
        help="camera-to-display latency (ms, 0-500): follow mode tracks the tip this late",
    )  # fmt: skip
    p.add_argument(
        "--mapping-frame", default="lab", choices=("lab", "scope"), help="frame the hand is mapped in"
    )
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
    if args.task not in (*experiment.TASKS, "palpate"):
        raise CliError(f"unknown task {args.task!r}; valid: {', '.join(experiment.TASKS)}, palpate")
    if args.mode != "direct" and args.task != "press-points":
        raise CliError(f"--mode {args.mode} is for --task press-points; {args.task} is direct teleoperation")
    if not (math.isfinite(args.delay_ms) and args.delay_ms >= 0.0):
        raise CliError(f"--delay-ms must be a finite number >= 0, got {args.delay_ms:g}")
    gains = parse_gains(args.gain)
    progress = _progress_bar(args.json)
    try:
        result = _palpate(args, progress) if args.task == "palpate" else experiment.run_experiment(
            args.task,
            args.controller,
            args.delay_ms,
            gains,
            args.seed,
            duration_s=args.duration_s,
            progress=progress,
            config_patch={"camera": {"mode": args.camera, "video_latency_ms": args.video_latency_ms,
                                     "mapping_frame": args.mapping_frame}},
            mode=args.mode,
        )  # fmt: skip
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


def _palpate(args: argparse.Namespace, progress) -> dict:
    from console.plant.palpation import SCENES
    from console.sim.palpate import run_palpation

    if args.scene not in SCENES:
        raise CliError(f"unknown scene {args.scene!r}; valid: {', '.join(SCENES)}")
    if args.gain:
        raise CliError("palpate runs the controller's default gains: --gain is not taken")
    return run_palpation(args.scene, args.controller, args.delay_ms, args.seed, progress)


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
