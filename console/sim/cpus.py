"""Which CPU the loop process runs on, and keeping the console's busy threads off it.

On a machine with two or more CPUs the loop process is pinned to one of them (the highest the console may
use that no other console's loop holds), and the threads that serve scripts (the API server's event loop)
and read the loop (the loop client's reader threads) are kept off that CPU; the viewer's and recorder's
threads are left to the kernel. Under ``SCHED_FIFO`` the loop holds
its CPU for most of every millisecond (its step, then the spin before the next deadline); a server thread
the kernel wakes on that CPU waits there until the loop sleeps. Measured on the 2-core development machine
with 50 clients polling the API: ``GET /api/state`` p99 7-8 ms with both sides placed, 15-17 ms with
neither, and worse with only the server placed (the loop then still lands on the server's CPU).

``CONSOLE_LOOP_CPU`` chooses: ``auto`` (the default, as above), ``off`` (no pinning at all) or a CPU
number. A choice that cannot be honoured (one CPU only, a CPU outside the console's set, a CPU another
console's loop holds, a system without CPU affinity) pins nothing. Claims are lock files in
``CONSOLE_LOOP_LOCK_DIR`` (default: the temporary directory).
"""

from __future__ import annotations

import os
import sys

LOOP_CPU_ENV = "CONSOLE_LOOP_CPU"
LOCK_DIR_ENV = "CONSOLE_LOOP_LOCK_DIR"


def allowed_cpus() -> set[int]:
    """The CPUs this thread may run on (all of them where the platform cannot tell)."""
    try:
        return set(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return set(range(os.cpu_count() or 1))


def loop_cpus(setting: str | None = None, allowed: set[int] | None = None) -> list[int]:
    """The CPUs the loop may claim under ``setting`` (default: ``$CONSOLE_LOOP_CPU``), best first.

    ``auto``: every CPU but the lowest, highest first (the lowest stays with everything else); ``off``:
    none; a number: that CPU, if the console may use it and has another one besides.
    """
    if setting is None:
        setting = os.environ.get(LOOP_CPU_ENV, "auto")
    setting = setting.strip().lower() or "auto"
    cpus = allowed_cpus() if allowed is None else set(allowed)
    if setting == "off" or len(cpus) < 2 or not hasattr(os, "sched_setaffinity"):
        return []
    if setting == "auto":
        return sorted(cpus, reverse=True)[:-1]
    try:
        cpu = int(setting)
    except ValueError:
        print(f"{LOOP_CPU_ENV}={setting!r} is not auto, off or a CPU number: not pinning", file=sys.stderr)
        return []
    if cpu not in cpus:
        print(f"{LOOP_CPU_ENV}={cpu}: not one of this console's CPUs {sorted(cpus)}: not pinning",
              file=sys.stderr)  # fmt: skip
        return []
    return [cpu]


def lock_dir() -> str:
    """Where the loops' CPU locks live: ``$CONSOLE_LOOP_LOCK_DIR``, else the temporary directory (consoles
    that should see each other's claims must share it: a service with a private /tmp does not)."""
    import tempfile

    return os.environ.get(LOCK_DIR_ENV) or tempfile.gettempdir()


def claim(candidates: list[int], directory: str | None = None):
    """The first of ``candidates`` no other console's loop holds, and the open lock file that holds it for
    this process (closed, or the process ended, it is free again); ``(None, None)`` when all are taken.

    Two loops on one CPU would take turns at it, each delaying the other's ticks, so a second console on
    the machine gets the next CPU, or none. A lock file another user created is opened read-only (``flock``
    needs no write access), so it still works for everyone.
    """
    try:
        import fcntl
    except ImportError:  # not a POSIX system: no locks, no pinning
        return None, None
    directory = directory or lock_dir()
    for cpu in candidates:
        fd = _open_lock(os.path.join(directory, f"console-loop-cpu-{cpu}.lock"))
        if fd is None:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        return cpu, os.fdopen(fd, "rb")
    return None, None


def _open_lock(path: str) -> int | None:
    nofollow = getattr(os, "O_NOFOLLOW", 0)
    for _ in range(3):  # another console may create it between the two attempts
        try:
            return os.open(path, os.O_RDONLY | nofollow)
        except FileNotFoundError:
            pass
        except OSError:
            return None
        try:
            return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | nofollow, 0o644)
        except FileExistsError:
            continue
        except OSError:
            return None
    return None


def pin_to(cpu: int | None) -> int | None:
    """Run the calling process's current thread on ``cpu`` only; the CPU it got, or None."""
    if cpu is None:
        return None
    try:
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError, ValueError):
        return None
    return cpu


def keep_off(cpu: int | None, thread_id: int = 0) -> None:
    """Keep a thread (the calling one, or the native ``thread_id``) off ``cpu``: Linux sets affinity per
    thread. Nothing if that would leave it no CPU."""
    if cpu is None:
        return
    try:
        rest = set(os.sched_getaffinity(thread_id)) - {cpu}
        if rest:
            os.sched_setaffinity(thread_id, rest)
    except (AttributeError, OSError, ValueError):
        pass
