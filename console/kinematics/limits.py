"""Workspace and joint limits of the workstation, and the error raised when a pose violates one.

The millirobot ranges come from the report's tables; the gross-stage workspace (cone, insertion) and the
lead-screw strokes belong to the geometry chosen in ``assets/slave_geometry.json`` (the report gives none).

References: Cavusoglu 1997, tables 2.1-2.3.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


class WorkspaceError(ValueError):
    """A pose or joint value outside the workspace.

    ``limit`` names the violated limit (e.g. ``"wrist_pitch_rad"``, ``"cone_half_angle_rad"``), ``value`` is
    the offending value and ``low``/``high`` the allowed range, in the unit the name carries.
    """

    def __init__(self, limit: str, value: float, low: float, high: float):
        self.limit, self.value, self.low, self.high = limit, float(value), float(low), float(high)
        super().__init__(f"{limit} = {value:.6g} is outside [{low:.6g}, {high:.6g}]")


#: Slack (m or rad) on every limit: a pose built exactly on a boundary comes back from rounding a few ulps
#: outside it, and refusing it would make the boundary itself unreachable.
LIMIT_TOL = 1e-9


def check_range(limit: str, value: float, low: float, high: float) -> float:
    """Return ``value`` if ``low <= value <= high`` (within :data:`LIMIT_TOL`), else raise
    :class:`WorkspaceError`."""
    if not low - LIMIT_TOL <= value <= high + LIMIT_TOL:
        raise WorkspaceError(limit, value, low, high)
    return value


def check_finite(name: str, values) -> None:
    """Raise ``ValueError`` if any of ``values`` is NaN or infinite: no NaN enters or leaves kinematics."""
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {list(values)!r}")


@dataclass(frozen=True)
class SlaveLimits:
    """Ranges of the slave's joints and workspace (SI units, closed intervals).

    References: Cavusoglu 1997, table 2.3 (wrist flexion 90 deg, wrist roll 270 deg, grasper opening 8 mm;
    table 2.2 measured 285 deg of roll); cone and insertion are this geometry's design workspace.
    """

    #: Angle between the tool shaft and the fulcrum frame's z axis (the vertical, into the patient).
    cone_half_angle_rad: float = math.radians(30.0)
    #: Insertion depth d = theta_s4: fulcrum to wrist centre along the shaft.
    insertion_min_m: float = 0.03
    insertion_max_m: float = 0.18
    #: Length of each lead screw (t_p3, l1, l2) between its two joint centres.
    lead_screw_min_m: float = 0.14
    lead_screw_max_m: float = 0.39
    #: Tool-arm roll t_p6 about the shaft (the motor on the platform): one turn.
    tool_roll_min_rad: float = -math.pi
    tool_roll_max_rad: float = math.pi
    #: Wrist flexion t_s5: 90 deg range (table 2.3), centred on the shaft.
    wrist_pitch_min_rad: float = -math.radians(45.0)
    wrist_pitch_max_rad: float = math.radians(45.0)
    #: Wrist roll t_s6 about the grasper axis: 270 deg range (table 2.3).
    wrist_roll_min_rad: float = -math.radians(135.0)
    wrist_roll_max_rad: float = math.radians(135.0)
    #: Distance between the jaw tips (table 2.3: 8 mm).
    gripper_opening_min_m: float = 0.0
    gripper_opening_max_m: float = 0.008

    def __post_init__(self):
        pairs = [
            ("insertion", self.insertion_min_m, self.insertion_max_m),
            ("lead_screw", self.lead_screw_min_m, self.lead_screw_max_m),
            ("tool_roll", self.tool_roll_min_rad, self.tool_roll_max_rad),
            ("wrist_pitch", self.wrist_pitch_min_rad, self.wrist_pitch_max_rad),
            ("wrist_roll", self.wrist_roll_min_rad, self.wrist_roll_max_rad),
            ("gripper_opening", self.gripper_opening_min_m, self.gripper_opening_max_m),
        ]
        for name, low, high in pairs:
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ValueError(f"SlaveLimits.{name}: need finite min <= max, got [{low}, {high}]")
        if not 0.0 < self.cone_half_angle_rad < math.pi / 2:
            raise ValueError("SlaveLimits.cone_half_angle_rad must be in (0, pi/2)")

    @functools.cached_property
    def floats(self) -> tuple[float, ...]:
        """The limits as the in-range tests below and the compiled kernels take them: a tuple of floats in
        the order of the ``LIM_`` columns, :data:`LIMIT_TOL` last."""
        return tuple(
            float(v)
            for v in (
                self.lead_screw_min_m, self.lead_screw_max_m, self.tool_roll_min_rad, self.tool_roll_max_rad,
                self.cone_half_angle_rad, self.insertion_min_m, self.insertion_max_m,
                self.gripper_opening_min_m, self.gripper_opening_max_m,
                self.wrist_pitch_min_rad, self.wrist_pitch_max_rad, self.wrist_roll_min_rad,
                self.wrist_roll_max_rad, LIMIT_TOL,
            )
        )  # fmt: skip

    def actuator_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` of the actuated coordinates (t_p3, l1, l2, tool roll, wrist pitch, wrist roll)."""
        low = [self.lead_screw_min_m] * 3 + [self.tool_roll_min_rad, self.wrist_pitch_min_rad,
                                             self.wrist_roll_min_rad]  # fmt: skip
        high = [self.lead_screw_max_m] * 3 + [self.tool_roll_max_rad, self.wrist_pitch_max_rad,
                                              self.wrist_roll_max_rad]  # fmt: skip
        return np.array(low), np.array(high)


