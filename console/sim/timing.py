"""Loop timing statistics: achieved rate, period and compute-time percentiles over a sliding window."""

from __future__ import annotations

import numpy as np

#: Statistics cover the last this many ticks (one second at 1 kHz).
WINDOW_TICKS = 1000
#: Below this fraction of its nominal rate the loop is degraded: simulated time falls behind the clock, so a
#: delay of D ms is felt as more than D ms, and every reader is told (``loop.degraded``).
DEGRADED_BELOW_FRACTION = 0.99
#: Ticks measured before the rate is judged (a start-up is not a degradation).
DEGRADED_AFTER_TICKS = 200


class TickStats:
    """Ring buffers of tick-to-tick periods and step compute times (seconds)."""

    def __init__(self, window: int = WINDOW_TICKS, nominal_dt_s: float | None = None):
        self.nominal_dt_s = nominal_dt_s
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
        rate = 1.0 / mean if mean > 0 else 0.0
        out = {
            "rate_hz": rate,
            "step_p99_ms": float(np.percentile(period, 99) * 1e3),
            "compute_p99_ms": float(np.percentile(self.compute_s[:n], 99) * 1e3),
            "overruns": self.overruns,
            "ticks": self.count,
        }
        if self.nominal_dt_s:
            factor = rate * self.nominal_dt_s  # simulated seconds per second of the clock
            out["real_time_factor"] = factor
            out["degraded"] = bool(n >= DEGRADED_AFTER_TICKS and factor < DEGRADED_BELOW_FRACTION)
        return out
