"""The master handle gizmo: the operator's hand, in the browser.

Dragging the gizmo sets where the operator *means* the handle to be (``SetMasterTarget``, master base frame);
the simulated hand pulls the handle towards it through its own impedance, so the force displayed to the
operator visibly holds the handle back from the gizmo. While nobody drags, the gizmo follows the loop's
target (so a reset, a clutch re-alignment or a script moves it in every browser).

One browser drives at a time: the one that grabbed the gizmo last, while nobody else holds it. A drag that
starts while another browser holds the gizmo moves nothing (that browser is told who drives); a grab when
nobody holds it makes that browser the driver, and the one that drove before is told.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import cast

import numpy as np
import viser

from console.sim.commands import SetMasterTarget
from console.ui.scene import MASTER_BASE

#: After a drag the loop's target lags the last command by a few snapshots; following it again before it
#: catches up would snap the gizmo back for a frame. Wait for the target to arrive, at most this long (s).
SETTLE_S = 0.5
#: The master's gizmo in the scene.
GIZMO_NODE = f"{MASTER_BASE}/operator_target"
#: The loop's target counts as arrived within this distance of the last sent one (m).
SETTLE_M = 1e-4


class HandleGizmo:
    def __init__(self, server: viser.ViserServer, loop, *, scale_m: float = 0.07, sign=None, may_drive=None):
        self._loop = loop
        #: ``sign(command, who)`` and ``may_drive(who)``: signed-in browsers (console.ui.control_lease); a
        #: browser that may not drive moves nothing, whatever it drags.
        self._sign = sign if sign is not None else (lambda command, _who: command)
        self._may_drive = may_drive if may_drive is not None else (lambda _who: True)
        self._lock = threading.Lock()
        self._dragging: set[int | None] = set()
        self._last_sent: tuple[np.ndarray, float] | None = None
        #: The browser (viser client id) whose drags move the master, since when (monotonic s).
        self.driver: int | None = None
        self.driver_since: float | None = None
        self.refused = 0  # drag events of a browser that was not driving (tests)
        #: ``on_refused(who, driver)`` and ``on_driver(previous, new)``: for the browsers' notices.
        self.on_refused: Callable[[int | None, int | None], None] | None = None
        self.on_driver: Callable[[int | None, int | None], None] | None = None
        # Translation only by default: a first drag that catches a rotation ring turns the handle (and the
        # tool) by tens of degrees; rotating is a choice (:meth:`allow_rotation`, the panel's checkbox).
        self.controls = server.scene.add_transform_controls(
            GIZMO_NODE, scale=scale_m, line_width=2.0, depth_test=False, opacity=0.9,
            disable_rotations=True,
        )  # fmt: skip
        self.sent = 0  # commands sent (tests, benchmarks)
        self.controls.on_update(self._on_update)

    def allow_rotation(self, allowed: bool) -> None:
        """Show (True) or hide the gizmo's rotation rings in every browser."""
        self.controls.disable_rotations = not allowed

    @property
    def rotation_allowed(self) -> bool:
        return not self.controls.disable_rotations

    async def _on_update(self, event: viser.TransformControlsEvent) -> None:
        # async: runs on viser's event loop in arrival order, so "end" never overtakes an "update".
        # Putting a command on the loop's queue does not block.
        self.drag(event.phase, event.client_id, event.target.position, event.target.wxyz)

    def drag(self, phase: str, who: int | None, position, wxyz) -> None:
        """A drag event of browser ``who``: sent to the loop if that browser drives (see the module)."""
        notice = refused = None
        if not self._may_drive(who):
            self.refused += 1
            if phase == "start" and self.on_refused is not None:
                self.on_refused(who, self.driver)
            return
        with self._lock:
            held_by_other = bool(self._dragging - {who})
            if phase == "start" and not held_by_other:
                if self.driver != who:
                    notice = (self.driver, who)
                    self.driver, self.driver_since = who, time.monotonic()
                self._dragging = {who}
            allowed = who == self.driver and not held_by_other
            if not allowed:
                self.refused += 1
                refused = (who, self.driver) if phase == "start" else None
            else:
                if phase == "end":
                    self._dragging.discard(who)
                p = np.asarray(position, dtype=float)
                q = np.asarray(wxyz, dtype=float)
                self._last_sent = (p, time.monotonic())
        if not allowed:
            if refused is not None and self.on_refused is not None:
                self.on_refused(*refused)
            return
        # viser's drag gives a 3-vector position and a wxyz quaternion.
        position_m = cast(tuple[float, float, float], tuple(map(float, p)))
        wxyz_q = cast(tuple[float, float, float, float], tuple(map(float, q)))
        self._loop.send(self._sign(SetMasterTarget(position_m, wxyz_q), who))
        self.sent += 1
        if notice is not None and self.on_driver is not None:
            self.on_driver(*notice)

    def forget(self, who: int) -> None:
        """A browser that left: it neither holds the gizmo nor drives any longer."""
        with self._lock:
            self._dragging.discard(who)
            if self.driver == who:
                self.driver, self.driver_since = None, None

    @property
    def dragging(self) -> bool:
        return bool(self._dragging)

    def update(self, snap: dict) -> None:
        """Follow the loop's target unless a drag is on or its last command has not arrived yet."""
        target = snap["master"]["target"]
        p = np.asarray(target["position_m"], dtype=float)
        with self._lock:
            if self._dragging:
                return
            if self._last_sent is not None:
                sent, t = self._last_sent
                if np.linalg.norm(p - sent) > SETTLE_M and time.monotonic() - t < SETTLE_S:
                    return
                self._last_sent = None
        self.controls.position = p
        self.controls.wxyz = np.asarray(target["wxyz"], dtype=float)
