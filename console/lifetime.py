"""Worker processes end with the console that started them.

A console killed outright (SIGKILL, an out-of-memory kill) runs none of its shutdown code, so a worker it
spawned (an experiment, a reconstruction) would be adopted by init and live on, holding a few hundred MB.
:func:`exit_with_parent` gives such a worker a thread that notices the parent's death (the parent process id
changes) and ends the worker. The loop process watches its parent in its own tick loop, so that it stops
the robot safely first (console.sim.runner).
"""

from __future__ import annotations

import os
import signal
import threading
import time

#: How often a worker looks for its parent (s).
POLL_S = 0.5


def exit_with_parent(parent_pid: int, poll_s: float = POLL_S, *, group: bool = False) -> threading.Thread:
    """Start the watcher in this (worker) process: it ends the process (status 1) once its parent, the
    process ``parent_pid`` that started it (passed in, since it may be gone before the worker runs this),
    is no longer its parent. With ``group`` it ends this process's whole process group instead (a process
    that leads one, with children of its own such as a local Dask cluster)."""

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                if group:
                    os.killpg(os.getpgid(0), signal.SIGKILL)
                os._exit(1)  # nobody is left to take the result; no state of the robot lives here
            time.sleep(poll_s)

    thread = threading.Thread(target=watch, daemon=True, name="exit-with-parent")
    thread.start()
    return thread
