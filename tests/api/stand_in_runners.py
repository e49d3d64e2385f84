"""Job runners that stand in for the real ones in spawned workers. This module imports nothing heavy, so
that a worker reaches the runner well within a test's short job timeout even on a loaded host."""

from __future__ import annotations

import os
import time


def hanging_or_dying(spec, progress):
    """Stands in for the stereo: seed 1 hangs, seed 2 kills its process."""
    progress(0.5, "pretending")
    if spec["seed"] == 2:
        os._exit(3)
    time.sleep(60)


def says_its_pid(spec, progress):
    """Fails at once with the worker's process id in its message."""
    raise ValueError(f"worker pid {os.getpid()}")
