"""The real-time runner: the loop in its own process, paced at a fixed step.

Measured on this kind of machine: a 1 kHz Python loop sharing a process with viser stalls up to 12.7 ms
(GIL) while a large mesh is sent, so the loop owns a process. It drains its command queue, steps the world
once per tick, publishes a snapshot every few ticks and sleeps to the next deadline (sleep, then a short
spin for the last fraction of a millisecond). When it falls more than ``MAX_SYNC_LAG_S`` behind, it re-syncs
to the clock instead of running a burst of catch-up ticks, and counts the overrun.

The world is built inside the child from a factory path (``"package.module:callable"``) so nothing
unpicklable crosses the boundary. A world has ``handle(command) -> payload``, ``step()``,
``snapshot() -> dict`` and optionally ``drain_samples()`` (recording) and ``fault(exc)``.
"""

from __future__ import annotations

import importlib
import os
import queue
import signal
import sys
import time
import traceback
from typing import Any

from console.config import MAX_SYNC_LAG_S, WATCHDOG_S
from console.sim import cpus
from console.sim.commands import Request
from console.sim.timing import TickStats

#: Every this many ticks the loop checks that the process that started it is still there.
ORPHAN_CHECK_TICKS = 500
#: How the loop process asks for the CPU, from this environment variable: "fifo" (default: the real-time
#: SCHED_FIFO policy, so a busy viewer, API or script cannot delay a tick; where that is not allowed, as for
#: a user without CAP_SYS_NICE, "nice" is tried instead), "nice" (a raised nice level) or "normal".
SCHEDULER_ENV = "CONSOLE_LOOP_SCHEDULER"
SCHEDULERS = ("fifo", "nice", "normal")
#: Real-time priority under SCHED_FIFO (1-99): low, below the kernel's own real-time threads (50). The
#: kernel's real-time throttling (95 % of each second by default) still leaves the rest of the system a share.
LOOP_RT_PRIORITY = 10
#: Scheduling priority of the loop process under "nice" (negative: ahead of the viewer and API threads).
LOOP_NICE = -5
#: Sleep until this long before a deadline, then spin: Linux sleeps overshoot by ~50-100 us.
SPIN_S = 0.0003
#: The same under SCHED_FIFO. With a viewer streaming on this 2-core VM the rare overshoots reach past
#: 0.3 ms (tick-period p99 1.17-1.32 ms measured with 0.3 ms of spin, 1.01-1.02 ms with 0.45 ms), and a
#: the extra 0.15 ms per tick costs the other processes ~15 % of one core.
SPIN_FIFO_S = 0.00045


def load_factory(path: str):
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def loop_main(
    factory: str,
    kwargs: dict,
    dt_s: float,
    every: int,
    cmd_q,
    snap_q,
    reply_q,
    stop,
    sample_q=None,
    cpus_wanted=(),
    parent_pid: int | None = None,
) -> None:
    """Entry point of the loop process.

    Snapshots may be dropped when the reader is behind (the next one supersedes them); sample chunks go on
    their own unbounded ``sample_q`` and are never dropped (recordings lose nothing).
    """
    # Ctrl-C reaches the whole process group: the parent decides when the loop stops (``stop`` event).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    scheduler = _raise_priority()
    # A CPU of its own where there is one to spare (console.sim.cpus); the lock file is held until exit.
    cpu, cpu_lock = cpus.claim(list(cpus_wanted))
    pinned = cpus.pin_to(cpu)
    if pinned is None and cpu_lock is not None:
        cpu_lock.close()  # not pinned after all (a cpuset, an offline CPU): leave the CPU to another console
    spin_s = SPIN_FIFO_S if scheduler == "fifo" else SPIN_S
    world = load_factory(factory)(**kwargs)
    stats = TickStats(nominal_dt_s=dt_s)
    drain_samples = getattr(world, "drain_samples", None)
    stalled = getattr(world, "stalled", None)
    next_t = time.perf_counter()
    last_start = next_t
    tick = 0
    # The process that started the loop (passed in: it may have died while the world was being built).
    parent = os.getppid() if parent_pid is None else parent_pid
    orphaned = False
    while not stop.is_set():
        if tick % ORPHAN_CHECK_TICKS == 0 and os.getppid() != parent:
            orphaned = True  # the console died without stopping us (e.g. SIGKILL): do not spin on forever
            break
        start = time.perf_counter()
        if tick > 0 and stalled is not None and start - last_start > WATCHDOG_S:
            # The loop itself stood still (frozen, starved): a linked device's own watchdog has tripped,
            # and whatever the hand did meanwhile has not reached the slave. The world holds until Enable.
            try:
                stalled(start - last_start)
            except Exception as exc:
                _fault(world, exc)
        _drain_commands(world, cmd_q, reply_q)
        try:
            world.step()
        except Exception as exc:  # the loop never dies of a bad step: the world latches a fault
            _fault(world, exc)
        end = time.perf_counter()
        if tick > 0:
            stats.add(start - last_start, end - start)
        last_start = start
        tick += 1
        if tick % every == 0:
            try:
                snap = world.snapshot()
                snap["loop"] = stats.summary()
                snap["loop"]["scheduler"] = scheduler
                snap["loop"]["cpu"] = pinned
                _put_latest(snap_q, ("snapshot", snap))
                if drain_samples is not None:
                    chunk = drain_samples()
                    if chunk is not None and sample_q is not None:
                        sample_q.put(chunk)
            except Exception as exc:
                _fault(world, exc)
        next_t += dt_s
        now = time.perf_counter()
        if now - next_t > MAX_SYNC_LAG_S:
            stats.overruns += int((now - next_t) / dt_s)
            next_t = now
            _yield()
            continue
        remaining = next_t - now
        if remaining > spin_s:
            time.sleep(remaining - spin_s)
        else:
            _yield()
        while time.perf_counter() < next_t:
            pass
    close = getattr(world, "close", None)
    if close is not None:
        close()
    if orphaned:
        # Nobody reads the queues any more, and this process holds their pipes' read ends too, so the
        # queues' feeder threads would wait at exit for ever on a full pipe: leave without them.
        for q in (snap_q, reply_q, sample_q):
            if q is not None:
                q.cancel_join_thread()
        os._exit(0)


