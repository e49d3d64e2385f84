"""Loop timing statistics: achieved rate, period and compute-time percentiles over a sliding window."""

from __future__ import annotations

import numpy as np

#: Statistics cover the last this many ticks (one second at 1 kHz).
WINDOW_TICKS = 1000


class TickStats:
    """Ring buffers of tick-to-tick periods and step compute times (seconds)."""

    def __init__(self, window: int = WINDOW_TICKS):
        self.period_s = np.zeros(window)
        self.compute_s = np.zeros(window)
        self.count = 0
        self.overruns = 0
        self.window = window

    def add(self, period_s: float, compute_s: float) -> None:
        i = self.count % self.window
        self.period_s[i] = period_s
        self.compute_s[i] = compute_s
        self.count += 1

    def summary(self) -> dict:
        n = min(self.count, self.window)
        if n == 0:
            return {
                "rate_hz": 0.0,
                "step_p99_ms": 0.0,
                "compute_p99_ms": 0.0,
                "overruns": self.overruns,
                "ticks": 0,
            }
        period = self.period_s[:n]
        mean = float(period.mean())
        return {
            "rate_hz": 1.0 / mean if mean > 0 else 0.0,
            "step_p99_ms": float(np.percentile(period, 99) * 1e3),
            "compute_p99_ms": float(np.percentile(self.compute_s[:n], 99) * 1e3),
            "overruns": self.overruns,
            "ticks": self.count,
        }
