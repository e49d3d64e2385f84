"""The session recorder: chunks of the 1 kHz loop record in, an MCAP file out, never in the loop's way.

The loop process drains its rows every 10 ticks; :class:`~console.sim.client.LoopClient` hands each chunk
to :meth:`Recorder.sink` on its reader thread. ``sink`` only puts the chunk on a queue (a few microseconds):
encoding and writing happen on the recorder's own thread, so neither the loop nor the client's reader ever
waits for the disk. The writer ends an MCAP chunk every :data:`FLUSH_PERIOD_S` (or :data:`FLUSH_ROWS`),
which bounds what a killed process can lose.

The live config's ``recording`` flag is honoured per chunk: a chunk is written when recording was on at any
moment during it (so the config change that stops a recording is itself recorded). Failures (disk full, an
unwritable directory) end the recording with a clear :attr:`Recorder.error`; the loop goes on.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from console import __version__
from console.config import LOOP_DT_S
from console.record.writer import RecordingWriter

log = logging.getLogger("console.record")

#: The writer ends an MCAP chunk at least this often: a session killed by SIGKILL loses at most this much
#: (plus the queue's few milliseconds). Shorter costs compression ratio (each chunk is compressed alone).
FLUSH_PERIOD_S = 0.5
#: ... and at least every this many rows (1 s of loop time), for worlds that run faster than real time.
FLUSH_ROWS = 1000
#: Link health and loop timing go to ``/link`` this often (and at once when the link status changes).
LINK_PERIOD_S = 1.0
#: Chunks waiting for the writer beyond this (10 min at 100 Hz) mean the disk cannot keep up: fail loudly
#: rather than fill the server's memory.
MAX_QUEUED_CHUNKS = 60_000
#: A jump in loop time larger than this many steps between chunks is counted as a gap (lost rows).
GAP_STEPS = 1.5
#: The writer this far behind the loop (s of session not yet on disk) is a warning: logged, and reported as
#: ``falling_behind`` in the status (GET /api/recordings, GET /api/state's ``recorder``, the panel).
BACKLOG_WARN_S = 2.0
#: Closing waits for the writer as long as it makes progress; it gives up after this long without any.
CLOSE_STALL_S = 10.0

#: The writer thread runs this much nicer than the rest of the process (Linux: per thread): on a busy
#: machine the 1 kHz loop process should win the CPU, and the queue absorbs a writer that runs late. Not
#: more: a writer starved for long stretches would widen what a crash can lose.
WRITER_NICENESS = 5

_STOP = object()


def _lower_priority() -> None:
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), WRITER_NICENESS)
    except (AttributeError, OSError):
        pass  # not Linux, or not allowed: write at normal priority


def session_name(now: datetime | None = None) -> str:
    now = now or datetime.now(UTC)
    return f"session-{now.strftime('%Y%m%dT%H%M%SZ')}"


def _free_path(directory: Path, stem: str) -> Path:
    path = directory / f"{stem}.mcap"
    n = 2
    while path.exists():
        path = directory / f"{stem}-{n}.mcap"
        n += 1
    return path


class Recorder:
    """Record one session into ``directory`` (or exactly ``path``).

    ``snapshot`` (the loop client's ``snapshot`` method) gives the initial config and the link health;
    without it, pass the initial ``config`` (``LiveConfig.to_json()``). ``fsync`` also forces each flushed
    chunk to the disk (power loss); without it a flushed chunk survives any crash of the process. A chunk
    ends every ``flush_period_s`` of wall time or ``flush_rows`` rows, whichever comes first.
    """

    def __init__(
        self,
        directory: str | Path = "recordings",
        *,
        snapshot: Callable[[], dict] | None = None,
        config: dict | None = None,
        path: str | Path | None = None,
        flush_period_s: float = FLUSH_PERIOD_S,
        flush_rows: int = FLUSH_ROWS,
        fsync: bool = False,
    ):
        if not (flush_period_s > 0 and flush_rows > 0):
            raise ValueError("flush_period_s and flush_rows must be positive")
        self.directory = Path(directory)
        self._explicit_path = Path(path) if path is not None else None
        self.path: Path | None = None
        self._snapshot = snapshot
        self._config = config
        self.flush_period_s = float(flush_period_s)
        self.flush_rows = int(flush_rows)
        self.fsync = fsync
        self.error: str | None = None
        self.rows = 0
        self.dropped_rows = 0
        self.skipped_rows = 0  # while the config's recording flag was off
        self.gaps = 0
        self.started_at: str | None = None
        self._queued = 0  # chunks handed over and not yet taken by the writer
        self._queued_rows = 0
        self._count_lock = threading.Lock()  # the reader thread adds, the writer thread takes
        self._warned = False
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._writer: RecordingWriter | None = None
        self._thread: threading.Thread | None = None
        self._closing = False
        self._failed = False
        self._on = True
        self._last_time_s: float | None = None
        self._link_status: str | None = None

    # lifecycle --------------------------------------------------------------------------------------
    def start(self) -> Recorder:
        """Open the file and start the writer thread. A failure is kept in :attr:`error`, never raised."""
        if self._thread is not None:
            return self
        config = self._config
        time_s = 0.0
        if config is None and self._snapshot is not None:
            try:
                snap = self._snapshot()
                config, time_s = snap["config"], float(snap["time_s"])
            except Exception as exc:
                log.warning("recorder: no initial snapshot (%s); the first config is unknown", exc)
        if config is None:
            from console.sim.liveconfig import default_config

            config = default_config().to_json()
        self._config = dict(config)
        self._on = bool(self._config.get("recording", True))
        now = datetime.now(UTC)
        self.started_at = now.isoformat()
        try:
            if self._explicit_path is not None:
                self.path = self._explicit_path
            else:
                self.directory.mkdir(parents=True, exist_ok=True)
                self.path = _free_path(self.directory, session_name(now))
            session = {"console_version": __version__, "started_at": self.started_at, "dt_s": repr(LOOP_DT_S)}
            self._writer = RecordingWriter(self.path, session)
            self._writer.write_config(0, time_s, None, self._config, time.time_ns())
            self._writer.flush()
        except Exception as exc:
            self._fail(exc)
        self._thread = threading.Thread(target=self._run, name="console-recorder", daemon=True)
        self._thread.start()
        return self

    def sink(self, chunk: dict) -> None:
        """Take one drained chunk (``World.drain_samples()``); returns at once. Safe from any thread."""
        if self._closing:
            return
        if self._failed:
            self.dropped_rows += len(chunk["rows"])
            return
        if self._queued >= MAX_QUEUED_CHUNKS:
            self._fail(RuntimeError(f"the writer fell {MAX_QUEUED_CHUNKS} chunks behind"))
            return
        with self._count_lock:
            self._queued += 1
            self._queued_rows += len(chunk["rows"])
        self._q.put((time.time_ns(), chunk))
        if not self._warned and self.backlog_s > BACKLOG_WARN_S:
            self._warned = True
            log.warning("recorder: the writer is %.1f s behind the loop (%s)", self.backlog_s, self.path)

    @property
    def backlog_s(self) -> float:
        """Session time handed to the recorder and not yet written (s): what a kill would lose now."""
        return self._queued_rows * LOOP_DT_S

    def close(self, timeout_s: float = CLOSE_STALL_S) -> None:
        """Write what is queued, then the file's summary and footer; idempotent. Waits as long as the writer
        makes progress (a backlog of minutes is written out, not dropped); gives up only after ``timeout_s``
        without any, when the file keeps what was flushed and has no summary."""
        if self._closing:
            return
        self._closing = True
        if self._thread is not None:
            self._q.put(_STOP)
            last, still = self._queued_rows, time.monotonic()
            while self._thread.is_alive():
                self._thread.join(0.5)
                if self._queued_rows < last:
                    last, still = self._queued_rows, time.monotonic()
                elif time.monotonic() - still > timeout_s:
                    log.error("recorder: the writer made no progress for %g s; %s keeps what was flushed "
                              "and has no summary", timeout_s, self.path)  # fmt: skip
                    return

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # state ------------------------------------------------------------------------------------------
    @property
    def id(self) -> str | None:
        return None if self.path is None else self.path.name

    @property
    def active(self) -> bool:
        """Writing (or ready to): started, not closed, not failed."""
        return self._thread is not None and not self._closing and not self._failed

    @property
    def recording(self) -> bool:
        """The live config's recording flag as the recorder last saw it."""
        return self._on

    def status(self) -> dict[str, Any]:
        w = self._writer
        try:
            size = self.path.stat().st_size if self.path is not None and self.path.exists() else 0
        except OSError:
            size = 0
        return {
            "id": self.id,
            "path": None if self.path is None else str(self.path),
            "active": self.active,
            "recording": self.active and self._on,
            "rows": self.rows,
            "duration_s": self.rows * LOOP_DT_S,
            "size_bytes": size,
            "messages": 0 if w is None else w.messages_written,
            "dropped_rows": self.dropped_rows,
            "skipped_rows": self.skipped_rows,
            "gaps": self.gaps,
            "backlog_s": self.backlog_s,
            "falling_behind": self.backlog_s > BACKLOG_WARN_S,
            "error": self.error,
            "started_at": self.started_at,
        }

    # writer thread ----------------------------------------------------------------------------------
    def _fail(self, exc: BaseException) -> None:
        if self._failed:
            return
        self._failed = True
        where = self.path if self.path is not None else self.directory
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        self.error = f"recording stopped: cannot write {where}: {reason}"
        log.error("%s (the loop goes on without recording)", self.error)
        if self._writer is not None:
            self._writer.abort()

    def _run(self) -> None:
        _lower_priority()
        last_flush = last_link = time.monotonic()
        flushed_rows = 0
        while True:
            try:
                item = self._q.get(timeout=self.flush_period_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None:
                self._take(*item)
            now = time.monotonic()
            if self._snapshot is not None and not self._failed and self._on:
                due = now - last_link >= LINK_PERIOD_S
                if self._guard(self._write_link, due) and due:
                    last_link = now
            due = now - last_flush >= self.flush_period_s or self.rows - flushed_rows >= self.flush_rows
            if due and not self._failed:
                self._guard(self._writer.flush, self.fsync)
                last_flush, flushed_rows = now, self.rows
        if not self._failed and self._writer is not None:
            self._guard(self._writer.close)

    def _take(self, log_ns: int, chunk: dict) -> None:
        """One chunk off the queue: out of the backlog, then written (or, after a failure, dropped)."""
        n = len(chunk["rows"])
        with self._count_lock:
            self._queued -= 1
            self._queued_rows -= n
        if self._warned and self.backlog_s < 0.5 * BACKLOG_WARN_S:
            self._warned = False
        if self._failed:
            self.dropped_rows += n
            return
        self._guard(self._write_chunk, log_ns, chunk)

    def _guard(self, fn, *args) -> bool:
        try:
            fn(*args)
            return True
        except Exception as exc:  # disk full, directory gone, or a bug: stop recording, keep the console
            self._fail(exc)
            return False

    def _write_chunk(self, log_ns: int, chunk: dict) -> None:
        rows = np.asarray(chunk["rows"], dtype=float)
        if rows.ndim != 2 or len(rows) == 0:
            return
        changes = chunk.get("config_changes") or []
        was_on = self._on
        turned_on = False
        for change in changes:
            self._config = change["config"]
            turned_on |= bool(self._config.get("recording", True))
        self._on = bool(self._config.get("recording", True))
        if not (was_on or turned_on):
            self.skipped_rows += len(rows)
            self._last_time_s = None  # a pause is no gap
            return
        w = self._writer
        times = rows[:, 0]
        first = w.rows_written
        if self._last_time_s is not None and times[0] - self._last_time_s > GAP_STEPS * LOOP_DT_S:
            self.gaps += 1
        self._last_time_s = float(times[-1])
        # A change or event at loop time t applies from the first row after t (rows carry the time at the
        # end of their tick).
        for change in changes:
            i = first + int(np.searchsorted(times, change["time_s"], side="right"))
            w.write_config(i, float(change["time_s"]), change.get("patch"), change["config"], log_ns)
        w.write_samples(rows, log_ns)
        self.rows = w.rows_written
        frames = chunk.get("tactile")
        if frames is not None and len(frames["frames"]):
            w.write_tactile(first, frames, log_ns)
        for event in chunk.get("events") or []:
            i = first + int(np.searchsorted(times, float(event.get("time_s", 0.0)), side="right"))
            w.write_event(i, event, log_ns)

    def _write_link(self, due: bool) -> None:
        try:
            snap = self._snapshot()
        except Exception:  # no snapshot yet, or the loop is stopping: nothing to report this time
            return
        link = snap.get("link") or {}
        status = link.get("status")
        if due or status != self._link_status:
            self._link_status = status
            w = self._writer
            w.write_link(
                w.rows_written, float(snap.get("time_s", 0.0)), link, snap.get("loop") or {}, time.time_ns()
            )
