"""The loop's 1 kHz record: one row of floats per tick, drained in chunks for recording and replay.

A row is written into a preallocated buffer every tick (a few microseconds); the runner drains it with each
snapshot (every 10 ticks) and hands the chunk to whoever records. The columns are named in :data:`FIELDS`
(units in the names); vectors are spread over numbered columns (``target_position_m.0`` ...).
"""

from __future__ import annotations

import math

import numpy as np

#: Operating modes as numbers in the record (index into this tuple).
MODE_CODES = ("following", "clutched", "safety_override", "link_lost", "estop", "paused", "holding")

#: (name, width) of every column group, in order.
GROUPS: tuple[tuple[str, int], ...] = (
    ("time_s", 1),
    ("master_joints_rad", 6),
    ("master_position_m", 3),
    ("master_wxyz", 4),
    ("target_position_m", 3),  # the operator's intended handle pose: what a re-run replays
    ("target_wxyz", 4),
    ("gripper_cmd", 1),
    ("mapped_position_m", 3),
    ("slave_setpoint_position_m", 3),
    ("slave_setpoint_wxyz", 4),
    ("slave_position_m", 3),
    ("slave_wxyz", 4),
    ("actuators", 6),
    ("actuators_setpoint", 6),
    ("environment_force_n", 3),
    ("feedback_force_n", 3),
    ("commanded_force_n", 3),
    ("applied_force_n", 3),
    ("passivity_energy_j", 1),
    ("mode_code", 1),
    ("safety_active", 1),
)

FIELDS: tuple[str, ...] = tuple(
    name if width == 1 else f"{name}.{i}" for name, width in GROUPS for i in range(width)
)
WIDTH = len(FIELDS)
_OFFSETS = {}
_o = 0
for _name, _w in GROUPS:
    _OFFSETS[_name] = slice(_o, _o + _w)
    _o += _w


def columns(chunk: np.ndarray, group: str) -> np.ndarray:
    """Columns of ``group`` in a chunk ``(n, WIDTH)``: ``(n,)`` for scalars, ``(n, width)`` for vectors."""
    block = chunk[:, _OFFSETS[group]]
    return block[:, 0] if block.shape[1] == 1 else block


class SampleBuffer:
    """Rows accumulated between drains; grows if a drain is late, never drops a row."""

    def __init__(self, capacity: int = 256):
        self.rows = np.zeros((capacity, WIDTH))
        self.n = 0

    def row(self) -> np.ndarray:
        """The next row to fill (a view)."""
        if self.n == len(self.rows):
            self.rows = np.concatenate([self.rows, np.zeros_like(self.rows)])
        r = self.rows[self.n]
        self.n += 1
        return r

    def discard_row(self) -> None:
        """Take back the row :meth:`row` handed out last (it could not be filled)."""
        self.n = max(self.n - 1, 0)

    def drain(self) -> np.ndarray | None:
        if self.n == 0:
            return None
        out = self.rows[: self.n].copy()
        self.n = 0
        return out


def quat_wxyz(R) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of one 3x3 rotation: the scalar hot-path twin of
    :func:`console.kinematics.se3.matrix_to_quaternion_wxyz` (Shepperd's method, tested equal)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist() if hasattr(R, "tolist") else R
    return quat_floats(a, b, c, d, e, f, g, h, i)


def quat_floats(a, b, c, d, e, f, g, h, i) -> tuple[float, float, float, float]:
    """:func:`quat_wxyz` of the rotation with these entries, row by row (floats only: a compiled tick
    computes its quaternions with it)."""
    tr = a + e + i
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (h - f) / s, (c - g) / s, (d - b) / s)
    elif a > e and a > i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = ((h - f) / s, 0.25 * s, (b + d) / s, (c + g) / s)
    elif e > i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        q = ((c - g) / s, (b + d) / s, 0.25 * s, (f + h) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        q = ((d - b) / s, (c + g) / s, (f + h) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def matrix_from_wxyz(q) -> np.ndarray:
    """3x3 rotation of a (not necessarily unit) quaternion (w, x, y, z): scalar twin of
    :func:`console.kinematics.se3.quaternion_wxyz_to_matrix` for the hot path (tested equal)."""
    w, x, y, z = (float(v) for v in q)
    n = w * w + x * x + y * y + z * z
    s = 2.0 / n
    return np.array([
        [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
        [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
        [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
    ])  # fmt: skip


def offset(group: str) -> slice:
    return _OFFSETS[group]
