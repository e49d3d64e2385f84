"""The loop's timing as the benchmark rows read it: one snapshot a second, its rate and step period."""

from __future__ import annotations

import time


def loop_readings(loop, readings: int) -> tuple[float, float]:
    """The loop's lowest one-second rate (Hz) and highest step period p99 (ms) over ``readings`` seconds,
    read from its snapshot once a second."""
    rates, p99s = [], []
    for _ in range(readings):
        time.sleep(1.0)
        stats = loop.snapshot()["loop"]
        rates.append(float(stats["rate_hz"]))
        p99s.append(float(stats["step_p99_ms"]))
    return min(rates), max(p99s)
