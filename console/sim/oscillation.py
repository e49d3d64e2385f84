"""A sustained oscillation of the contact force, told apart from contact: the warning the live state and the
browser give when the loop is limit-cycling while the mode still says "following".

The watch keeps the last :data:`WINDOW_S` of the tissue force magnitude as the snapshots sample it (about
100 Hz: oscillations up to ~20 Hz, where force feedback under delay rings). It is an oscillation when, over
that window, the force swings by more than :data:`MIN_SWING_N` about its mean, crosses its mean (with a
hysteresis of a quarter of the swing) at least :data:`MIN_CYCLES` times in each direction, and the second
half of the window swings at least half as much as the first (sustained or growing, not a decaying ring).
The warning holds for :data:`HOLD_S` after the last window that met it, so it does not flicker.

Its cause is said in the terms of the two-port analysis (:func:`console.teleop.twoport.loop_delay_margin_s`,
1-DOF, hand on the master): a round trip beyond the law's margin on this tissue, or inside it (then the
sampled loop, the safety bound cycling, or the 6-DOF arm the 1-DOF model leaves out).
"""

from __future__ import annotations

import functools
import math
from collections import deque

import numpy as np

#: The window judged (s), the least swing (N) and the least number of cycles in it.
WINDOW_S = 1.5
MIN_SWING_N = 0.5
MIN_CYCLES = 3
#: The warning stays this long after the last oscillating window (s).
HOLD_S = 1.0
#: A grid fine enough for the crossing method and cheap enough to run once per configuration (~1 ms).
_OMEGA = np.geomspace(0.01, 1e4, 5000)


class OscillationWatch:
    def __init__(self) -> None:
        self._clear()

    def _clear(self) -> None:
        self._t: deque[float] = deque()
        self._f: deque[float] = deque()
        self._last_seen_s = -math.inf
        self.since_s: float | None = None
        self.frequency_hz = 0.0
        self.swing_n = 0.0

    def update(self, t_s: float, force_n: float) -> bool:
        """Take one sample (a repeated time is ignored); whether the warning is on."""
        if self._t and t_s <= self._t[-1]:
            if t_s < self._t[-1]:  # time ran back (a reset): start over
                self._clear()
            return self.active(t_s)
        self._t.append(t_s)
        self._f.append(force_n if math.isfinite(force_n) else 0.0)
        while self._t and self._t[0] < t_s - WINDOW_S:
            self._t.popleft()
            self._f.popleft()
        found = self._judge()
        if found:
            if self.since_s is None or t_s - self._last_seen_s > HOLD_S:
                self.since_s = self._t[0]
            self._last_seen_s = t_s
        elif t_s - self._last_seen_s > HOLD_S:
            self.since_s = None
        return self.active(t_s)

    def active(self, t_s: float) -> bool:
        return self.since_s is not None and t_s - self._last_seen_s <= HOLD_S

    def _judge(self) -> bool:
        if len(self._t) < 10 or self._t[-1] - self._t[0] < 0.9 * WINDOW_S:
            return False
        f = np.fromiter(self._f, float)
        swing = float(f.max() - f.min())
        if swing < MIN_SWING_N:
            return False
        mean, band = float(f.mean()), swing / 4
        ups = downs = 0
        side = 0
        for v in f:
            if v > mean + band and side <= 0:
                ups += side < 0
                side = 1
            elif v < mean - band and side >= 0:
                downs += side > 0
                side = -1
        half = len(f) // 2
        first, second = np.ptp(f[:half]), np.ptp(f[half:])
        if min(ups, downs) < MIN_CYCLES or second < 0.5 * first:
            return False
        self.swing_n = swing
        self.frequency_hz = min(ups, downs) / (self._t[-1] - self._t[0])
        return True

    def to_json(self, t_s: float, cause: str | None) -> dict:
        on = self.active(t_s)
        return {
            "active": on,
            "since_s": self.since_s if on else None,
            "frequency_hz": self.frequency_hz if on else None,
            "swing_n": self.swing_n if on else None,
            "cause": cause if on else None,
        }


def cause(controller: str, gains: dict, stiffness_n_per_m: float, round_trip_ms: float, dt_s: float,
          safety_active: bool) -> str:  # fmt: skip
    """Why the loop rings, by the two-port estimate of the law's margin on this tissue."""
    margin_ms = delay_margin_ms(controller, tuple(sorted(gains.items())), float(stiffness_n_per_m))
    sampled = round_trip_ms + 2e3 * dt_s
    where = f"{controller} on {stiffness_n_per_m:g} N/m"
    if margin_ms is None:
        return f"{where} oscillates ({controller} has no linear model to say why)"
    if math.isnan(margin_ms):
        return f"{where} is unstable even without delay (1-DOF two-port estimate): soften the gains"
    if sampled >= margin_ms:
        return (f"the round trip ({round_trip_ms:g} ms, {sampled:g} ms with the sampling) is beyond "
                f"{where}'s stability margin of about {margin_ms:.0f} ms (1-DOF two-port estimate): lower "
                "the delay or the gains, or use a delay-robust law (kff_rsc, wave)")  # fmt: skip
    if safety_active:
        return f"the force bound is cycling at its limits ({where}, inside its {margin_ms:.0f} ms margin)"
    return (f"{where} rings inside its {margin_ms:.0f} ms margin (1-DOF two-port estimate): the 6-DOF arm or "
            "the sampling, which that model leaves out")  # fmt: skip


@functools.lru_cache(maxsize=64)
def delay_margin_ms(controller: str, gains: tuple, stiffness_n_per_m: float) -> float | None:
    """The law's round-trip delay margin on the tissue (ms; inf: none; NaN: unstable without delay), or None
    for a law without a linear model. Remembered per argument set (computed once, ~1 ms)."""
    from console.sim.onedof import delay_margin_ms as margin_of
    from console.teleop.controllers import get_controller

    base = controller.split("+")[0]
    if get_controller(base).linear_model is None:
        return None
    own = {g.name for g in get_controller(base).gains_schema}
    try:
        return margin_of(base, {k: v for k, v in gains if k in own}, stiffness_n_per_m, _OMEGA)
    except ValueError:  # a grid the root count refuses for this law: no estimate
        return None
