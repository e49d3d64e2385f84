"""The operator's hand the streaming benchmark rows share: the master's target circling in the horizontal
plane, so every body of both machines moves, every frame."""

from __future__ import annotations

import threading
import time

import numpy as np

#: The circle's radius (m), its frequency (Hz), and how often a new target is sent (s).
RADIUS_M, FREQUENCY_HZ, PERIOD_S = 0.02, 0.5, 0.01


class CirclingHand:
    """``CirclingHand(loop).start()`` sends targets on a thread of its own until ``stop()``."""

    def __init__(self, loop):
        self.loop = loop
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> CirclingHand:
        from console.sim.commands import SetMasterTarget

        home = np.asarray(self.loop.snapshot()["master"]["target"]["position_m"], dtype=float)

        def circle() -> None:
            t0 = time.perf_counter()
            while not self._stop.is_set():
                a = 2 * np.pi * FREQUENCY_HZ * (time.perf_counter() - t0)
                offset = RADIUS_M * np.array([np.cos(a) - 1.0, np.sin(a), 0.0])
                self.loop.send(SetMasterTarget(tuple(home + offset)))
                time.sleep(PERIOD_S)

        self._thread = threading.Thread(target=circle, daemon=True, name="bench-hand")
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
