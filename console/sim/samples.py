"""The loop's 1 kHz record: one row of floats per tick, drained in chunks for recording and replay.

A row is written into a preallocated buffer every tick (a few microseconds); the runner drains it with each
snapshot (every 10 ticks) and hands the chunk to whoever records. The columns are named in :data:`FIELDS`
(units in the names); vectors are spread over numbered columns (``target_position_m.0`` ...).
"""

from __future__ import annotations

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
    # The camera arm's joints (console.kinematics.scope.JOINT_NAMES); NaN in recordings made before them.
    ("camera_pan_rad", 1),
    ("camera_tilt_rad", 1),
    ("camera_insertion_m", 1),
    ("camera_roll_rad", 1),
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


def offset(group: str) -> slice:
    return _OFFSETS[group]
