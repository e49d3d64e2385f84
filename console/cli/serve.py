"""``serve``: the browser console (viser scene + REST API) around the real-time loop."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from console.cli import CliError

HELP = """\
Start the console: the 1 kHz master-slave loop in its own process (the simulated workstation with a
tissue patch and the default controller), the 3D scene in the browser and the REST API beside it.

Open the viewer URL it prints in a browser: drag the gizmo on the master handle to operate, choose the
controller, gains and delay in the side panel. Script it over REST with the printed token:
  curl -H "Authorization: Bearer $TOKEN" http://127.0.0.1:8000/api/state
Drive real devices (or emulated ones in another process) with --slave/--master udp://HOST:PORT, or speak
the Raven II's ITP with itp://HOST:PORT; a lost link holds the slave until Enable (console/link/PROTOCOL.md).
Set CONSOLE_TOKEN to choose the token. Ctrl-C stops everything cleanly.

Signing in: a browser sees only a sign-in form until it signs in. The address serve prints
(/?token=...) signs in with the console's token, as the instructor. With --users users.toml (written by
python -m console users add NAME --role observer|operator|instructor) people sign in with their user
and passphrase, and scripts use each user's REST token: observers watch (and may e-stop), operators move
the master and the camera while they hold the control lease (the Control box, POST /api/lease),
instructors do everything, including configuration and taking or giving the lease. --open-viewing lets
browsers that have not signed in watch as guests (they see everything and may do nothing, not even the
e-stop; /signin is the form).

Binds 127.0.0.1 unless --host says otherwise; a --host other than loopback refuses to start without a
users file or CONSOLE_TOKEN (a printed random token would be the only key to a robot on the network).
viser serves plain HTTP and WebSocket: beyond one machine put both ports behind a TLS proxy
(docs/deployment.md; --public-api-url tells the sign-in form where the API is then). The viewer's
websocket accepts browser pages only from its own address (127.0.0.1, localhost, [::1] or the --host
address, on --port): a page from any other site open in the same browser cannot drive the robot. Reaching
it under another name (a proxy, a host name) needs --allow-origin https://NAME:PORT (repeatable, or
CONSOLE_ALLOWED_ORIGINS=comma,separated).

The loop asks for real-time scheduling (CONSOLE_LOOP_SCHEDULER=fifo|nice|normal, default fifo, which needs
root or CAP_SYS_NICE) and, with two CPUs or more, a CPU of its own that the API keeps off
(CONSOLE_LOOP_CPU=auto|off|N, default auto); GET /api/state reports both under "loop".
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "serve",
        help="start the 3D console and REST API",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="viewer (viser) port (default 8080)")
    p.add_argument("--api-port", type=int, default=8000, help="REST API port (default 8000)")
    p.add_argument(
        "--slave",
        default="sim",
        metavar="URL",
        help="slave device: sim (default), udp://HOST:PORT[?key_file=PATH] (the console's protocol, e.g. "
        "python -m console emulate --role slave; with a key file shared with the device every datagram is "
        "authenticated) or itp://HOST:PORT (the console as a Raven II ITP master)",
    )
    p.add_argument(
        "--master",
        default="sim",
        metavar="URL",
        help="master device: sim (default), udp://HOST:PORT, or itp://HOST:PORT (the console as an ITP "
        "slave, listening on HOST:PORT)",
    )
    p.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="a browser origin (http(s)://HOST[:PORT]) besides the viewer's own that may open the viewer "
        "(repeatable; also CONSOLE_ALLOWED_ORIGINS)",
    )
    p.add_argument(
        "--users", default=None, metavar="FILE",
        help="users file: who may sign in, with which role (python -m console users add ...; also "
        "CONSOLE_USERS)",
    )  # fmt: skip
    p.add_argument(
        "--open-viewing",
        action="store_true",
        help="browsers that have not signed in may watch as guests (no commands, not even the e-stop; "
        "they sign in at /signin)",
    )
    p.add_argument(
        "--public-api-url", default=None, metavar="URL",
        help="the REST API as browsers reach it, e.g. https://NAME:8443 behind a proxy (the sign-in form)",
    )  # fmt: skip
    p.add_argument("--no-record", action="store_true", help="do not record the session")
    p.add_argument("--recordings-dir", default="recordings", help="where recordings go (default recordings/)")
    p.add_argument("--maps-dir", default="maps", help="where maps run from the REST API go (default maps/)")
    p.set_defaults(func=run)


