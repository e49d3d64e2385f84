"""The loop's handle in the server process: start/stop the loop process, send commands, read snapshots.

GUI callbacks and REST handlers only ever talk to the loop through a :class:`LoopClient`. ``send`` is
fire-and-forget (gizmo drags); ``call`` waits for the loop's answer (config patches, which may be rejected);
``call_async`` is the same wait for a coroutine on an asyncio event loop, which it never blocks.
"""

from __future__ import annotations

import asyncio
import itertools
import multiprocessing as mp
import multiprocessing.connection as mp_connection
import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from console.config import LOOP_DT_S, SNAPSHOT_EVERY_TICKS
from console.sim import cpus
from console.sim.commands import Request
from console.sim.runner import loop_main
from console.sim.snapshot_history import SnapshotHistory

#: The world the loop process builds by default: the console's composition of the workstation and its devices.
DEFAULT_WORLD = "console.worlds:console_world"


def warm_kernels(out=None) -> bool:
    """Compile the loop's kernels here, with a note on ``out`` (standard error), when the cache does not
    hold them yet (a first run of these sources): the loop process then loads them in a fraction of a
    second instead of compiling for up to a minute under its real-time priority. True when it compiled."""
    from console import _jit

    if _jit.cache_is_warm():
        return False
    out = sys.stderr if out is None else out
    print("telesurgery console: compiling the 1 kHz loop's kernels for this machine "
          "(once for these sources: 10 s to a minute, by the machine and its load)...", file=out,
          flush=True)  # fmt: skip
    t0 = time.monotonic()
    from console.sim.world import World

    World()
    print(f"telesurgery console: kernels compiled in {time.monotonic() - t0:.0f} s", file=out, flush=True)
    return True


class LoopError(RuntimeError):
    """The loop rejected a command, or did not answer in time."""

    def __init__(self, payload: dict[str, Any]):
        super().__init__(payload.get("error", "loop error"))
        self.payload = payload
        self.field = payload.get("field")
        self.type = payload.get("type")


