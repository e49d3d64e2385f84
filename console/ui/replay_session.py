"""One browser's replay: its clock, its banner and drawing, and the session that ties them to a recording.

:class:`ReplaySession` is what :class:`console.ui.replay.ReplayPanel` starts for the browser that opens a
recording (or for a script, with no browser): the recording's source, a :class:`ReplayClock`, and a
:class:`ReplayView` (the REPLAY banner at the top of that browser's panel, the recording's machines under
:data:`REPLAY_ROOT` in its scene, the live machines hidden there). See :mod:`console.ui.replay` for how the
panel and the publisher use them.
"""

from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
import viser

from console.record import RecordingError, ReplaySource
from console.ui.scene import FULCRUM, MASTER_BASE, MODE_LABEL, PHANTOM, WAYPOINTS, SceneFactory, hide_for

if TYPE_CHECKING:
    from console.ui.replay import ReplayPanel

SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
#: The time slider and the banner follow playback at this rate (Hz): each update is a message.
FOLLOW_RATE_HZ = 4.0
#: A replaying browser's scene draws the recording under this root.
REPLAY_ROOT = "/replay"
#: The live scene's roots a replaying browser does not show (the machines, the gizmo, the mode label, the
#: phantom and the waypoints).
LIVE_ROOTS = (FULCRUM, MASTER_BASE, MODE_LABEL, PHANTOM, WAYPOINTS)
#: Where the in-scene REPLAY label sits (world, m): above the room.
MARKER_POSITION = (0.0, 0.0, 1.62)
#: What a replaying browser is told about the controls it still has.
LIVE_CONTROLS_NOTE = (
    "*The status below and the panel's controls are the **live** loop's: they act on it while you "
    "watch the recording. The live machines and the handle gizmo are hidden here until **Live**.*"
)


def _parse_speed(label: str) -> float:
    return float(label.rstrip("x"))


class ReplayClock:
    """Where a replay is in its recording: paused or playing at a speed, stopped at the end."""

    def __init__(self, duration_s: float, dt_s: float):
        self.duration_s = float(duration_s)
        self.dt_s = float(dt_s)
        self.speed = 1.0
        self._playing = False
        self._anchor = (0.0, time.monotonic())  # (replay time, wall time) when playback last (re)started
        self._lock = threading.RLock()

    @property
    def playing(self) -> bool:
        self.position_s()  # reaching the end stops playback
        return self._playing

    def position_s(self) -> float:
        with self._lock:
            t0, wall0 = self._anchor
            t = t0 + (time.monotonic() - wall0) * self.speed if self._playing else t0
            if t >= self.duration_s:  # the end: stop there
                t = self.duration_s
                self._playing, self._anchor = False, (t, time.monotonic())
            return t

    def play(self) -> None:
        with self._lock:
            t = self.position_s()
            if t >= self.duration_s - self.dt_s:
                t = 0.0  # play again from the start
            self._anchor, self._playing = (t, time.monotonic()), True

    def pause(self) -> None:
        with self._lock:
            self._anchor, self._playing = (self.position_s(), time.monotonic()), False

    def seek(self, t_s: float) -> None:
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise ValueError(f"a replay time is a finite number of seconds, got {t_s}")
        with self._lock:
            self._anchor = (min(max(t_s, 0.0), self.duration_s), time.monotonic())

    def set_speed(self, speed: float) -> None:
        speed = float(speed)
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"a replay speed is a positive number, got {speed}")
        with self._lock:
            self._anchor, self.speed = (self.position_s(), time.monotonic()), speed


class Quiet:
    """Sets widgets from code without running their callbacks as a user's change (per thread)."""

    def __init__(self) -> None:
        self._local = threading.local()

    @property
    def on(self) -> bool:
        return getattr(self._local, "quiet", False)

    def set(self, handle, value) -> None:
        self._local.quiet = True
        try:
            handle.value = value
        finally:
            self._local.quiet = False


