"""Which CPU the loop process runs on, and keeping the console's busy threads off it.

On a machine with two or more CPUs the loop process is pinned to one of them (the highest the console may
use), and the threads that serve scripts and browsers (the API server's event loop, the loop client's
readers) are kept off that CPU. Under ``SCHED_FIFO`` the loop holds its CPU for most of every millisecond
(its step, then the spin before the next deadline); a server thread the kernel wakes on that CPU waits
there until the loop sleeps. Measured on the 2-core development machine with 50 clients polling the API:
``GET /api/state`` p99 7-8 ms with both sides placed, 15-17 ms with neither, and worse with only the
server placed (the loop then still lands on the server's CPU).

``CONSOLE_LOOP_CPU`` chooses: ``auto`` (the default, as above), ``off`` (no pinning at all) or a CPU
number. A choice that cannot be honoured (one CPU only, a CPU outside the console's set) pins nothing.
"""

from __future__ import annotations

import os
import sys

LOOP_CPU_ENV = "CONSOLE_LOOP_CPU"


def allowed_cpus() -> set[int]:
    """The CPUs this thread may run on (all of them where the platform cannot tell)."""
    try:
        return set(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return set(range(os.cpu_count() or 1))


def loop_cpu(setting: str | None = None, allowed: set[int] | None = None) -> int | None:
    """The CPU for the loop process under ``setting`` (default: ``$CONSOLE_LOOP_CPU``), or None."""
    if setting is None:
        setting = os.environ.get(LOOP_CPU_ENV, "auto")
    setting = setting.strip().lower() or "auto"
    cpus = allowed_cpus() if allowed is None else set(allowed)
    if setting == "off":
        return None
    if setting == "auto":
        return max(cpus) if len(cpus) >= 2 else None
    try:
        cpu = int(setting)
    except ValueError:
        print(f"{LOOP_CPU_ENV}={setting!r} is not auto, off or a CPU number: not pinning", file=sys.stderr)
        return None
    if cpu not in cpus or len(cpus) < 2:
        print(
            f"{LOOP_CPU_ENV}={cpu}: not one of this console's CPUs {sorted(cpus)}: not pinning",
            file=sys.stderr,
        )
        return None
    return cpu


def pin_to(cpu: int | None) -> int | None:
    """Run the calling process's current thread on ``cpu`` only; the CPU it got, or None."""
    if cpu is None:
        return None
    try:
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError, ValueError):
        return None
    return cpu


def keep_off(cpu: int | None) -> None:
    """Keep the calling thread off ``cpu`` (Linux sets affinity per thread); nothing if that leaves none."""
    if cpu is None:
        return
    rest = allowed_cpus() - {cpu}
    if not rest:
        return
    try:
        os.sched_setaffinity(0, rest)
    except (AttributeError, OSError, ValueError):
        pass
