"""The taxel frames the master received, logged tick by tick between drains (recorded on ``/tactile``, see
:mod:`console.record.tactile`)."""

from __future__ import annotations

import numpy as np

#: Columns of a logged frame before the taxels: measured time, received time.
HEAD = 2


class TactileLog:
    """Frames accumulated between drains (mutable: the loop's). Grows if a drain is late, never drops one."""

    def __init__(self, rows: int, cols: int, capacity: int = 32):
        self.rows, self.cols = int(rows), int(cols)
        self._buf = np.zeros((capacity, HEAD + self.rows * self.cols))
        self.n = 0

    def add(self, received_s: float, frame: np.ndarray) -> None:
        """One frame as received: ``frame`` is the channel's row (taxels, then the measured stamp)."""
        if self.n == len(self._buf):
            self._buf = np.concatenate([self._buf, np.zeros_like(self._buf)])
        row = self._buf[self.n]
        row[0], row[1] = frame[-1], received_s
        row[HEAD:] = frame[:-1]
        self.n += 1

    def drain(self) -> dict | None:
        """``{"rows", "cols", "frames"}`` with ``frames`` ``(k, HEAD + rows * cols)``, or None if empty."""
        if self.n == 0:
            return None
        out = self._buf[: self.n].copy()
        self.n = 0
        return {"rows": self.rows, "cols": self.cols, "frames": out}