def _check_udp_free(host: str, port: int, what: str) -> None:
    """The console listens there as an ITP slave: a busy or foreign address is an error before the loop
    process starts, not a loop that dies at once."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((socket.gethostbyname(host), port))
        except OSError as exc:
            raise CliError(f"{what}: cannot listen on UDP {host}:{port}: {exc.strerror or exc}") from None


def _allowed_origins(flags: list[str]) -> tuple[str, ...]:
    import os

    from console.ui.origin import normalize_origin

    env = [o for o in os.environ.get("CONSOLE_ALLOWED_ORIGINS", "").split(",") if o.strip()]
    out = []
    for origin in [*flags, *env]:
        try:
            out.append(normalize_origin(origin))
        except ValueError as exc:
            raise CliError(f"--allow-origin: {exc}") from None
    return tuple(out)


def _refuse_if_exposed(host: str, users_file: str | None) -> None:
    """A non-loopback --host needs a users file or a token chosen ahead (CONSOLE_TOKEN): the console would
    otherwise be reachable from the network with a freshly printed token as its only key."""
    import os

    from console.api.deps import TOKEN_ENV
    from console.ui.origin import is_loopback

    if is_loopback(host) or users_file or os.environ.get(TOKEN_ENV, "").strip():
        return
    raise CliError(
        f"--host {host} is not a loopback address: give a users file (--users users.toml, from python -m "
        f"console users add NAME --role ROLE) or set {TOKEN_ENV}, so that who may drive the robot is chosen "
        "ahead; and put the ports behind a TLS proxy (docs/deployment.md)"
    )


def run(args: argparse.Namespace) -> int:
    from console.api.deps import resolve_token
    from console.app import Console
    from console.config import Settings

    for name in ("port", "api_port"):
        value = getattr(args, name)
        if not 0 <= value <= 65535:
            raise CliError(f"--{name.replace('_', '-')} must be in 0..65535, got {value}")
    from console.link import parse_link_url

    for role in ("slave", "master"):
        try:
            url = parse_link_url(getattr(args, role))
        except ValueError as exc:
            raise CliError(f"--{role}: {exc}") from None
        if role == "master" and url.scheme == "itp":
            _check_udp_free(url.host, url.port, f"--master {url}")
    origins = _allowed_origins(args.allow_origin)
    import os

    users_file = args.users or os.environ.get("CONSOLE_USERS") or None
    _refuse_if_exposed(args.host, users_file)
    if users_file:
        from console.auth.users import UsersFileError, load

        try:
            load(users_file)
        except UsersFileError as exc:
            raise CliError(str(exc)) from None
    settings = Settings(
        users_file=users_file,
        open_viewing=args.open_viewing,
        public_api_url=args.public_api_url,
        allowed_origins=origins,
        host=args.host,
        viewer_port=args.port,
        api_port=args.api_port,
        record=not args.no_record,
        recordings_dir=args.recordings_dir,
        maps_dir=args.maps_dir,
        slave_link=args.slave,
        master_link=args.master,
    )
    world_kwargs = {"slave_link": settings.slave_link, "master_link": settings.master_link}
    console = Console(settings, token=resolve_token(), world_kwargs=world_kwargs)
    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    t0 = time.monotonic()

    def stage(text: str) -> None:
        print(f"[{time.monotonic() - t0:5.1f} s] {text}...", file=sys.stderr, flush=True)

    try:
        console.start(progress=stage)
    except OSError as exc:
        raise CliError(str(exc)) from None
    try:
        print(f"3D console:  {console.signin_url}", flush=True)
        print(f"             (signs this browser in as the instructor; {console.viewer_url} asks to sign in)",
              flush=True)  # fmt: skip
        print(f"             (a browser without a GPU: {console.viewer_url.rstrip('/')}/?fixedDpr=0.5 draws"
              " fewer pixels, at about 2.5x the frame rate)", flush=True)  # fmt: skip
        print(f"REST API:    {console.api_url}/api  (docs: {console.api_url}/docs)", flush=True)
        print(f"API token:   {console.token}", flush=True)
        rec = console.recorder
        if rec is not None:
            state = f"error: {rec.error}" if rec.error else str(rec.path)
            print(f"Recording:   {state}", flush=True)
        else:
            print("Recording:   off (--no-record)", flush=True)
        print("Ctrl-C to stop.", flush=True)
        assert console.loop is not None, "a started console has its loop"
        while not stop.wait(0.2):
            if not console.loop.alive:
                print("error: the loop process died", file=sys.stderr)
                return 1
    finally:
        console.stop()
        print("stopped.", flush=True)
    return 0
