"""The robot-held scope's picture for ``GET /api/camera/frame.png``, as late as the operator's video.

The picture is the snapshot the operator's video shows now (:func:`console.sim.snapshot_history.seen`: one
backward delay plus the video's latency old, from the loop client's history), rendered by the synthetic
laparoscope (:func:`console.vision.scope_frame.render_frame`): that moment's tissue, scope pose, field of
view and instrument. Rendering is numpy and OpenCV work of 20-40 ms at 320x256 (it runs in a worker
thread, one render at a time); the tissue's scene (0.4 s to build) is kept per tissue, and the last picture
per snapshot and size, so clients polling faster than the loop publishes cost nothing more.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from console.sim.snapshot_history import seen, video_delay_s

#: The picture's default size (px): a 5:4 video frame, small enough to render at the video's pace.
DEFAULT_SIZE_PX = (320, 256)
#: Sides accepted (px): the render time grows with the pixels (about 0.1 s at 640x512).
SIDE_RANGE_PX = (64, 640)
#: Seed of the tissue's albedo: the one a synthetic reconstruction of the tissue draws by default, so the
#: scope's picture and a reconstruction's renders show the same texture.
ALBEDO_SEED = 0
#: Tissue scenes kept (each ~25 MB of texture): the current tissue and the one before.
SCENES_KEPT = 2
#: Snapshot fields that do not change how the tissue looks.
_NOT_SEEN = ("stiffness_n_per_m",)


class NoPicture(ValueError):
    """No picture can be made now (no camera arm, no history, a tissue that cannot be rendered)."""


@dataclass(frozen=True)
class Frame:
    """One scope picture: PNG bytes, the loop time of the snapshot it shows, how late that is."""

    png: bytes
    shown_time_s: float
    delay_s: float


class ScopeFrames:
    """Renders the delayed scope picture; ``tissue_of(tissue)`` completes a snapshot's tissue for the
    renderer (a mesh's vertices: :meth:`ReconstructionManager.current_tissue`), or raises ValueError."""

    def __init__(self, tissue_of: Callable[[dict[str, Any]], dict[str, Any]]):
        self.tissue_of = tissue_of
        self._lock = threading.Lock()  # one render at a time: a burst of clients queues, it does not pile up
        self._scenes: OrderedDict[tuple, Any] = OrderedDict()
        self._last: tuple[tuple, Frame] | None = None

    def frame(self, history: Any, live: dict, size_px: tuple[int, int]) -> Frame:
        """The picture the operator sees while the loop is at ``live`` (``history``: a SnapshotHistory)."""
        if history is None:
            raise NoPicture("this loop client keeps no snapshot history: the delayed picture is unknown")
        snap = seen(history, live) or live
        key = (float(snap["time_s"]), _tissue_key(snap.get("tissue") or {}), tuple(size_px))
        with self._lock:
            if self._last is not None and self._last[0] == key:
                return self._last[1]
            out = Frame(self._render(snap, size_px), float(snap["time_s"]), video_delay_s(live))
            self._last = (key, out)
            return out

    def _render(self, snap: dict, size_px: tuple[int, int]) -> bytes:
        import cv2

        from console.vision.scope_frame import frame_inputs, render_frame

        try:
            inputs = frame_inputs(snap)
        except ValueError as exc:
            raise NoPicture(str(exc)) from None
        image = render_frame(self._scene(snap.get("tissue") or {}), inputs, size_px)
        ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise RuntimeError("PNG encoding failed")
        return np.asarray(buf).tobytes()

    def _scene(self, tissue: dict[str, Any]):
        from console.vision.tissue_scene import tissue_scene

        key = _tissue_key(tissue)
        scene = self._scenes.get(key)
        if scene is None:
            try:
                scene = tissue_scene(self.tissue_of(tissue), ALBEDO_SEED)
            except ValueError as exc:
                raise NoPicture(str(exc)) from None
            self._scenes[key] = scene
            while len(self._scenes) > SCENES_KEPT:
                self._scenes.popitem(last=False)
        return scene


def _tissue_key(tissue: dict[str, Any]) -> tuple:
    return tuple(sorted((k, repr(v)) for k, v in tissue.items() if k not in _NOT_SEEN))
