"""How the camera arm is driven besides a joint target: the camera clutch, follow and look-at (pure math).

- **Camera clutch** (mode ``clutch``, while the camera pedal is held): the master moves the scope and the
  instrument holds. The handle's displacement since the pedal went down, seen in the view frame and scaled
  by the motion scale, moves the lens in the camera frame it had then (the scope follows the hand: the hand
  to the right turns the view to the right); the handle's twist about the view axis rolls the scope. The
  lens target goes through the trocar (:meth:`ScopeHolder.joints_for_lens`) and is clipped to the limits.
- **Follow**: once the instrument tip is more than the dead zone off the optical axis, the scope turns to
  centre it (:func:`~console.kinematics.scope.aim_joints`, insertion and roll kept) and keeps re-aiming until
  the tip is within :data:`FOLLOW_SETTLED_RAD` of the axis; inside the dead zone it holds still, so small
  tool motions do not swing the picture. The arm's joint speeds bound how fast it turns.
- **Look at**: the optical axis onto a point; refused if the point lies outside the reachable cone.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from console.kinematics.scope import JOINT_NAMES, ScopeHolder, ScopeJoints, aim_joints, pointing_error_rad
from console.sim.orientation import R_VIEW_MASTER

#: Follow stops re-aiming once the tip is this close to the optical axis (rad).
FOLLOW_SETTLED_RAD = math.radians(2.0)


class ClutchAnchor(NamedTuple):
    """The handle and the scope when the camera pedal went down."""

    p_master_m: np.ndarray
    R_master: np.ndarray
    joints: ScopeJoints
    T_fulcrum_cam: np.ndarray


def clip(holder: ScopeHolder, q: ScopeJoints) -> ScopeJoints:
    """``q`` with each joint clipped to the holder's limits."""
    p = holder.max_pivot_rad
    lo, hi = holder.insertion_range_m
    r = holder.max_roll_rad
    return ScopeJoints(
        min(max(q.pan_rad, -p), p), min(max(q.tilt_rad, -p), p), min(max(q.insertion_m, lo), hi),
        min(max(q.roll_rad, -r), r),
    )  # fmt: skip


def clutch_target(
    holder: ScopeHolder, anchor: ClutchAnchor, p_master_m: np.ndarray, R_master: np.ndarray, scale: float
) -> ScopeJoints:
    """The scope's joint target for the handle at ``p_master_m``, ``R_master`` (see the module)."""
    dv = R_VIEW_MASTER @ (np.asarray(p_master_m, float) - anchor.p_master_m)
    T0 = anchor.T_fulcrum_cam
    p_lens = T0[:3, 3] + T0[:3, :3] @ (scale * dv)
    R_turn = R_VIEW_MASTER @ np.asarray(R_master, float) @ anchor.R_master.T @ R_VIEW_MASTER.T
    twist = math.atan2(R_turn[1, 0], R_turn[0, 0])
    try:
        q = holder.joints_for_lens(p_lens, anchor.joints.roll_rad + twist)
    except ValueError:  # the lens asked onto the trocar itself: stay where the pedal went down
        return anchor.joints
    return clip(holder, q)


def follow_target(
    holder: ScopeHolder, q: ScopeJoints, p_fulcrum_tip_m, dead_zone_rad: float, recentring: bool
) -> tuple[ScopeJoints | None, bool]:
    """``(joint target or None, recentring)`` of follow mode for the tip where it is (see the module)."""
    T = holder.T_fulcrum_cam(q)
    off = pointing_error_rad(T, p_fulcrum_tip_m)
    if off > dead_zone_rad:
        recentring = True
    elif off < FOLLOW_SETTLED_RAD:
        recentring = False
    if not recentring:
        return None, False
    try:
        return clip(holder, aim_joints(holder, q, p_fulcrum_tip_m)), True
    except ValueError:  # the tip cannot be brought before the lens (behind it): hold
        return None, True


def look_at_target(holder: ScopeHolder, q: ScopeJoints, p_fulcrum_m) -> ScopeJoints:
    """The joints that put ``p_fulcrum_m`` on the optical axis (insertion and roll of ``q`` kept), or
    ValueError saying why the point is out of reach (outside the pivots' cone, or before the lens)."""
    try:
        target = aim_joints(holder, q, p_fulcrum_m)
    except ValueError as exc:
        raise ValueError(f"the scope cannot look at {_point(p_fulcrum_m)}: {exc}") from None
    error = holder.limit_error(target)
    if error is not None:
        raise ValueError(f"{_point(p_fulcrum_m)} is outside the scope's reachable cone ({error})")
    T = holder.T_fulcrum_cam(target)
    lens_to_point = np.asarray(p_fulcrum_m, float) - T[:3, 3]
    if float(lens_to_point @ T[:3, 2]) <= 0.0:
        raise ValueError(f"{_point(p_fulcrum_m)} is behind the lens")
    return target


def joints_tuple(q: ScopeJoints) -> tuple[float, ...]:
    return tuple(getattr(q, n) for n in JOINT_NAMES)


def _point(p) -> str:
    return "(" + ", ".join(f"{float(x):.4g}" for x in p) + ") m"
