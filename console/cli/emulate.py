"""``emulate``: a simulated device behind the UDP wire protocol (or the Raven II's ITP), own process."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading

from console.cli import CliError

HELP = """\
Run a simulated device behind a network link, in this process, at 1 kHz: the reference peer for the
console's hardware-linked mode and for anyone writing a driver (console/link/PROTOCOL.md).

  --role slave   the slave robot (servos, lead screws, hydraulics) at the console's home pose
  --role master  the master arm with a simulated hand on it (idle, or --hand circle)

With the console's protocol (default, --protocol udp) the emulator listens on --host:--port, answers every
valid command at once with one telemetry datagram, starts disabled (an ENABLE from the console makes it
track) and disables itself when commands stop for 30 ms. Then run the console against it:
  python -m console emulate --role slave --port 5005 &
  python -m console serve --slave udp://127.0.0.1:5005

With --protocol itp it speaks the Raven II's Interoperable Teleoperation Protocol: as a slave it listens
like a Raven and answers each u_struct with a v_struct; as a master it SENDS u_structs to --host:--port
(where the console listens with --master itp://HOST:PORT) and renders the v_struct forces.

Binds 127.0.0.1 unless --host says otherwise. Ctrl-C stops it cleanly (with --stats, a last summary).
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "emulate",
        help="run a simulated master or slave behind the UDP link, in its own process",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--role", required=True, choices=("slave", "master"), help="which device to emulate")
    p.add_argument("--port", type=int, required=True, help="UDP port to listen on (itp master: to send to)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (itp master: to send to); 127.0.0.1")
    p.add_argument(
        "--protocol", default="udp", choices=("udp", "itp"), help="udp: the console's protocol (default); itp"
    )
    p.add_argument(
        "--hand", default="idle", choices=("idle", "circle"), help="master: the simulated hand (default idle)"
    )
    p.add_argument("--arm", type=int, default=0, choices=(0, 1), help="itp: which arm's fields to use (0)")
    p.add_argument(
        "--state-file",
        metavar="PATH",
        help="slave (udp): keep the arm's measured actuators in PATH and start from it, like an absolute "
        "encoder: a restarted emulator starts where the arm stood",
    )
    p.add_argument(
        "--duration-s", type=float, help="stop after this many seconds (default: run until Ctrl-C)"
    )
    p.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="run under SCHED_FIFO (Linux, needs CAP_SYS_NICE), as a device's servo loop would and as the "
        "console's loop does (default; at normal priority a busy host starves it and its watchdog trips); "
        "falls back to normal scheduling with a note. --no-realtime: normal scheduling",
    )
    p.add_argument(
        "--key-file",
        metavar="PATH",
        help="udp: the link's shared key (hex digits or raw bytes, at least 16): every datagram is then "
        "authenticated (HMAC-SHA256) and one without a valid tag is dropped; give the console the same key "
        "with --slave udp://HOST:PORT?key_file=PATH",
    )
    p.add_argument("--stats", action="store_true", help="print a JSON line of counters every --stats-every-s")
    p.add_argument("--stats-every-s", type=float, default=5.0, help="seconds between --stats lines (5)")
    p.set_defaults(func=run)


def build(args: argparse.Namespace):
    """The emulator object for the parsed arguments (tests build it in-process the same way)."""
    key = None
    if getattr(args, "key_file", None):
        if args.protocol != "udp":
            raise CliError("--key-file applies to the udp protocol (the ITP has no authentication)")
        from console.link.wire import load_key

        try:
            key = load_key(args.key_file)
        except ValueError as exc:
            raise CliError(f"--key-file: {exc}") from None
    if args.protocol == "udp":
        from console.link.emulator import EmulatedMaster, EmulatedSlave, EmulatorServer

        device: EmulatedSlave | EmulatedMaster
        if args.role == "slave":
            device = EmulatedSlave(state_file=args.state_file)
        else:
            device = EmulatedMaster(hand=args.hand)
        return EmulatorServer(device, args.host, args.port, key=key)
    if args.state_file:
        raise CliError("--state-file applies to the udp slave only")
    from console.link.itp_emulator import ItpMasterEmulator, ItpSlaveEmulator

    if args.role == "slave":
        return ItpSlaveEmulator(args.host, args.port, arm=args.arm)
    return ItpMasterEmulator(args.host, args.port, hand=args.hand, arm=args.arm)


#: SCHED_FIFO priority of --realtime: above normal tasks, below the kernel's own threads (50).
REALTIME_PRIORITY = 20


def _realtime() -> str:
    """Real-time scheduling for this process if allowed; which scheduling it got, for the banner."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
        return f"SCHED_FIFO {REALTIME_PRIORITY}"
    except (AttributeError, OSError):  # not Linux, or no permission
        return "normal (SCHED_FIFO not permitted)"


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.port <= 65535:
        raise CliError(f"--port must be in 1..65535, got {args.port}")
    if args.duration_s is not None and args.duration_s <= 0:
        raise CliError("--duration-s must be positive")
    if args.stats_every_s <= 0:
        raise CliError("--stats-every-s must be positive")
    try:
        emulator = build(args)
    except OSError as exc:
        raise CliError(f"cannot open UDP {args.host}:{args.port}: {exc.strerror or exc}") from None
    sched = _realtime() if args.realtime else "normal"
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    host, port = emulator.address
    verb = "sending to" if (args.protocol, args.role) == ("itp", "master") else "listening on"
    print(f"emulated {args.role} ({args.protocol}) {verb} {args.host}:{args.port} (local {host}:{port}, "
          f"{sched} scheduling); Ctrl-C to stop.", flush=True)  # fmt: skip

    def report(summary: dict) -> None:
        print(json.dumps(summary), flush=True)

    emulator.serve(stop, args.duration_s, report if args.stats else None, args.stats_every_s)
    if args.stats:
        report(emulator.summary())
    print("stopped.", file=sys.stderr, flush=True)
    return 0
