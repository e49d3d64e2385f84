"""Recordings in the browser: the record switch, the list of recordings, and replay in the browser that
opened it.

:class:`ReplayPanel` builds the Recordings tab on a server it is given (inside ``container``): the record
switch, the list with Refresh, Open and Delete, and the comparison's inputs, shared by every browser like the
rest of the panel. "Open" starts a :class:`ReplaySession` for the browser that clicked it, and only that
browser sees the replay (viser's per-client GUI and scene, :class:`viser.ClientHandle`):

* a REPLAY banner at the top of its panel (recording, time, playing or paused; Play, Pause, Live, the time
  slider, the speed), with the live status still below it;
* the recording's machines drawn under :data:`REPLAY_ROOT` in its scene with a REPLAY label over them, and
  the live machines and the handle gizmo hidden in that browser only: an invisible client-scoped node
  shadows each of :data:`LIVE_ROOTS` for that browser, and removing it shows the live one again;
* the loading progress, the whole-recording overview and the comparison's results, in its Recordings tab.

The console's publisher calls :meth:`ReplayPanel.step` each frame, and each session draws its frame to its
own browser. "Live", a recording that fails under the replay, or the browser leaving ends the session. The
live loop runs on meanwhile and the panel's controls still act on it (the banner says so); every other
browser keeps the live view. Scripts and tests may drive a session without a browser (``client=None``): it
has the clock and the frames, and draws nothing.

Loading a recording and comparing controllers run on background threads (the latter in a low-priority
process, so the live loop keeps its core). Loading indexes the file's chunks (the status shows how much of
the file is indexed) and reads only the rows the overview plots; replay then decodes the chunk being shown.
Pure data lives in :mod:`console.record`.
"""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

from console.record import (
    ReplaySource,
    compare,
    format_table,
    list_recordings,
    plot_comparison,
    read_recording,
    store,
)
from console.ui.replay_session import (
    FOLLOW_RATE_HZ,
    REPLAY_ROOT,
    Quiet,
    ReplaySession,
)
from console.ui.scene import SceneFactory, client_scene

#: Points of the whole-recording overview plot.
OVERVIEW_POINTS = 800
#: Compare runs at this niceness beside the live loop.
COMPARE_NICE = 10
NO_RECORDING = "(none)"


