"""Helpers for link tests over real processes: emulators on free loopback ports, real-time stepping."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import time

#: An emulator imports numpy and scipy: on a loaded two-core machine that takes a few seconds.
START_TIMEOUT_S = 30.0
#: A loaded two-core machine can stall a process past the 30 ms watchdog now and then. Such a run says
#: nothing about the link (a trip never moves the robot: test_watchdog), so it is run again, afresh.
ATTEMPTS = 3


def without_flaps(run, attempts: int = ATTEMPTS):
    """``run()`` returns ``(result, watchdog_trips)`` and starts its own processes; repeated while the
    watchdog tripped. The last result."""
    for _ in range(attempts):
        result, trips = run()
        if trips == 0:
            break
    return result


def udp_port() -> int:
    """A loopback UDP port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Emulator:
    """``python -m console emulate ...`` in its own process; ``kill`` is a crash, ``stop`` a Ctrl-C."""

    def __init__(self, *args: str):
        self.args = [str(a) for a in args]
        self.proc: subprocess.Popen | None = None
        self.banner = ""

    def start(self) -> Emulator:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "console", "emulate", *self.args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        ready, _, _ = select.select([self.proc.stdout], [], [], START_TIMEOUT_S)
        if not ready:
            self.kill()
            raise TimeoutError(f"emulator {self.args} did not start in {START_TIMEOUT_S} s")
        self.banner = self.proc.stdout.readline()
        if "emulated" not in self.banner:
            err = self.proc.stderr.read() if self.proc.poll() is not None else ""
            raise RuntimeError(f"emulator {self.args} failed: {self.banner} {err}")
        return self

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def stop(self, timeout_s: float = 10.0) -> tuple[int, str, str]:
        """Ctrl-C; the exit code and the rest of stdout and stderr."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGINT)
        out, err = self.proc.communicate(timeout=timeout_s)
        return self.proc.returncode, out, err

    def last_stats(self, out: str) -> dict:
        lines = [line for line in out.splitlines() if line.startswith("{")]
        return json.loads(lines[-1])

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.kill()


def step_realtime(world, seconds: float, each=None) -> None:
    """Step ``world`` at its own rate against the wall clock (a real device does not wait), sleeping
    between ticks; ``each(i)`` after every tick."""
    dt = world.params.dt_s
    t_next = time.perf_counter()
    for i in range(round(seconds / dt)):
        world.step()
        if each is not None:
            each(i)
        t_next += dt
        delay = t_next - time.perf_counter()
        if delay > 3e-4:
            time.sleep(delay - 2e-4)  # sleeps overshoot by ~0.1 ms; being a little late is caught up
        elif delay < -0.02:
            t_next = time.perf_counter()  # far behind (a loaded machine): re-sync, do not burst


def tip(world):
    return world.slave.T_measured[:3, 3].copy()
