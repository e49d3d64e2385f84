"""The ``/tactile`` channel: the taxel frames the master received during a palpation scene.

The world logs each frame once, on the tick it reaches the master
(:class:`console.sim.tactile_log.TactileLog`); the runner drains
the log with the rows, and the recorder writes one message per drained chunk (about 10 frames at 1 kHz),
column-major like ``/loop/samples``. A recording without a palpation scene has no ``/tactile`` channel, and
:meth:`console.record.Recording.tactile` gives no frames for it.

A frame: ``time_s`` (loop time the slave's taxels measured it), ``received_s`` (loop time at the end of the
tick it reached the master), ``pressure_kpa`` (``rows x cols``, row-major).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from console.record.channels import TACTILE, encode_arrays
from console.record.rows import RecordingError
from console.sim.tactile_log import HEAD

TOPIC = TACTILE

_NUMBER = {"type": ["number", "null"]}

TITLE = "console.TactileFrames"
SCHEMA = {
    "title": TITLE,
    "description": "Taxel frames as the master received them (palpation scenes only), one message per "
    "drained chunk: time_s (measured by the slave), received_s (reached the master), pressure_kpa (one "
    "row-major array of rows x cols per frame).",
    "type": "object",
    "properties": {
        "sample_index": {"type": "integer", "minimum": 0, "description": "the chunk's first row"},
        "n": {"type": "integer", "minimum": 1, "description": "frames in this message"},
        "rows": {"type": "integer", "minimum": 1},
        "cols": {"type": "integer", "minimum": 1},
        "time_s": {"type": "array", "items": _NUMBER},
        "received_s": {"type": "array", "items": _NUMBER},
        "pressure_kpa": {"type": "array", "items": {"type": "array", "items": _NUMBER}},
    },
    "required": ["sample_index", "n", "rows", "cols", "time_s", "received_s", "pressure_kpa"],
}


@dataclass(frozen=True)
class TactileFrames:
    """A recording's tactile frames: ``time_s`` and ``received_s`` ``(n,)``, ``pressure_kpa``
    ``(n, rows, cols)``."""

    time_s: np.ndarray
    received_s: np.ndarray
    pressure_kpa: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.time_s)
        assert self.received_s.shape == (n,), f"received_s: shape should be ({n},)"
        assert self.pressure_kpa.ndim == 3 and len(self.pressure_kpa) == n, "pressure_kpa: (n, rows, cols)"

    @property
    def n(self) -> int:
        return len(self.time_s)

    def received_by(self, t_s: float) -> TactileFrames:
        """The frames that reached the master by loop time ``t_s``."""
        keep = self.received_s <= t_s
        return TactileFrames(self.time_s[keep], self.received_s[keep], self.pressure_kpa[keep])

    @classmethod
    def empty(cls) -> TactileFrames:
        return cls(np.empty(0), np.empty(0), np.empty((0, 0, 0)))


def encode(sample_index: int, chunk: dict) -> bytes:
    """One ``/tactile`` message from a drained :class:`TactileLog` chunk."""
    frames = np.asarray(chunk["frames"], dtype=float)
    assert frames.ndim == 2 and frames.shape[1] == HEAD + chunk["rows"] * chunk["cols"], "frames: bad shape"
    msg: dict[str, Any] = {
        "sample_index": int(sample_index), "n": len(frames), "rows": int(chunk["rows"]),
        "cols": int(chunk["cols"]), "time_s": frames[:, 0], "received_s": frames[:, 1],
        "pressure_kpa": frames[:, HEAD:],
    }  # fmt: skip
    return encode_arrays(msg)


def decode(messages: list[dict], name: str) -> TactileFrames:
    """Stack decoded ``/tactile`` messages (a file's, in order) into frames."""
    if not messages:
        return TactileFrames.empty()
    try:
        rows, cols = int(messages[0]["rows"]), int(messages[0]["cols"])
        t = np.array([v for m in messages for v in m["time_s"]], dtype=float)
        r = np.array([v for m in messages for v in m["received_s"]], dtype=float)
        p = np.array([v for m in messages for v in m["pressure_kpa"]], dtype=float).reshape(-1, rows, cols)
        if not len(t) == len(r) == len(p):
            raise ValueError("frame counts differ")
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(f"{name}: a {TOPIC} message is malformed ({exc})") from None
    return TactileFrames(t, r, p)
