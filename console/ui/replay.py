"""Recordings in the browser: the record switch, the list of recordings, replay and comparison.

:class:`ReplayPanel` builds its widgets on a server it is given (inside ``container``, e.g. a tab) and
keeps the replay clock. The scene does not know about replay: :meth:`ReplayPanel.wrap` returns a stand-in
for the loop client whose ``snapshot()`` is the recording's snapshot at the replay position while a
replay is open, and the live one otherwise; the console's publisher draws whichever it gets, so the scene,
readouts and plots show the session as it was. Commands still go to the live loop.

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
    RecordingError,
    ReplaySource,
    compare,
    format_table,
    list_recordings,
    plot_comparison,
    read_recording,
    store,
)

SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
#: The time slider and the status follow playback at this rate (Hz): each update is a message per browser.
FOLLOW_RATE_HZ = 4.0
#: Points of the whole-recording overview plot.
OVERVIEW_POINTS = 800
#: Compare runs at this niceness beside the live loop.
COMPARE_NICE = 10
NO_RECORDING = "(none)"


class ReplayPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        recordings_dir: str | Path,
        *,
        loop=None,
        recorder=None,
        container=None,
    ):
        self.server = server
        self.directory = Path(recordings_dir)
        self.loop = loop
        self.recorder = recorder
        self.source: ReplaySource | None = None
        self._playing = False
        self.speed = 1.0
        self.error: str | None = None
        self.loading: str | None = None  # what opening a recording is doing now, for the status
        self.result: dict | None = None  # the last comparison
        self._lock = threading.RLock()
        self._anchor = (0.0, time.monotonic())  # (replay time, wall time) when playback last (re)started
        self._local = threading.local()
        self._last_follow = 0.0
        self._workers: list[threading.Thread] = []
        gui = server.gui
        with container if container is not None else gui.add_folder("Recordings"):
            self.status = gui.add_markdown("")
            self.record = gui.add_checkbox("Record this session", True, hint="Write the loop to an MCAP file")
            self.record.visible = loop is not None and recorder is not None
            self.choice = gui.add_dropdown("Recording", (NO_RECORDING,))
            self.actions = gui.add_button_group("Files", ("Refresh", "Open", "Delete"))
            self.transport = gui.add_button_group("Replay", ("Play", "Pause", "Live"))
            self.time = gui.add_slider("Time (s)", 0.0, 1.0, 0.01, 0.0, disabled=True)
            self.speed_choice = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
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
            )
            with gui.add_folder("Compare controllers", expand_by_default=False):
                self.controllers = gui.add_text("Controllers", "pd,peff,kff,wave")
                self.delays = gui.add_text("Delays (ms)", "0,50,200")
                self.limit = gui.add_number("First seconds (0: all)", 0.0, min=0.0, step=1.0)
                self.run = gui.add_button("Compare", hint="Re-run the recorded motion through each pair")
                self.table = gui.add_markdown("")
                self.plot = gui.add_image(np.zeros((2, 2, 3), np.uint8), label="Re-runs", visible=False)
        self._wire()
        self.refresh()

    # widgets ----------------------------------------------------------------------------------------
    def _wire(self) -> None:
        @self.record.on_update
        def _(event) -> None:
            if self._quiet or self.loop is None:
                return
            from console.sim.commands import PatchConfig

            try:
                self.loop.call(PatchConfig({"recording": bool(self.record.value)}))
            except Exception as exc:
                self._notify(event, f"recording switch refused: {exc}")

        @self.actions.on_click
        def _(event) -> None:
            choice = event.target.value
            if choice == "Refresh":
                self.refresh()
            elif choice == "Open":
                self.open(self.choice.value)
            elif choice == "Delete":
                self.delete(self.choice.value, event)

        @self.transport.on_click
        def _(event) -> None:
            {"Play": self.play, "Pause": self.pause, "Live": self.close}[event.target.value]()

        @self.time.on_update
        def _(event) -> None:
            if not self._quiet:
                self.seek(float(self.time.value))

        @self.speed_choice.on_update
        def _(event) -> None:
            self.set_speed(float(self.speed_choice.value.rstrip("x")))

        @self.run.on_click
        def _(event) -> None:
            self.start_compare()

    @property
    def _quiet(self) -> bool:
        return getattr(self._local, "quiet", False)

    def _set(self, handle, value) -> None:
        """Set a widget from code without running it as a user's change."""
        self._local.quiet = True
        try:
            handle.value = value
        finally:
            self._local.quiet = False

    def _notify(self, event, message: str) -> None:
        self.error = message
        clients = [event.client] if event is not None and event.client is not None else []
        for c in clients or list(self.server.get_clients().values()):
            try:
                c.add_notification("Recordings", message, color="red", auto_close_seconds=6.0)
            except Exception:
                pass  # a browser that just left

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
        self._set(self.choice, current if current in options else options[0])
        self._update_status()
        return ids

    def open(self, rec_id: str, wait: bool = False) -> None:
        """Load a recording (on a background thread) and show its first frame, paused. The status shows
        the fraction of the file indexed while it loads."""
        if rec_id == NO_RECORDING:
            return
        self._loading(loading_text(rec_id, 0.0))
        shown = [-1]

        def progress(fraction: float) -> None:
            percent = int(100 * fraction)
            if percent != shown[0]:  # one status message per percent, however many chunks
                shown[0] = percent
                self._loading(loading_text(rec_id, fraction))

        def load() -> None:
            try:
                rec = read_recording(store.resolve(self.directory, rec_id), progress=progress)
                source = ReplaySource(rec, name=rec_id)
                self._loading(f"*{rec_id}: reading the overview…*")
                s = source.series(OVERVIEW_POINTS)
            except Exception as exc:  # RecordingError, or a file that vanished: say it, keep going live
                self.error = f"cannot open {rec_id}: {exc}"
                self._loading(None)
                return
            with self._lock:
                self.source, self._playing, self.error = source, False, rec.note
                self._anchor = (0.0, time.monotonic())
            self.time.max = max(round(source.duration_s, 2), 0.01)
            self.time.disabled = False
            self._set(self.time, 0.0)
            self.overview.data = (s["t_s"], s["environment_force_n"], s["feedback_force_n"])
            self._loading(None)

        self._background(load, wait)

    def _loading(self, text: str | None) -> None:
        self.loading = text
        self._update_status()

    def delete(self, rec_id: str, event=None) -> bool:
        try:
            store.delete(self.directory, rec_id, self._active_id())
        except (store.RecordingBusy, store.BadRecordingId, store.UnknownRecording, OSError) as exc:
            self._notify(event, str(exc))
            return False
        with self._lock:
            if self.source is not None and self.source.name == rec_id:
                self.source, self._playing = None, False
        self.refresh()
        return True

    # replay clock -----------------------------------------------------------------------------------
    @property
    def playing(self) -> bool:
        self.position_s()  # reaching the end stops playback
        return self._playing

    def position_s(self) -> float:
        with self._lock:
            t0, wall0 = self._anchor
            if self.source is None:
                return 0.0
            t = t0 + (time.monotonic() - wall0) * self.speed if self._playing else t0
            if t >= self.source.duration_s:  # the end: stop there
                t = self.source.duration_s
                self._playing, self._anchor = False, (t, time.monotonic())
            return t

    def play(self) -> None:
        with self._lock:
            if self.source is None:
                return
            t = self.position_s()
            if t >= self.source.duration_s - self.source.dt_s:
                t = 0.0  # play again from the start
            self._anchor, self._playing = (t, time.monotonic()), True

    def pause(self) -> None:
        with self._lock:
            self._anchor, self._playing = (self.position_s(), time.monotonic()), False
        self._follow(force=True)

    def seek(self, t_s: float) -> None:
        with self._lock:
            if self.source is not None:
                t = min(max(float(t_s), 0.0), self.source.duration_s)
                self._anchor = (t, time.monotonic())

    def set_speed(self, speed: float) -> None:
        with self._lock:
            self._anchor, self.speed = (self.position_s(), time.monotonic()), float(speed)

    def close(self) -> None:
        """Back to the live loop."""
        with self._lock:
            self.source, self._playing = None, False
        self.time.disabled = True
        self._update_status()

    def frame(self) -> dict | None:
        """The replay snapshot now, or None when no recording is open."""
        with self._lock:
            source = self.source
            if source is None:
                return None
            t = self.position_s()
        try:
            snap = source.snapshot_at(t)
        except RecordingError as exc:  # the file changed or went away under the replay: back to live
            self.close()
            self.error = f"replay stopped: {exc}"
            self._update_status()
            return None
        self._follow()
        return snap

    def _follow(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_follow < 1.0 / FOLLOW_RATE_HZ:
            return
        self._last_follow = now
        if self.source is not None:
            self._set(self.time, round(self.position_s(), 2))
        self._update_status()

    # status -----------------------------------------------------------------------------------------
    def heartbeat(self, live: dict) -> None:
        """Follow the live config's recording flag (called with live snapshots, a few times a second)."""
        now = time.monotonic()
        if now - self._last_follow < 1.0 / FOLLOW_RATE_HZ:
            return
        self._last_follow = now
        flag = bool(live.get("config", {}).get("recording", True))
        if flag != self.record.value:
            self._set(self.record, flag)
        self._update_status()

    def status_markdown(self) -> str:
        lines = []
        r = self.recorder
        if r is not None:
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
        if self.loading:
            lines.append(self.loading)
        src = self.source
        if src is not None:
            state = "playing" if self._playing else "paused"
            cut = " (cut short)" if src.recording.truncated else ""
            lines.append(
                f"replay: **{src.name}**{cut}, {state}, {self.position_s():.2f} / {src.duration_s:.2f} s"
            )
        else:
            lines.append("showing the live loop")
        if self.error:
            lines.append(f"*{self.error}*")
        return "\n\n".join(lines)

    def _update_status(self) -> None:
        text = self.status_markdown()
        if text != self.status.content:
            self.status.content = text

    # comparison -------------------------------------------------------------------------------------
    def start_compare(self, wait: bool = False) -> None:
        src = self.source
        if src is None:
            self.table.content = "*open a recording first*"
            return
        try:
            controllers = [c.strip() for c in self.controllers.value.split(",") if c.strip()]
            delays = [float(d) for d in self.delays.value.split(",") if d.strip()]
        except ValueError as exc:
            self.table.content = f"*bad delays: {exc}*"
            return
        limit = float(self.limit.value) or None

        runs = len(controllers) * len(delays)
        seconds = min(limit or src.duration_s, src.duration_s)
        self.table.content = f"*comparing {runs} runs of {seconds:.0f} s of recording…*"
        started = time.monotonic()

        def run() -> None:
            def progress(f: float) -> None:
                self.table.content = f"*{progress_text(f, time.monotonic() - started)}*"

            try:
                result = compare(
                    src.recording, controllers, delays, workers=1, nice=COMPARE_NICE, progress=progress,
                    duration_s=limit,
                )  # fmt: skip
            except Exception as exc:
                self.table.content = f"*compare failed: {exc}*"
                return
            self.result = result
            self.table.content = format_table(result, markdown=True)
            self._show_plot(result)

        self._background(run, wait)

    def _show_plot(self, result: dict) -> None:
        import matplotlib.image

        with tempfile.TemporaryDirectory() as d:
            png = plot_comparison(result, Path(d) / "compare.png", dpi=80)
            image = (matplotlib.image.imread(png)[..., :3] * 255).astype(np.uint8)
        self.plot.image = image
        self.plot.visible = True

    def _background(self, fn, wait: bool) -> None:
        t = threading.Thread(target=fn, daemon=True, name="console-replay-worker")
        t.start()
        self._workers.append(t)
        if wait:
            t.join()

    # the loop as the publisher sees it --------------------------------------------------------------
    def wrap(self, loop) -> ReplayingLoop:
        return ReplayingLoop(loop, self)


class ReplayingLoop:
    """The loop client, except that ``snapshot()`` is the replay frame while a recording is open."""

    def __init__(self, loop, panel: ReplayPanel):
        self._loop = loop
        self._panel = panel

    def snapshot(self) -> dict:
        frame = self._panel.frame()
        if frame is not None:
            return frame
        live = self._loop.snapshot()
        self._panel.heartbeat(live)
        return live

    def __getattr__(self, name: str) -> Any:
        return getattr(self._loop, name)  # send, call, alive, wait_snapshot, ...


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