class ReplayView:
    """What a replaying browser sees of its session: the banner at the top of its panel, the recording's
    machines in its scene, a REPLAY label, and the live machines hidden. Built and removed as a whole."""

    def __init__(self, session: ReplaySession, draw: SceneFactory, order: float | None):
        client, source = session.client, session.source
        assert client is not None and source is not None
        self.session = session
        self.quiet = Quiet()
        gui = client.gui
        with client.atomic():
            self.folder = gui.add_folder(f"REPLAY · {source.name}", order=order)
            with self.folder:
                self.banner = gui.add_markdown(session.banner_markdown())
                self.transport = gui.add_button_group("Replay", ("Play", "Pause", "Live"))
                self.time = gui.add_slider("Time (s)", 0.0, max(round(source.duration_s, 2), 0.01), 0.01, 0.0)
                self.speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
            # Invisible client-scoped nodes shadow the live roots in this browser only (and their children:
            # the live machines, arrows, tissue and the gizmo); removing them shows the live scene again.
            self.hidden = hide_for(client, LIVE_ROOTS)
            self.scene = draw(client)
            self.marker = client.scene.add_label(
                f"{REPLAY_ROOT}/marker", f"REPLAY · {source.name}", position=MARKER_POSITION,
                anchor="bottom-center", font_screen_scale=2.2,
            )  # fmt: skip
        self._wire()

    def _wire(self) -> None:
        session = self.session

        @self.transport.on_click
        def _(event) -> None:
            {"Play": session.play, "Pause": session.pause, "Live": session.close}[event.target.value]()

        @self.time.on_update
        def _(event) -> None:
            if not self.quiet.on:
                session.seek(float(self.time.value))

        @self.speed.on_update
        def _(event) -> None:
            session.set_speed(_parse_speed(self.speed.value))

    def follow(self, t_s: float) -> None:
        """The slider and the banner at replay time ``t_s``."""
        self.quiet.set(self.time, round(t_s, 2))
        text = self.session.banner_markdown()
        if text != self.banner.content:
            self.banner.content = text

    def remove(self) -> None:
        """Take the banner, the recording's drawing and the marker away; the live roots show again."""
        self.folder.remove()
        self.scene.remove()
        self.marker.remove()
        for hidden in self.hidden:
            hidden.remove()