class ReplayPanel:
    """The Recordings tab and the replay sessions of the browsers (see the module).

    Methods that act on a replay take ``client``, the browser's :class:`viser.ClientHandle`; without one
    they act on the default session, which draws nowhere (scripts, tests). ``draw`` makes a browser's
    replay drawing (default: :func:`~console.ui.scene.client_scene` under :data:`REPLAY_ROOT`, with the
    stand-in meshes); ``banner_order`` places the REPLAY banner in the panel (viser's GUI order: smaller is
    higher).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        recordings_dir: str | Path,
        *,
        loop=None,
        recorder=None,
        container=None,
        draw: SceneFactory | None = None,
        banner_order: float | None = None,
    ):
        self.server = server
        self.directory = Path(recordings_dir)
        self.loop = loop
        #: Signed-in browsers (console.ui.control_lease.Signer), set by the console; None: all may.
        self.signer: object | None = None
        self.recorder = recorder
        self.draw = draw if draw is not None else client_scene(None, REPLAY_ROOT)
        self.banner_order = banner_order
        self.error: str | None = None  # the last error of the shared widgets
        self.sessions: dict[int | None, ReplaySession] = {}
        self._lock = threading.RLock()
        self._quiet = Quiet()
        self._last_follow = 0.0
        self._workers: list[threading.Thread] = []
        gui = server.gui
        self.container = container if container is not None else gui.add_folder("Recordings")
        with self.container:
            self.status = gui.add_markdown("")
            self.record = gui.add_checkbox("Record this session", True, hint="Write the loop to an MCAP file")
            self.record.visible = loop is not None and recorder is not None
            self.choice = gui.add_dropdown("Recording", (NO_RECORDING,))
            self.actions = gui.add_button_group(
                "Files", ("Refresh", "Open", "Delete"), hint="Open replays the recording in this browser only"
            )
            self.compare_folder = gui.add_folder("Compare controllers", expand_by_default=False)
            with self.compare_folder:
                self.controllers = gui.add_text("Controllers", "pd,peff,kff,wave")
                self.delays = gui.add_text("Delays (ms)", "0,50,200")
                self.limit = gui.add_number("First seconds (0: all)", 0.0, min=0.0, step=1.0)
                self.run = gui.add_button(
                    "Compare", hint="Re-run this browser's open recording through each pair"
                )
        self._wire()
        self.refresh()

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            with self._lock:
                session = self.sessions.pop(client.client_id, None)
            if session is not None:
                session.remove()

    # widgets ----------------------------------------------------------------------------------------
    def _wire(self) -> None:
        @self.record.on_update
        def _(event) -> None:
            if self._quiet.on or self.loop is None:
                return
            from console.sim.commands import PatchConfig

            command = PatchConfig({"recording": bool(self.record.value)})
            signer: Any = self.signer
            try:
                self.loop.call(command if signer is None else signer.sign(command, event.client))
            except Exception as exc:
                self._notify(event.client, f"recording switch refused: {exc}")

        @self.actions.on_click
        def _(event) -> None:
            choice = event.target.value
            if choice == "Refresh":
                self.refresh()
            elif choice == "Open":
                self.open(self.choice.value, client=event.client)
            elif choice == "Delete":
                signer: Any = self.signer
                if signer is None or not signer.refuses(event.client, "instructor", "deleting a recording"):
                    self.delete(self.choice.value, event.client)

        @self.run.on_click
        def _(event) -> None:
            signer: Any = self.signer
            if signer is None or not signer.refuses(event.client, "operator", "a comparison"):
                self.start_compare(client=event.client)

    def _notify(self, client: viser.ClientHandle | None, message: str) -> None:
        """Tell ``client`` what went wrong; None: every browser, and the shared status says it too."""
        if client is None:
            self.error = message
            self._update_status()
        for c in [client] if client is not None else list(self.server.get_clients().values()):
            try:
                c.add_notification("Recordings", message, color="red", auto_close_seconds=6.0)
            except Exception:
                pass  # a browser that just left

    # sessions ---------------------------------------------------------------------------------------
    def session(self, client: viser.ClientHandle | None = None, create: bool = False) -> ReplaySession | None:
        """``client``'s session (None: the default one), made if ``create``; None if it has none."""
        key = None if client is None else client.client_id
        if client is not None and key not in self.server.get_clients():
            return None  # a browser that has left gets no session
        with self._lock:
            s = self.sessions.get(key)
            if s is None and create:
                s = self.sessions[key] = ReplaySession(self, client)
            return s

    def replaying(self) -> list[int | None]:
        """The browsers (client ids; None: the default session) with a recording open."""
        with self._lock:
            return [k for k, s in self.sessions.items() if s.source is not None]

    def step(self, live: dict | None = None) -> int:
        """One publisher frame: follow the live recording flag (``live``, a live snapshot), then draw each
        browser's replay frame. A session whose frame fails is ended with the error; the others go on.
        Returns the replay frames drawn."""
        if live is not None:
            self.heartbeat(live)
        with self._lock:
            sessions = list(self.sessions.values())
        drawn = 0
        for s in sessions:
            try:
                drawn += s.draw()
            except Exception as exc:
                self._end_failed(s, exc)
        return drawn

    def _end_failed(self, session: ReplaySession, exc: Exception) -> None:
        """A session whose frame could not be drawn goes back to live and its browser is told why; one
        that cannot even do that (its browser gone mid-frame) is dropped."""
        message = f"replay stopped: {type(exc).__name__}: {exc}"
        try:
            session.stop(message)
        except Exception:
            with self._lock:
                if self.sessions.get(session.client_id) is session:
                    del self.sessions[session.client_id]
            session.remove()
        if session.client is not None:
            self._notify(session.client, message)

    # files ------------------------------------------------------------------------------------------
    def recordings(self) -> list[dict]:
        return list_recordings(self.directory, self._active_id())

    def _active_id(self) -> str | None:
        r = self.recorder
        return r.id if r is not None and getattr(r, "active", False) else None

    def refresh(self) -> list[str]:
        ids = [r["id"] for r in self.recordings()]
        options = tuple(ids) or (NO_RECORDING,)
        current = self.choice.value
        self.choice.options = options
        self._quiet.set(self.choice, current if current in options else options[0])
        self._update_status()
        return ids

    def open(self, rec_id: str, wait: bool = False, client: viser.ClientHandle | None = None) -> None:
        """Load a recording (on a background thread) and show its first frame, paused, in ``client``'s
        browser only. That browser's Recordings tab shows the fraction of the file indexed while it loads."""
        if rec_id == NO_RECORDING:
            return
        session = self.session(client, create=True)
        if session is None:
            return  # the browser left
        session.set_loading(loading_text(rec_id, 0.0))
        shown = [-1]

        def progress(fraction: float) -> None:
            percent = int(100 * fraction)
            if percent != shown[0]:  # one status message per percent, however many chunks
                shown[0] = percent
                session.set_loading(loading_text(rec_id, fraction))

        def load() -> None:
            try:
                rec = read_recording(store.resolve(self.directory, rec_id), progress=progress)
                source = ReplaySource(rec, name=rec_id)
                session.set_loading(f"*{rec_id}: reading the overview…*")
                overview = source.series(OVERVIEW_POINTS)
            except Exception as exc:  # RecordingError, or a file that vanished: say it, keep going live
                session.error = f"cannot open {rec_id}: {exc}"
                session.set_loading(None)
                return
            session.loading = None
            session.start(source, overview, rec.note)

        self._background(load, wait)

    def delete(self, rec_id: str, client: viser.ClientHandle | None = None) -> bool:
        """Delete a recording (not the one being written); a browser replaying it goes back to live."""
        try:
            store.delete(self.directory, rec_id, self._active_id())
        except (store.RecordingBusy, store.BadRecordingId, store.UnknownRecording, OSError) as exc:
            self._notify(client, str(exc))
            return False
        with self._lock:
            sessions = list(self.sessions.values())
        for s in sessions:
            if s.source is not None and s.source.name == rec_id:
                s.stop(f"{rec_id} was deleted")
        self.refresh()
        return True

    # replay of one browser --------------------------------------------------------------------------
    def play(self, client: viser.ClientHandle | None = None) -> None:
        s = self.session(client)
        if s is not None:
            s.play()

    def pause(self, client: viser.ClientHandle | None = None) -> None:
        s = self.session(client)
        if s is not None:
            s.pause()

    def seek(self, t_s: float, client: viser.ClientHandle | None = None) -> None:
        s = self.session(client)
        if s is not None:
            s.seek(t_s)

    def set_speed(self, speed: float, client: viser.ClientHandle | None = None) -> None:
        s = self.session(client)
        if s is not None:
            s.set_speed(speed)

    def close(self, client: viser.ClientHandle | None = None) -> None:
        """``client``'s browser back to the live loop."""
        s = self.session(client)
        if s is not None:
            s.close()

    def frame(self, client: viser.ClientHandle | None = None) -> dict | None:
        """``client``'s replay snapshot now, or None when it has no recording open."""
        s = self.session(client)
        return None if s is None else s.frame()

    # status -----------------------------------------------------------------------------------------
    def heartbeat(self, live: dict) -> None:
        """Follow the live config's recording flag (called with live snapshots, a few times a second)."""
        now = time.monotonic()
        if now - self._last_follow < 1.0 / FOLLOW_RATE_HZ:
            return
        self._last_follow = now
        flag = bool(live.get("config", {}).get("recording", True))
        if flag != self.record.value:
            self._quiet.set(self.record, flag)
        self._update_status()

    def recorder_lines(self) -> list[str]:
        """What the recorder is doing, for every browser."""
        lines: list[str] = []
        r = self.recorder
        if r is None:
            return lines
        s = r.status()
        if s["error"]:
            lines.append(f"**Recording failed:** {s['error']}")
        elif s["recording"]:
            lines.append(f"**REC** {s['id']} · {s['duration_s']:.1f} s · {s['size_bytes'] / 1e6:.1f} MB")
            if s.get("falling_behind"):
                behind = s["backlog_s"]
                lines.append(f"**the recorder is {behind:.1f} s behind the loop** (a slow disk or a busy "
                             "host: a crash now would lose that much)")  # fmt: skip
        if s.get("dropped_rows"):
            lines.append(f"*{s['dropped_rows']} rows not recorded*")
        else:
            lines.append(f"recording paused ({s['id']})" if s["active"] else "not recording")
        return lines

    def status_markdown(self, client: viser.ClientHandle | None = None) -> str:
        """The recorder's lines, then ``client``'s replay (loading, position, errors)."""
        s = self.session(client)
        lines = self.recorder_lines() + (s.status_lines() if s is not None else ["showing the live loop"])
        return "\n\n".join(lines)

    def _update_status(self) -> None:
        lines = self.recorder_lines()
        if self.error:
            lines.append(f"*{self.error}*")
        text = "\n\n".join(lines)
        if text != self.status.content:
            self.status.content = text

    # comparison -------------------------------------------------------------------------------------
    def start_compare(self, wait: bool = False, client: viser.ClientHandle | None = None) -> None:
        """Re-run ``client``'s open recording through each controller and delay of the Compare inputs; the
        table and the plot show in that browser."""
        session = self.session(client)
        src = None if session is None else session.source
        if session is None or src is None:
            if session is not None:
                session.set_compare_text("*open a recording first*")
            elif client is not None:
                self._notify(client, "open a recording first")
            return
        try:
            controllers = [c.strip() for c in self.controllers.value.split(",") if c.strip()]
            delays = [float(d) for d in self.delays.value.split(",") if d.strip()]
        except ValueError as exc:
            session.set_compare_text(f"*bad delays: {exc}*")
            return
        limit = float(self.limit.value) or None

        runs = len(controllers) * len(delays)
        seconds = min(limit or src.duration_s, src.duration_s)
        session.set_compare_text(f"*comparing {runs} runs of {seconds:.0f} s of recording…*")
        started = time.monotonic()

        def run() -> None:
            def progress(f: float) -> None:
                session.set_compare_text(f"*{progress_text(f, time.monotonic() - started)}*")

            try:
                result = compare(
                    src.recording, controllers, delays, workers=1, nice=COMPARE_NICE, progress=progress,
                    duration_s=limit,
                )  # fmt: skip
            except Exception as exc:
                session.set_compare_text(f"*compare failed: {exc}*")
                return
            session.result = result
            session.set_compare_text(format_table(result, markdown=True))
            if session.client is not None:
                session.show_plot(_comparison_image(result))

        self._background(run, wait)

    def _background(self, fn, wait: bool) -> None:
        t = threading.Thread(target=fn, daemon=True, name="console-replay-worker")
        t.start()
        self._workers.append(t)
        if wait:
            t.join()


def _comparison_image(result: dict) -> np.ndarray:
    """The comparison's plot as an RGB image."""
    import matplotlib.image

    with tempfile.TemporaryDirectory() as d:
        png = plot_comparison(result, Path(d) / "compare.png", dpi=80)
        return (matplotlib.image.imread(png)[..., :3] * 255).astype(np.uint8)


def loading_text(rec_id: str, fraction: float) -> str:
    """``*opening session-….mcap: 40 % indexed…*``: how far opening a recording has got."""
    return f"*opening {rec_id}: {100 * min(max(fraction, 0.0), 1.0):.0f} % indexed…*"


def progress_text(fraction: float, elapsed_s: float) -> str:
    """``comparing… 40 % (about 1 min 20 s left)``: the time left at the rate so far (none before 5 %)."""
    text = f"comparing… {100 * fraction:.0f} %"
    if 0.05 <= fraction < 1.0 and elapsed_s > 0:
        left = elapsed_s * (1.0 - fraction) / fraction
        minutes, secs = divmod(round(left), 60)
        text += f" (about {minutes} min {secs:02d} s left)" if minutes else f" (about {secs} s left)"
    return text
