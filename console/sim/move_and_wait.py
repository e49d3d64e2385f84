"""A scripted operator for direct teleoperation under delay: the move-and-wait strategy.

Ferrell (1965) found that operators facing a delayed loop stop closing it continuously: they make an
open-loop move, wait until the remote picture shows its result, and correct; the task time grows with the
number of such cycles times the round trip (Sheridan 1993; the report's section 5.3). This model does the
same through the console, and only through what an operator has:

- **sight**: the tool tip as the remote video shows it, one backward delay old (:attr:`Operator.seen`);
- **the confirmation** of the shared-control mode (``assist.confirmed``: the slave settled on the master's
  last command and the news came back, one round trip after the handle stopped); without it, the wait ends
  :data:`CONFIRM_TIMEOUT_S` after the round trip the console displays;
- **touch**: the force the master renders (the controller's feedback, as delayed as the channel makes it),
  along the tissue's inward normal at the point, which the operator sees on the organ;
- **the hand-eye mapping**: the motion scale and registration the console shows, to turn a tool-tip
  displacement into a handle displacement.

Per point: moves of :data:`MOVE_FRACTION` of the seen error (the whole of it once within :data:`FINE_M`) at
the tool-tip speed :data:`SPEED_M_S` on a minimum-jerk profile, each followed by a wait and a look, until
the seen tip is within :data:`TOLERANCE_M`; then press steps along the normal: a probe of
:data:`PROBE_M`, then steps sized from the force felt per depth pushed so far (a secant estimate of the
stiffness the hand feels), scaled by :data:`PRESS_CAUTION`, each followed by a wait, until the felt force is
within :data:`PRESS_BAND_N` of the goal; a hold of :data:`HOLD_S` with the handle still; a release back to
the point above the tissue; the next point. After the last release the operator waits for the confirmation
that the tool left the tissue. Each look costs a reaction time :data:`REACTION_S`.

References: Ferrell 1965 (move-and-wait under delay); Sheridan 1993 (space teleoperation through time
delay: review and prognosis); Flash & Hogan 1985 (minimum-jerk moves).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from console.teleop.plans import MIN_JERK_PEAK, min_jerk

#: Peak tool-tip speed of a move (m/s); the supervisory plan of the same task uses it too.
SPEED_M_S = 0.02
#: Tool-tip speed of a press step (m/s); a release goes at the speed of a move.
PRESS_SPEED_M_S = 0.01
#: A move covers this fraction of the seen error (an operator undershoots rather than hit the tissue) ...
MOVE_FRACTION = 0.8
#: ... and the whole of it once the seen error is below this (m).
FINE_M = 3e-3
#: The point counts as reached once the seen tip is this close (m).
TOLERANCE_M = 1e-3
#: First press step past the surface the operator sees (m), repeated while no force is felt.
PROBE_M = 2e-3
#: Press steps are this fraction of the secant estimate (the operator prefers to fall short).
PRESS_CAUTION = 0.7
#: The press is done once the felt force is within this of the goal (N).
PRESS_BAND_N = 0.2
#: A felt force above this counts as contact (N).
CONTACT_N = 0.1
#: Deepest the operator pushes the tool past the point as the video shows it (m). The handle may go further:
#: by as much as the seen tip lags the command (a compliant coupling such as wave variables holds the slave
#: millimetres short of the master while it presses), since the operator judges the depth on the screen.
PRESS_DEPTH_MAX_M = 0.015
#: ... and never the handle further than this past the point, whatever the screen shows (m).
HANDLE_DEPTH_MAX_M = 0.03
#: Hold at each point with the handle still (s).
HOLD_S = 0.5
#: Time to look at the picture and decide, after the confirmation (s).
REACTION_S = 0.2
#: Without a confirmation, the wait ends this long after the displayed round trip (s).
CONFIRM_TIMEOUT_S = 1.5
#: A press step's wait ends once the round trip has passed and the felt force has changed by less than
#: this over the last REACTION_S (N): the hand, pushed back by the feedback, never settles on its target.
STEADY_N = 0.05

#: Phases, in the order of one point (``done`` at the end of the task).
PHASES = ("move", "wait", "press", "press_wait", "hold", "release", "final_wait", "done")


class Operator:
    """The move-and-wait operator of one task: ``points`` (fulcrum frame, each above the tissue) and the
    tissue's inward unit ``normals`` there, ``force_n`` the press goal. Mutable; call :meth:`act` before
    each tick of the world and :meth:`observe` after it."""

    def __init__(
        self, world, points: np.ndarray, normals: np.ndarray, force_n: float, clearance_m: float
    ) -> None:
        assert points.shape == normals.shape and points.shape[1:] == (3,), "Shape should be (n, 3)"
        self.points = points
        self.normals = normals
        self.force_n = force_n
        self.clearance_m = clearance_m  # how far above the surface the points are, as the video shows
        self.dt_s = world.params.dt_s
        d = world.config.delay_ms
        self.round_trip_s = (d.forward + d.backward) * 1e-3
        lag = max(round(d.backward * 1e-3 / self.dt_s), 0)
        self._video: deque[np.ndarray] = deque(maxlen=lag + 1)
        self._felt: deque[float] = deque(maxlen=max(round(REACTION_S / self.dt_s), 1))
        self.index = 0
        self.observe(world)
        self.believed = self.seen.copy()
        self.target = world.target_p
        self.phase = "move"
        self._move: tuple | None = None
        self._wait_from_s = 0.0
        self._confirmed_at_s: float | None = None
        self._depth_m = 0.0
        self._presses: list[tuple[float, float]] = []
        self._hold_from_s = 0.0
        self.done_s: float | None = None
        self.looks = 0
        self._begin_approach(world)

    # what the operator has ----------------------------------------------------------------------------
    def observe(self, world) -> None:
        """One video frame: the slave's tip as it is now, shown a backward delay later."""
        self._video.append(world.slave.T_measured[:3, 3].copy())
        self._felt.append(self.felt_n(world))

    @property
    def seen(self) -> np.ndarray:
        return self._video[0]

    def felt_n(self, world) -> float:
        """The force the handle renders, along the point's inward normal (N)."""
        return max(float(world.f_m @ self.normals[min(self.index, len(self.points) - 1)]), 0.0)

    # the tick -----------------------------------------------------------------------------------------
    def act(self, world) -> None:
        t = world.t_s
        if self.phase in ("move", "press", "release"):
            self._follow(world, t)
        elif self.phase in ("wait", "press_wait", "final_wait"):
            if self._waited(world, t):
                self._look(world, t)
        elif self.phase == "hold" and t - self._hold_from_s >= HOLD_S:
            self._start_move(world, self.points[self.index] - self.believed, SPEED_M_S, "release")

    def _start_move(self, world, d_tip_m: np.ndarray, speed_m_s: float, phase: str) -> None:
        """A handle move that displaces the tool tip by ``d_tip_m`` (fulcrum frame) as the mapping goes."""
        m = world.mapping
        d_handle = m.R_slave_master.T @ d_tip_m / m.motion_scale
        length = float(np.linalg.norm(d_tip_m))
        duration = max(MIN_JERK_PEAK * length / speed_m_s, self.dt_s)
        self._move = (np.array(self.target, dtype=float), d_handle, world.t_s, duration)
        self.believed = self.believed + d_tip_m
        self.phase = phase

    def _follow(self, world, t: float) -> None:
        assert self._move is not None
        start, d, t0, duration = self._move
        s = (t - t0) / duration
        if s < 1.0:
            world.set_target(start + min_jerk(s)[0] * d)
            return
        self.target = start + d  # one array from here on: the console sees the handle settle on it
        world.set_target(self.target)
        self._move = None
        if self.phase == "move":
            self._begin_wait(t, "wait")
        elif self.phase == "press":
            self._begin_wait(t, "press_wait")
        elif self.index + 1 < len(self.points):  # released: on to the next point without a look
            self.index += 1
            self._begin_approach(world)
        else:
            self._begin_wait(t, "final_wait")

    def _begin_wait(self, t: float, phase: str) -> None:
        self.phase = phase
        self._wait_from_s = t
        self._confirmed_at_s = None

    def _waited(self, world, t: float) -> bool:
        waited = t - self._wait_from_s
        if self.phase == "press_wait":
            steady = max(self._felt) - min(self._felt) < STEADY_N
            return waited >= self.round_trip_s + CONFIRM_TIMEOUT_S or (
                steady and waited >= self.round_trip_s + REACTION_S
            )
        sup = world.supervisory
        confirmed = sup.confirmed_s is not None and sup.confirmed_s >= self._wait_from_s
        if confirmed and self._confirmed_at_s is None:
            self._confirmed_at_s = t
        if self._confirmed_at_s is not None:
            return t - self._confirmed_at_s >= REACTION_S
        return waited >= self.round_trip_s + CONFIRM_TIMEOUT_S

    def _look(self, world, t: float) -> None:
        self.looks += 1
        if self.phase == "final_wait":
            self.phase, self.done_s = "done", t
            return
        if self.phase == "wait":
            self.believed = self.seen.copy()
            self._begin_approach(world)
            return
        f = self.felt_n(world)
        if abs(f - self.force_n) <= PRESS_BAND_N:
            self.phase, self._hold_from_s = "hold", t
            return
        self._press_step(world, f)

    def _begin_approach(self, world) -> None:
        err = self.points[self.index] - self.believed
        dist = float(np.linalg.norm(err))
        if dist <= TOLERANCE_M:
            self._depth_m = 0.0
            self._presses = []
            self._press_step(world, 0.0)
            return
        step = err if dist <= FINE_M else MOVE_FRACTION * err
        self._start_move(world, step, SPEED_M_S, "move")

    def _press_step(self, world, felt_n: float) -> None:
        """The next press depth from the force felt at this one (a secant on the depths pushed so far)."""
        if self._presses or felt_n > 0.0:
            self._presses.append((self._depth_m, felt_n))
        touching = [(d, f) for d, f in self._presses if f > CONTACT_N]
        if not touching:
            depth = max(self._depth_m, self.clearance_m) + PROBE_M
        else:
            d1, f1 = touching[-1]
            d0, f0 = touching[-2] if len(touching) > 1 else (self.clearance_m, 0.0)
            k = (f1 - f0) / (d1 - d0) if abs(d1 - d0) > 1e-5 else math.inf
            k = k if k > 10.0 else 10.0
            depth = d1 + PRESS_CAUTION * (self.force_n - f1) / k
        n = self.normals[self.index]
        seen_depth = float((self.seen - self.points[self.index]) @ n)
        lag = max(self._depth_m - seen_depth, 0.0)
        depth = min(max(depth, 0.0), PRESS_DEPTH_MAX_M + lag, HANDLE_DEPTH_MAX_M)
        tip = self.points[self.index] + depth * n
        self._depth_m = depth
        self._start_move(world, tip - self.believed, PRESS_SPEED_M_S, "press")