class ReplaySession:
    """One browser's replay (``client``; None: a script's, drawn nowhere): its recording, clock and view.

    Its Recordings-tab widgets (loading progress and replay line, the overview, the comparison's results)
    are that browser's own and last as long as the session object; the view (banner, scene) exists while a
    recording is open.
    """

    def __init__(self, panel: ReplayPanel, client: viser.ClientHandle | None):
        self.panel = panel
        self.client = client
        self.source: ReplaySource | None = None
        self.clock: ReplayClock | None = None
        self.loading: str | None = None  # what opening a recording is doing now
        self.error: str | None = None
        self.result: dict | None = None  # the last comparison
        self.compare_text = ""
        self.view: ReplayView | None = None
        self.frames = 0  # replay frames drawn (tests)
        self._lock = threading.RLock()
        self._drawn_t: float | None = None
        self._last_follow = 0.0
        self.status: viser.GuiMarkdownHandle | None = None
        self.overview: viser.GuiUplotHandle | None = None
        self.table: viser.GuiMarkdownHandle | None = None
        self.plot: viser.GuiImageHandle | None = None
        if client is not None:
            with client.atomic():
                self._add_tab_widgets(client)

    def _add_tab_widgets(self, client: viser.ClientHandle) -> None:
        gui = client.gui
        with self.panel.container:  # this browser's widgets inside the shared tab
            self.status = gui.add_markdown(self.status_markdown())
            self.overview = gui.add_uplot(
                (np.zeros(2), np.zeros(2), np.zeros(2)),
                (
                    {"label": "t (s)"},
                    {"label": "|F| tissue (N)", "stroke": "#dc1e1e"},
                    {"label": "|F| felt (N)", "stroke": "#f58c00"},
                ),
                title="Whole recording: force (N)",
                scales={"x": {"time": False}},
                aspect=2.0,
                visible=False,
            )
        with self.panel.compare_folder:
            self.table = gui.add_markdown("")
            self.plot = gui.add_image(np.zeros((2, 2, 3), np.uint8), label="Re-runs", visible=False)

    @property
    def client_id(self) -> int | None:
        return None if self.client is None else self.client.client_id

    # opening and closing ----------------------------------------------------------------------------
    def start(self, source: ReplaySource, overview: dict, note: str | None) -> None:
        """Show ``source`` from its first frame, paused (after :meth:`stop` of what was open)."""
        self.stop()
        with self._lock:
            self.source, self.clock, self.error = source, ReplayClock(source.duration_s, source.dt_s), note
            self._drawn_t = None
        if self.client is not None:
            assert self.overview is not None
            self.overview.data = (
                overview["t_s"],
                overview["environment_force_n"],
                overview["feedback_force_n"],
            )
            self.overview.visible = True
            self.view = ReplayView(self, self.panel.draw, self.panel.banner_order)
        self.update_status()

    def stop(self, error: str | None = None) -> None:
        """Back to the live loop: the view goes, the live machines show again (``error``: why)."""
        with self._lock:  # not while the publisher draws this session's frame
            view, self.view = self.view, None
            self.source = self.clock = None
            self._drawn_t = None
            if error is not None:
                self.error = error
            if view is not None:
                view.remove()
        self.update_status()
        if self.client is not None:
            self.client.flush()  # the live scene back in this browser now, not at the next send window

    def close(self) -> None:
        """Live: this browser back to the live loop."""
        self.stop()

    def remove(self) -> None:
        """The browser left: drop everything (its widgets go with its connection)."""
        with self._lock:
            self.view = None
            self.source = self.clock = None

    # the clock --------------------------------------------------------------------------------------
    def _clock(self) -> ReplayClock | None:
        with self._lock:
            return self.clock

    @property
    def playing(self) -> bool:
        clock = self._clock()
        return clock is not None and clock.playing

    def position_s(self) -> float:
        clock = self._clock()
        return 0.0 if clock is None else clock.position_s()

    def play(self) -> None:
        clock = self._clock()
        if clock is not None:
            clock.play()
            self.follow(force=True)

    def pause(self) -> None:
        clock = self._clock()
        if clock is not None:
            clock.pause()
            self.follow(force=True)

    def seek(self, t_s: float) -> None:
        clock = self._clock()
        if clock is not None:
            clock.seek(t_s)

    def set_speed(self, speed: float) -> None:
        clock = self._clock()
        if clock is not None:
            clock.set_speed(speed)

    # frames -----------------------------------------------------------------------------------------
    def frame(self) -> dict | None:
        """The replay snapshot now, or None when no recording is open."""
        with self._lock:
            source, clock = self.source, self.clock
        if source is None or clock is None:
            return None
        try:
            return source.snapshot_at(clock.position_s())
        except RecordingError as exc:  # the file changed or went away under the replay: back to live
            self.stop(f"replay stopped: {exc}")
            return None

    def draw(self) -> bool:
        """Draw the frame now in this browser if the replay moved (one atomic frame, flushed); True if it
        drew. A session without a browser draws nothing. Holds the session's lock, so "Live" from the browser
        waits for the frame instead of removing the drawing under it."""
        with self._lock:
            view, client = self.view, self.client
            if view is None or client is None:
                return False
            t = self.position_s()
            if t == self._drawn_t:
                self.follow()
                return False
            snap = self.frame()
            if snap is None:
                return False
            with client.atomic():
                view.scene.update(snap)
                self.follow()
            client.flush()
            self._drawn_t = t
            self.frames += 1
            return True

    def follow(self, force: bool = False) -> None:
        """The slider, banner and status follow playback, a few times a second."""
        now = time.monotonic()
        if not force and now - self._last_follow < 1.0 / FOLLOW_RATE_HZ:
            return
        self._last_follow = now
        view = self.view
        if view is not None:
            view.follow(self.position_s())
        self.update_status()

    # text -------------------------------------------------------------------------------------------
    def replay_line(self) -> str:
        src = self.source
        if src is None:
            return "showing the live loop"
        state = "playing" if self.playing else "paused"
        cut = " (cut short)" if src.recording.truncated else ""
        return f"replay: **{src.name}**{cut}, {state}, {self.position_s():.2f} / {src.duration_s:.2f} s"

    def banner_markdown(self) -> str:
        """``**REPLAY** · session-….mcap · t = 1.20 / 5.00 s · paused``, and what the controls act on."""
        src = self.source
        if src is None:
            return ""
        state = "playing" if self.playing else "paused"
        t = self.position_s()
        head = f"**REPLAY** · {src.name} · t = {t:.2f} / {src.duration_s:.2f} s · {state}"
        return f"{head}\n\n{LIVE_CONTROLS_NOTE}"

    def status_lines(self) -> list[str]:
        lines = [self.loading] if self.loading else []
        lines.append(self.replay_line())
        if self.error:
            lines.append(f"*{self.error}*")
        return lines

    def status_markdown(self) -> str:
        return "\n\n".join(self.status_lines())

    def update_status(self) -> None:
        if self.status is not None:
            text = self.status_markdown()
            if text != self.status.content:
                self.status.content = text

    def set_loading(self, text: str | None) -> None:
        self.loading = text
        self.update_status()

    def set_compare_text(self, text: str) -> None:
        self.compare_text = text
        if self.table is not None:
            self.table.content = text

    def show_plot(self, image: np.ndarray) -> None:
        if self.plot is not None:
            self.plot.image = image
            self.plot.visible = True
