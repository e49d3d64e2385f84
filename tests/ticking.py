"""A stand-in loop that ticks on its own, as the loop process does: for commands that wait for the world to
move (the camera arm's step to a second view)."""

from __future__ import annotations

import contextlib
import threading
import time


@contextlib.contextmanager
def ticking(loop, ticks: int = 10, period_s: float = 0.002):
    """``loop.run(ticks)`` over and over in a thread while the block runs (about real time, or faster)."""
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            loop.run(ticks)
            time.sleep(period_s)

    thread = threading.Thread(target=run, daemon=True, name="ticking-loop")
    thread.start()
    try:
        yield loop
    finally:
        stop.set()
        thread.join(5.0)
