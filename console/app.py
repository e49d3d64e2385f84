"""The composition root: builds the loop, the 3D console and the REST API, and owns their shutdown.

Start order: loop process first (spawned before any server thread exists), then the viser server and its
scene publisher, then the REST API. Stop order is the reverse, so nothing reads from a loop that is gone;
every port is freed and the loop process joined before :meth:`Console.stop` returns.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

from console.config import Settings
from console.net import PortBusyError, check_port_free
from console.sim.client import DEFAULT_WORLD, LoopClient


@dataclass
class Console:
    settings: Settings
    token: str
    world_kwargs: dict[str, Any] = field(default_factory=dict)
    loop: LoopClient | None = None
    viewer: Any = None
    ui: Any = None
    api: Any = None
    reconstructions: Any = None
    recorder: Any = None
    origin_policy: Any = None
    #: Who may sign in (console.auth.signin.Authenticator), and the viewer's sign-in gate.
    auth: Any = None
    signin: Any = None
    _stopped: threading.Event = field(default_factory=threading.Event)

    @property
    def viewer_url(self) -> str:
        return f"http://{_host(self.settings.host)}:{self.viewer.get_port()}"

    @property
    def signin_url(self) -> str:
        """The viewer's address that signs a browser in with the console's token (the instructor)."""
        return f"{self.viewer_url}/?token={self.token}"

    @property
    def api_url(self) -> str:
        return self.api.url

    def start(self, progress=None) -> Console:
        """Start the loop, the recorder, the viewer and the API, in that order; ``progress(text)`` is told
        each stage as it begins (the first run's compile and a busy host can make a start take a while)."""
        say = progress or (lambda _text: None)
        s = self.settings
        # Busy ports are refused up front: viser would silently move to the next free port.
        check_port_free(s.host, s.viewer_port, "viewer")
        check_port_free(s.host, s.api_port, "API")
        if s.viewer_port != 0 and s.viewer_port == s.api_port:
            raise PortBusyError(s.host, s.api_port, "API (same as the viewer)")
        self._make_auth()
        try:
            say("starting the 1 kHz loop process")
            self.loop = LoopClient(DEFAULT_WORLD, self.world_kwargs, s.loop_dt_s, s.snapshot_every_ticks)
            self.loop.start()
            if s.record:
                say("opening the session recording")
            self._start_recorder()
            say("starting the 3D viewer")
            self._start_viewer()
            say("starting the REST API")
            self._start_api()
            # Everything that lives as long as the console exists now: out of the collector's way.
            from console.api.server import freeze_startup_objects

            freeze_startup_objects()
        except BaseException:
            self.stop()
            raise
        return self

    def _start_recorder(self) -> None:
        """Record the session into ``settings.recordings_dir`` (unless ``settings.record`` is off).

        The recorder writes on its own thread, fed by the loop client's sample chunks; a directory it
        cannot write ends the recording with ``recorder.error`` (logged), never the console.
        """
        if not self.settings.record:
            return
        from console.record import Recorder

        assert self.loop is not None, "the loop starts before the recorder"
        self.recorder = Recorder(self.settings.recordings_dir, snapshot=self.loop.snapshot).start()
        self.loop.add_sample_sink(self.recorder.sink)

    def _make_auth(self) -> None:
        """The users (``settings.users_file``; the console's token is the instructor's either way) and the
        viewer's sign-in gate; a users file that cannot be read stops the start with its reason."""
        from console.auth import users as users_mod
        from console.auth.signin import Authenticator
        from console.ui.signin_gate import SignInGate

        s = self.settings
        users = users_mod.load(s.users_file) if s.users_file else None
        self.auth = Authenticator(self.token, users, open_viewing=s.open_viewing, users_file=s.users_file)
        self.signin = SignInGate(self.auth, s.viewer_port, s.api_port, s.public_api_url)

    def _start_viewer(self) -> None:
        from console.ui.console_ui import ConsoleUI
        from console.ui.origin import OriginPolicy, gated_viser_server

        s = self.settings
        # A page from any other origin open in the operator's browser must not reach the robot; a browser
        # that has not signed in sees only the sign-in form.
        self.origin_policy = OriginPolicy(s.host, s.allowed_origins)
        self.viewer = gated_viser_server(
            self.origin_policy, self.signin, host=s.host, port=s.viewer_port, label="Telesurgery console",
            verbose=False,
        )  # fmt: skip
        self.signin.set_port(self.viewer.get_port())
        if s.viewer_port != 0 and self.viewer.get_port() != s.viewer_port:
            port = self.viewer.get_port()
            raise PortBusyError(s.host, s.viewer_port, f"viewer (viser moved to {port})")
        self.ui = ConsoleUI(
            self.viewer, self.loop, rate_hz=s.scene_rate_hz, recordings_dir=s.recordings_dir,
            recorder=self.recorder,
        ).add_maps(s.maps_dir).start()  # fmt: skip

    def _start_api(self) -> None:
        from console.api.app import create_app
        from console.api.reconstruction_desk import ReconstructionDesk
        from console.api.reconstructions import ReconstructionManager
        from console.api.server import ApiServer

        s = self.settings
        assert self.loop is not None, "the loop starts before the API"
        assert self.ui is not None, "the viewer starts before the API"
        # Finished reconstructions (fulcrum frame, vertex colours) show in the 3D scene; the browser's
        # Reconstruction tab and the REST API share the one manager.
        self.reconstructions = ReconstructionManager(
            self.loop, on_surface=self.ui.show_reconstruction, spare=True
        )
        self.ui.add_reconstructions(ReconstructionDesk(self.reconstructions))
        app = create_app(
            self.loop,
            token=self.token,
            viewer_url=self.viewer_url,
            recordings_dir=s.recordings_dir,
            recorder=self.recorder,
            maps_dir=s.maps_dir,
            reconstructions=self.reconstructions,
            auth=self.auth,
            on_overlay=self.ui.show_overlay,  # a registration's targets, in the lab's and operator's views
        )
        app.state.signin_gate = self.signin  # the REST sign-in sets the viewer's session cookie
        self.api = ApiServer(app, s.host, s.api_port, avoid_cpu=getattr(self.loop, "cpu", None)).start()
        self.signin.api_port = self.api.port  # the sign-in form posts there (a port 0 asked for: this one)

    def stop(self) -> None:
        if self._stopped.is_set():
            return
        self._stopped.set()
        for part, method in (
            (self.api, "stop"),
            (self.reconstructions, "close"),
            (self.ui, "stop"),
            (self.viewer, "stop"),
            (self.recorder, "close"),
            (self.loop, "stop"),
        ):
            if part is not None:
                try:
                    getattr(part, method)()
                except Exception as exc:  # keep stopping the rest
                    print(f"warning: stopping {type(part).__name__} failed: {exc}")

    def __enter__(self) -> Console:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _host(host: str) -> str:
    return f"[{host}]" if ":" in host else host
