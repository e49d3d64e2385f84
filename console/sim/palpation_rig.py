"""The palpation scene in the loop: the patch the slave presses, its tactile array, and the tactile loop's
backward channel.

When a scene is set (``PATCH /api/tissue``) the tissue is a flat patch with buried inclusions
(:mod:`console.plant.palpation`); the contact force on the slave is the integral of the pressure over the
tool's face, along the patch's outward normal. The taxels (:mod:`console.plant.tactile`) sample that
pressure at their rate; each frame goes back to the master through a channel of its own with the delay,
jitter and loss of the force channel, so the master sees a frame one backward delay after the slave
measured it. The rig keeps the latest frame the master received, and the stiffness map of where the tool
pressed (built on the slave's side, where the indentation is known).

The patch frame is the fulcrum frame moved to the patch's centre: its z axis (into the body) is the depth
below the surface, so ``R_fulcrum_patch`` is the identity.

References: Cavusoglu 1997, chapter 1 (the force loop and the tactile loop of the control design).
"""

from __future__ import annotations

import math

import numpy as np

from console.plant import palpation as palp
from console.plant import tactile as tac
from console.plant import tissue as tissue_mod
from console.sim.orientation import shaft_rotation
from console.sim.tactile_log import TactileLog
from console.teleop import channel as chan

#: The patch's centre in the fulcrum frame: where the default tissue's top is, 12 mm below the resting tip.
P_FULCRUM_PATCH = np.array([0.0, 0.0, 0.112])
#: The patch's outward normal in the fulcrum frame (toward the fulcrum).
_OUTWARD = np.array([0.0, 0.0, -1.0])
_OUTWARD.flags.writeable = False
#: Ticks between the stiffness map's updates (100 Hz: the map fills as the tool moves, not per tick).
MAP_EVERY_TICKS = 10