def _yield() -> None:
    """Let this process's other threads run once. The queues' feeder threads carry the snapshots and samples
    out; under SCHED_FIFO they have the loop's priority on its CPU, so a loop that never sleeps (ticks longer
    than the step) would starve them, and every reader would see the console frozen instead of slow."""
    try:
        os.sched_yield()
    except (AttributeError, OSError):
        time.sleep(0)


def _raise_priority(wanted: str | None = None) -> str:
    """Ask the scheduler to favour the loop over everything else (see :data:`SCHEDULER_ENV`); returns the
    policy obtained: "fifo", "nice" or "normal"."""
    if wanted is None:
        wanted = os.environ.get(SCHEDULER_ENV, "fifo").strip().lower() or "fifo"
    if wanted not in SCHEDULERS:
        valid = ", ".join(SCHEDULERS)
        print(f"{SCHEDULER_ENV}={wanted!r} is not one of {valid}: using fifo", file=sys.stderr)
        wanted = "fifo"
    if wanted == "fifo":
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(LOOP_RT_PRIORITY))
            return "fifo"
        except (OSError, AttributeError):
            wanted = "nice"  # not permitted here: the next best thing
    if wanted == "nice":
        try:
            os.setpriority(os.PRIO_PROCESS, 0, LOOP_NICE)
            return "nice"
        except (OSError, AttributeError):
            pass
    return "normal"


def _drain_commands(world, cmd_q, reply_q) -> None:
    for _ in range(64):  # bounded per tick so a flood of commands cannot stall the loop
        try:
            cmd = cmd_q.get_nowait()
        except queue.Empty:
            return
        if isinstance(cmd, Request):
            try:
                payload = world.handle(cmd.command)
                reply_q.put((cmd.request_id, True, payload))
            except Exception as exc:
                reply_q.put((cmd.request_id, False, _error_payload(exc)))
        else:
            try:
                world.handle(cmd)
            except Exception as exc:
                _fault(world, exc, latch=False)


def _error_payload(exc: Exception) -> dict[str, Any]:
    out = {"error": str(exc), "type": type(exc).__name__, "field": getattr(exc, "field", None)}
    extra = getattr(exc, "extra", None)
    if isinstance(extra, dict):
        out["extra"] = extra
    return out


def _fault(world, exc: Exception, latch: bool = True) -> None:
    fault = getattr(world, "fault", None)
    if fault is not None:
        try:
            fault(exc, latch=latch)
            return
        except Exception:
            pass
    traceback.print_exception(exc)


def _put_latest(q, item) -> None:
    try:
        q.put_nowait(item)
    except queue.Full:
        pass  # the reader is behind: it will take the next one