#: Columns of :attr:`SlaveLimits.floats`.
(LIM_SCREW_MIN, LIM_SCREW_MAX, LIM_ROLL_MIN, LIM_ROLL_MAX, LIM_CONE, LIM_INSERTION_MIN, LIM_INSERTION_MAX,
 LIM_GRIPPER_MIN, LIM_GRIPPER_MAX, LIM_PITCH_MIN, LIM_PITCH_MAX, LIM_WRIST_ROLL_MIN, LIM_WRIST_ROLL_MAX,
 LIM_TOL) = range(14)  # fmt: skip


# The in-range tests of the slave's limits on :attr:`SlaveLimits.floats`, each one chained comparison (a
# NaN fails it), shared by the Python checks that name a violated limit and the compiled kernels.


def actuated_ok(t3: float, l1: float, l2: float, t6: float, lim) -> bool:
    """Lead screws ``t3, l1, l2`` within their stroke and tool roll ``t6`` within its range."""
    tol = lim[LIM_TOL]
    a, b = lim[LIM_SCREW_MIN] - tol, lim[LIM_SCREW_MAX] + tol
    return (
        a <= t3 <= b and a <= l1 <= b and a <= l2 <= b
        and lim[LIM_ROLL_MIN] - tol <= t6 <= lim[LIM_ROLL_MAX] + tol
    )  # fmt: skip


def shaft_cone_rad(n0: float, n1: float, n2: float) -> float:
    """Angle of the shaft direction ``n_f`` from the vertical (``sqrt``, not ``hypot``: the compiled
    kernels' ``hypot`` differs from CPython's in the last bit)."""
    return math.atan2(math.sqrt(n0 * n0 + n1 * n1), n2)


def shaft_ok(n0: float, n1: float, n2: float, d: float, lim) -> bool:
    """Shaft direction ``n_f`` within the cone and insertion ``d`` within its range."""
    tol = lim[LIM_TOL]
    cone = math.atan2(math.sqrt(n0 * n0 + n1 * n1), n2)  # shaft_cone_rad, written out for the kernels
    return (
        0.0 - tol <= cone <= lim[LIM_CONE] + tol
        and lim[LIM_INSERTION_MIN] - tol <= d <= lim[LIM_INSERTION_MAX] + tol
    )


def gripper_ok(opening: float, lim) -> bool:
    """Gripper opening within its range."""
    tol = lim[LIM_TOL]
    return lim[LIM_GRIPPER_MIN] - tol <= opening <= lim[LIM_GRIPPER_MAX] + tol