class PalpationRig:
    """One palpation scene's state in the loop (mutable: the world's alone)."""

    def __init__(
        self,
        scene: str,
        inclusions: tuple[palp.Inclusion, ...],
        *,
        seed: int = 0,
        revealed: bool = True,
        array: tac.TactileArray | None = None,
    ):
        self.scene = scene
        self.seed = seed
        self.revealed = revealed
        self.patch = palp.Patch(tuple(inclusions))
        self.array = array or tac.TactileArray()
        self.presser = palp.Presser(self.patch, self.array.face)
        self.surface = tissue_mod.Plane(point_m=P_FULCRUM_PATCH.copy(), normal=_OUTWARD.copy())
        self.rng = np.random.default_rng(seed)
        self.map = tac.StiffnessMap(self.patch.half_size_m)
        f = self.array.face
        pts = f.sample_points_m().reshape(f.rows, f.subsamples, f.cols, f.subsamples, 2)
        self._cells_m = pts.mean(axis=(1, 3)).reshape(-1, 2)  # the taxels' centres on the face
        self.last_press: palp.Press | None = None
        self.ch: chan.Channel | None = None
        #: The frames the master received since the last drain (recorded on ``/tactile``).
        self.log = TactileLog(self.array.face.rows, self.array.face.cols)
        self._logged_stamp = -math.inf

    # channel ------------------------------------------------------------------------------------------
    def restart(self, w) -> None:
        """A new tactile channel (the world homed, its channels rebuilt): the master has no frame yet."""
        f = self.array.face
        n = f.rows * f.cols
        init = np.zeros((1, n + 1))
        init[0, n] = -math.inf  # the stamp of no frame
        dt = w.params.dt_s
        jitter = round(chan.MAX_JITTER_MS * 1e-3 / dt)
        capacity = int(chan.delay_samples_from_ms(chan.MAX_DELAY_MS, dt)) + jitter
        delay = chan.delay_samples_from_ms(w.config.delay_ms.backward, dt)
        self.ch = chan.make_channel(init, delay, capacity_samples=capacity, rng=self.rng, max_skip=1)
        self.set_noise(w)
        self.every = self.array.every_ticks(dt)
        self._sent_row = init.copy()  # one array the channel reads every tick, filled in place
        self.sent = self._sent_row[0]
        self.received = init[0]
        self.last_press = None
        self.log = TactileLog(f.rows, f.cols)  # a new array may have another size; old frames are gone
        self._logged_stamp = -math.inf

    def set_delay(self, delay_samples) -> None:
        if self.ch is not None:
            chan.set_delay(self.ch, delay_samples)

    def set_noise(self, w) -> None:
        if self.ch is not None:
            self.ch.jitter_max = round(w.config.jitter_ms * 1e-3 / w.params.dt_s)
            self.ch.loss_prob = float(w.config.loss)

    # the tick -----------------------------------------------------------------------------------------
    def touch(self, p_fulcrum_tip: np.ndarray, stiffness_n_per_m: float) -> tissue_mod.Contact:
        """The face pressed at the tool tip (the face's centre, square to the shaft): the contact the
        slave feels, the integral of the pressure along the patch's outward normal."""
        p_patch = p_fulcrum_tip - P_FULCRUM_PATCH
        R = shaft_rotation(p_fulcrum_tip)
        pr = self.presser.press(stiffness_n_per_m, p_patch, R)
        self.last_press, self._R_face, self._p_face = pr, R, p_patch
        depth = float(p_patch[2])
        return tissue_mod.Contact(
            _OUTWARD * pr.force_n, np.float64(depth), _OUTWARD.copy(), np.bool_(pr.force_n > 0.0)
        )

    def after_tick(self, w) -> None:
        """The taxels sample (at their rate) and the frame goes back to the master through the delay."""
        pr, ch = self.last_press, self.ch
        if ch is None:
            return
        if pr is not None and w.tick % self.every == 0:
            frame = self.array.read(pr.pressure_pa, self.rng)
            sent = self.sent
            sent[:-1] = frame.ravel()
            sent[-1] = w.t_s + w.params.dt_s  # the pressure of the pose this tick moved to
            if w.tick % MAP_EVERY_TICKS == 0:
                self._add_to_map(w, frame, pr)
        self.received = received = chan.step(ch, self._sent_row)[0].copy()
        stamp = received[-1]
        if stamp != self._logged_stamp and stamp > -math.inf:  # a new frame reached the master
            self._logged_stamp = stamp
            self.log.add(w.t_s + w.params.dt_s, received)  # the time of this tick's row

    def _add_to_map(self, w, frame: np.ndarray, pr: palp.Press) -> None:
        pressed = pr.indentation_m >= tac.MIN_INDENTATION_M
        if not pressed.any():
            return
        k_area = w.config.tissue.stiffness_n_per_m / self.array.face.area_m2
        ratio = tac.stiffness_estimate(frame, pr.indentation_m, k_area)
        q = self._p_face + self._cells_m @ self._R_face[:, :2].T
        self.map.add(q[:, 0], q[:, 1], ratio.ravel())

    # reading ------------------------------------------------------------------------------------------
    def frame_json(self, t_s: float) -> dict:
        """The latest frame the master received: pressure (kPa, rows x cols), when the slave measured it
        and how old it is now (None before the first frame arrives)."""
        f = self.array.face
        n = f.rows * f.cols
        stamp = float(self.received[n])
        have = math.isfinite(stamp)
        rows = self.received[:n].reshape(f.rows, f.cols).tolist() if have else None
        return {
            "pressure_kpa": rows, "time_s": stamp if have else None,
            "age_ms": 1e3 * (t_s - stamp) if have else None,
            "rows": f.rows, "cols": f.cols, "size_m": list(f.size_m), "rate_hz": self.array.rate_hz,
            "scene": self.scene,
        }  # fmt: skip

    def tissue_json(self) -> dict:
        """The scene for readers: its patch, and its inclusions unless hidden."""
        return {
            "scene": self.scene,
            "revealed": self.revealed,
            "inclusions": [i.to_json() for i in self.patch.inclusions] if self.revealed else None,
            "patch": {"origin_m": P_FULCRUM_PATCH.tolist(), "half_size_m": self.patch.half_size_m,
                      "thickness_m": self.patch.thickness_m,
                      "frame": "fulcrum axes at origin_m: x, y along the surface, z the depth below it"},
        }  # fmt: skip

    def map_json(self) -> dict:
        """The accumulated stiffness map (``k / k_s``, indexed ``[x][y]``, null where never pressed)."""
        m = self.map.mean()
        rows = [[None if not math.isfinite(v) else v for v in row] for row in m.tolist()]
        return {
            "x_m": self.map.x_m.tolist(), "y_m": self.map.x_m.tolist(), "spacing_m": self.map.spacing_m,
            "stiffness_ratio": rows, "cells_pressed": int((self.map.count > 0).sum()),
            "frame": "patch (see GET /api/tissue)", "scene": self.scene,
        }  # fmt: skip
