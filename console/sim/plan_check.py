"""A plan checked against the robot before anything moves: every waypoint, and the straight line to it,
inside the workspace (the trocar cone, the insertion range), the joint limits (the slave's closed-form
inverse kinematics, whose limits are the safety monitor's) and the monitor's Cartesian box; a waypoint is
outside the tissue, and a press's tissue within its reach. A refusal is :class:`~console.teleop.plans.
PlanError` naming the waypoint and why."""

from __future__ import annotations

import math

import numpy as np

from console.kinematics import slave as slave_kin
from console.kinematics.limits import WorkspaceError
from console.plant import tissue as tissue_mod
from console.sim.orientation import tool_rotation
from console.teleop.plans import PRESS_DEPTH_MAX_M, PlanError, Waypoint

#: The straight line to a waypoint is checked every this far (m).
LINE_STEP_M = 1e-3


def check_plan(w, waypoints: tuple[Waypoint, ...]) -> None:
    """Raise :class:`PlanError` unless the world's slave can run ``waypoints`` from where its tip is."""
    geometry = w.slave.geometry
    q_rel = [float(v) for v in w.msg_from_master[3, :4]]  # the tool orientation the slave holds
    limits = w.monitor_limits
    start = np.asarray(w.x_s, dtype=float)
    for i, wp in enumerate(waypoints):
        end = np.asarray(wp.position_m, dtype=float)
        n = max(math.ceil(float(np.linalg.norm(end - start)) / LINE_STEP_M), 1)
        for s in np.linspace(1.0, 0.0, n, endpoint=False):  # the waypoint itself first
            p = start + s * (end - start)
            where = (
                ""
                if s == 1.0
                else f" on the line to it ({1e3 * float(np.linalg.norm(p - end)):.1f} mm short)"
            )
            _reachable(i, p, q_rel, geometry, limits, where)
        gap = tissue_mod.gap_m(w.surface, end)
        if math.isfinite(gap) and gap < -wp.tolerance_m:
            raise PlanError(i, "position_m", f"{-1e3 * gap:.1f} mm inside the tissue: put the waypoint on "
                            "or above the surface and press with press_n")  # fmt: skip
        if wp.press_n is not None and not (math.isfinite(gap) and gap < 0.5 * PRESS_DEPTH_MAX_M):
            far = "no tissue" if not math.isfinite(gap) else f"the tissue is {1e3 * gap:.1f} mm away"
            raise PlanError(i, "press_n", f"{far}: a press reaches {0.5e3 * PRESS_DEPTH_MAX_M:.0f} mm")
        start = end


def _reachable(i: int, p: np.ndarray, q_rel, geometry, limits, where: str) -> None:
    lo, hi = limits.workspace_lower_m, limits.workspace_upper_m
    if np.any(p < lo) or np.any(p > hi):
        raise PlanError(i, "position_m", f"outside the safety monitor's workspace box{where}")
    T = np.eye(4)
    T[:3, :3] = tool_rotation(p, q_rel)
    T[:3, 3] = p
    try:
        joints = slave_kin.inverse_kinematics(T, geometry, 0.0)
    except WorkspaceError as exc:
        raise PlanError(i, "position_m", f"unreachable{where}: {exc.limit} {exc}") from None
    q = np.asarray(joints.actuators, dtype=float)
    if np.any(q < limits.joint_lower) or np.any(q > limits.joint_upper):
        raise PlanError(i, "position_m", f"outside the safety monitor's joint limits{where}")