class LoopClient:
    def __init__(
        self,
        factory: str = DEFAULT_WORLD,
        kwargs: dict | None = None,
        dt_s: float = LOOP_DT_S,
        snapshot_every_ticks: int = SNAPSHOT_EVERY_TICKS,
    ):
        self._factory = factory
        self._kwargs = dict(kwargs or {})
        if factory == DEFAULT_WORLD:  # one step for the pacing and the physics
            if self._kwargs.setdefault("dt_s", dt_s) != dt_s:
                world_dt = self._kwargs["dt_s"]
                raise ValueError(f"the world's dt_s ({world_dt}) differs from the loop's ({dt_s})")
        self._dt_s = dt_s
        self._every = snapshot_every_ticks
        ctx = mp.get_context("spawn")  # never fork a process that may already run viser's threads
        self._ctx = ctx
        self._cmd_q = ctx.Queue()
        self._snap_q = ctx.Queue(maxsize=256)
        self._sample_q = ctx.Queue()  # unbounded: 1 kHz samples are never dropped
        self._reply_q = ctx.Queue()
        self._stop = ctx.Event()
        self._proc: mp.Process | None = None
        self._latest: dict | None = None
        self._latest_at = 0.0  # time.monotonic() when the latest snapshot arrived
        self._latest_lock = threading.Lock()
        self._first = threading.Event()
        #: Every snapshot of the last few seconds, for what the operator's delayed video shows.
        self.history = SnapshotHistory()
        self._ids = itertools.count(1)
        #: request id -> how to hand its answer ``(ok, payload)`` to the one waiting for it
        self._waiting: dict[int, Callable[[bool, Any], None]] = {}
        self._waiting_lock = threading.Lock()
        self._sample_sinks: list[Callable[[Any], None]] = []
        self.sink_errors = 0
        self._threads: list[threading.Thread] = []
        self._closing = threading.Event()
        #: The CPU the loop process is pinned to (None: not pinned), known once started; the console's busy
        #: threads keep off it (:mod:`console.sim.cpus`).
        self.cpu: int | None = None
        #: set when the loop process has ended: ``alive`` reads it instead of asking the kernel each time
        self._exited = threading.Event()

    # lifecycle -------------------------------------------------------------------------------------
    def start(self, timeout_s: float = 30.0) -> LoopClient:
        if self._factory == DEFAULT_WORLD:
            warm_kernels()
        self._proc = self._ctx.Process(
            target=loop_main,
            args=(
                self._factory,
                self._kwargs,
                self._dt_s,
                self._every,
                self._cmd_q,
                self._snap_q,
                self._reply_q,
                self._stop,
                self._sample_q,
                cpus.loop_cpus(),
                os.getpid(),
            ),
            name="console-loop",
            daemon=True,
        )
        self._proc.start()
        self._exited.clear()
        for target in (self._read_snapshots, self._read_replies, self._read_samples, self._watch_exit):
            t = threading.Thread(target=target, daemon=True, name=target.__name__)
            t.start()
            self._threads.append(t)
        deadline = time.monotonic() + timeout_s
        while not self._first.wait(0.05):
            if self._exited.is_set() or time.monotonic() > deadline:  # a loop that died says so at once
                alive = self._proc.is_alive()
                self.stop()
                raise RuntimeError(f"loop process gave no snapshot within {timeout_s:g} s (alive: {alive})")
        # The loop claims its CPU itself (another console's loop may hold the first choice) and says which
        # in every snapshot; this process's busy threads keep off it from now on.
        self.cpu = (self.snapshot().get("loop") or {}).get("cpu")
        for t in self._threads:
            if t.is_alive():  # a thread that ended may have left its id to another
                cpus.keep_off(self.cpu, t.native_id)
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._closing.set()
        self._stop.set()
        if self._proc is not None:
            self._proc.join(timeout_s)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout_s)
            if not self._proc.is_alive():
                self._exited.set()
        for t in self._threads:
            t.join(1.0)
        for q in (self._cmd_q, self._snap_q, self._reply_q, self._sample_q):
            q.cancel_join_thread()
            q.close()

    def __enter__(self) -> LoopClient:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def alive(self) -> bool:
        # Every API request asks this. ``Process.is_alive`` is a waitpid() system call, which costs tens of
        # microseconds on a busy server; the watcher thread sets the event the moment the process ends.
        return self._proc is not None and not self._exited.is_set()

    # reading ---------------------------------------------------------------------------------------
    def snapshot_age_s(self) -> float | None:
        """How long ago the latest snapshot arrived (None: none yet). The loop publishes one every 10 ms,
        paused or not: an age well beyond that means the loop is stalled, frozen or gone."""
        with self._latest_lock:
            return None if self._latest is None else time.monotonic() - self._latest_at

    def snapshot(self) -> dict:
        with self._latest_lock:
            if self._latest is None:
                raise RuntimeError("the loop has not published a snapshot yet")
            return self._latest

    def wait_snapshot(self, predicate: Callable[[dict], bool], timeout_s: float = 2.0) -> dict:
        """Block until a snapshot satisfies ``predicate`` (tests, scripts); raises TimeoutError."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            snap = self.snapshot()
            if predicate(snap):
                return snap
            time.sleep(0.005)
        raise TimeoutError("no snapshot satisfied the condition in time")

    def add_sample_sink(self, sink: Callable[[Any], None]) -> None:
        """Receive every chunk of 1 kHz samples the loop publishes (recording)."""
        self._sample_sinks.append(sink)

    # commanding ------------------------------------------------------------------------------------
    def send(self, command: Any) -> None:
        self._cmd_q.put(command)

    def call(self, command: Any, timeout_s: float = 2.0) -> Any:
        """Send ``command`` and wait for the loop's answer; raises :class:`LoopError` if it was rejected."""
        done = threading.Event()
        box: list = []

        def deliver(ok: bool, payload: Any) -> None:
            box.extend((ok, payload))
            done.set()

        rid = self._post(command, deliver)
        if not done.wait(timeout_s):
            self._forget(rid)
            raise _timeout(timeout_s)
        return _answer(*box)

    async def call_async(self, command: Any, timeout_s: float = 2.0) -> Any:
        """:meth:`call` for a coroutine: the answer resolves a future on the caller's event loop.

        No worker thread waits on the answer, so an API handler costs its event loop no thread hops; the
        reply reader hands the answer over with ``call_soon_threadsafe``.
        """
        aio = asyncio.get_running_loop()
        answered = aio.create_future()

        def settle(ok: bool, payload: Any) -> None:
            if not answered.done():  # not given up on (timeout, client gone)
                answered.set_result((ok, payload))

        def deliver(ok: bool, payload: Any) -> None:
            try:
                aio.call_soon_threadsafe(settle, ok, payload)
            except RuntimeError:
                pass  # that event loop has closed: nobody is waiting any more

        rid = self._post(command, deliver)
        try:
            ok, payload = await asyncio.wait_for(answered, timeout_s)
        except TimeoutError:
            raise _timeout(timeout_s) from None
        finally:
            self._forget(rid)
        return _answer(ok, payload)

    def _post(self, command: Any, deliver: Callable[[bool, Any], None]) -> int:
        if self._exited.is_set():
            raise LoopError(_STOPPED)
        rid = next(self._ids)
        with self._waiting_lock:
            self._waiting[rid] = deliver
        try:
            self._cmd_q.put(Request(rid, command))
        except (ValueError, OSError) as exc:  # the queue is closed: this client was stopped
            self._forget(rid)
            raise LoopError({**_STOPPED, "error": f"the loop client is stopped: {exc}"}) from exc
        return rid

    def _forget(self, rid: int) -> None:
        with self._waiting_lock:
            self._waiting.pop(rid, None)

    # threads ---------------------------------------------------------------------------------------
    def _read_snapshots(self) -> None:
        while not self._closing.is_set():
            try:
                kind, item = self._snap_q.get(timeout=0.1)
            except (queue.Empty, EOFError, OSError, ValueError):
                continue
            if kind == "snapshot":
                with self._latest_lock:
                    self._latest, self._latest_at = item, time.monotonic()
                if isinstance(item, dict) and "time_s" in item:  # a world's; a stand-in's may lack it
                    self.history.push(item)
                self._first.set()

    def _watch_exit(self) -> None:
        proc = self._proc
        while not self._closing.is_set():
            if mp_connection.wait([proc.sentinel], timeout=0.5):
                self._exited.set()
                # Whoever waits for an answer gets "stopped" now, not a timeout later.
                with self._waiting_lock:
                    waiting, self._waiting = list(self._waiting.values()), {}
                for deliver in waiting:
                    deliver(False, _STOPPED)
                return

    def _read_samples(self) -> None:
        while not self._closing.is_set():
            try:
                chunk = self._sample_q.get(timeout=0.1)
            except (queue.Empty, EOFError, OSError, ValueError):
                continue
            for sink in list(self._sample_sinks):
                try:
                    sink(chunk)
                except Exception:
                    self.sink_errors += 1  # a failing recorder must not stop the others or the loop

    def _read_replies(self) -> None:
        while not self._closing.is_set():
            try:
                rid, ok, payload = self._reply_q.get(timeout=0.1)
            except (queue.Empty, EOFError, OSError, ValueError):
                continue
            with self._waiting_lock:
                deliver = self._waiting.pop(rid, None)
            if deliver is not None:
                deliver(ok, payload)


#: The answer to every waiting or new request once the loop process has ended.
_STOPPED = {"error": "the loop process has stopped", "type": "Stopped"}


def _timeout(timeout_s: float) -> LoopError:
    return LoopError({"error": f"the loop did not answer within {timeout_s:g} s", "type": "Timeout"})


def _answer(ok: bool, payload: Any) -> Any:
    if not ok:
        raise LoopError(payload)
    return payload
