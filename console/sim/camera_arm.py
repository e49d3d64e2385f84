"""The camera arm in the world: the 4-DOF scope holder (``console.kinematics.scope.LIVE_SCOPE``) beside the
instrument, its joints moving toward a joint target at bounded speeds.

The tick only moves joints (a few float operations, and nothing at all once the arm stands at its target);
the camera's pose and whether the instrument is in view are computed when a snapshot is read (100 Hz).
The e-stop holds the arm where it stands and drops its target, so nothing resumes after the reset; a joint
target is refused while the e-stop is latched, as a script's master target is. The lens keeps
:data:`LENS_CLEARANCE_M` from the tissue: a joint target nearer is refused, and the pedal's, follow's and
look-at's targets are drawn back along the shaft.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from console.kinematics.scope import (
    JOINT_NAMES,
    LIVE_SCOPE,
    LIVE_SCOPE_HOME,
    ScopeHolder,
    ScopeJoints,
    in_view,
    pointing_error_rad,
)
from console.kinematics.se3 import quat_wxyz
from console.sim.liveconfig import CameraConfig, ConfigError

#: Top joint speeds (pan, tilt: rad/s; insertion: m/s; roll: rad/s): a scope holder moves the view
#: calmly (30 degrees/s, 50 mm/s, 60 degrees/s), as a camera assistant would.
JOINT_SPEED = (math.radians(30.0), math.radians(30.0), 0.05, math.radians(60.0))
#: The lens keeps this far from the tissue (m): a joint target nearer is refused, and the targets the
#: console computes are drawn back along the shaft to it (a scope's lens smeared on tissue sees nothing,
#: and a rigid scope pressed on an organ injures it).
LENS_CLEARANCE_M = 0.005


class CameraArm:
    """The arm's joints and joint target, as plain floats (order of :data:`JOINT_NAMES`)."""

    def __init__(self, home: ScopeJoints = LIVE_SCOPE_HOME):
        self.joints = [getattr(home, n) for n in JOINT_NAMES]
        self.target = list(self.joints)
        self.moving = False
        #: ``(joints, lens angle, T_fulcrum_cam, pose JSON)`` of the last pose read: an arm standing still
        #: is not recomputed at every snapshot.
        self._pose_cache: tuple | None = None

    def step(self, dt_s: float) -> None:
        """One tick toward the target, each joint at most its top speed (each stops when it arrives)."""
        arrived = True
        q = self.joints
        for i, (x, goal, v) in enumerate(zip(q, self.target, JOINT_SPEED, strict=True)):
            d = goal - x
            step = v * dt_s
            if d > step:
                q[i] = x + step
                arrived = False
            elif d < -step:
                q[i] = x - step
                arrived = False
            else:
                q[i] = goal
        self.moving = not arrived

    def halt(self) -> None:
        """Stand still where the arm is, with no target left to resume."""
        self.target = list(self.joints)
        self.moving = False

    def set_target(self, q: ScopeJoints) -> None:
        self.target = [getattr(q, n) for n in JOINT_NAMES]
        self.moving = self.target != self.joints

    def scope_joints(self) -> ScopeJoints:
        return ScopeJoints(*self.joints)

    def pose(self, config: CameraConfig) -> tuple[np.ndarray, dict[str, list[float]]]:
        """``T_fulcrum_cam`` of the scope with the config's lens angle, and its pose JSON."""
        key = (tuple(self.joints), config.lens_angle_deg)
        cached = self._pose_cache
        if cached is None or cached[:2] != key:
            T = holder(config).T_fulcrum_cam(self.scope_joints())
            cached = self._pose_cache = (*key, T, _pose(T))
        return cached[2], cached[3]


def holder(config: CameraConfig) -> ScopeHolder:
    """The live scope holder with the config's lens angle."""
    return replace(LIVE_SCOPE, lens_angle_rad=math.radians(config.lens_angle_deg))


def target_from_patch(arm: CameraArm, joints: Any) -> ScopeJoints:
    """The joint target a ``joints`` object asks for (joints it omits keep their current target), or
    :class:`ConfigError` naming the joint (``joints.<name>``) and the limit."""
    if not isinstance(joints, dict):
        raise ConfigError("joints", f"must be an object, got {type(joints).__name__}")
    unknown = sorted(set(joints) - set(JOINT_NAMES))
    if unknown:
        raise ConfigError(f"joints.{unknown[0]}", f"unknown joint; allowed: {', '.join(JOINT_NAMES)}")
    values = dict(zip(JOINT_NAMES, arm.target, strict=True))
    for name, x in joints.items():
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise ConfigError(f"joints.{name}", f"must be a finite number, got {x!r}")
        values[name] = float(x)
    q = ScopeJoints(**values)
    error = LIVE_SCOPE.limit_error(q)
    if error is not None:
        name = next((n for n in JOINT_NAMES if n in error), JOINT_NAMES[0])
        raise ConfigError(f"joints.{name}", f"outside the camera arm's limits: {error}")
    return q


def lens_gap_m(q: ScopeJoints, surface) -> float:
    """The lens's distance from the tissue at joints ``q`` (negative inside it)."""
    from console.plant import tissue as tissue_mod

    return float(tissue_mod.gap_m(surface, LIVE_SCOPE.T_fulcrum_shaft(q)[:3, 3]))


def _too_close(q: ScopeJoints, surface) -> float | None:
    """The lens's gap at ``q`` when it is nearer the tissue than :data:`LENS_CLEARANCE_M`, else None."""
    if surface is None:
        return None
    gap = lens_gap_m(q, surface)
    return gap if math.isfinite(gap) and gap < LENS_CLEARANCE_M else None


def clearance_error(q: ScopeJoints, surface) -> str | None:
    """Why joints ``q`` would put the lens too close to the tissue (naming the gap), or None."""
    gap = _too_close(q, surface)
    if gap is None:
        return None
    return (f"the lens would be {1e3 * gap:.1f} mm from the tissue (at least {1e3 * LENS_CLEARANCE_M:g} mm): "
            "insert less")  # fmt: skip


def clear_of_tissue(q: ScopeJoints, surface) -> ScopeJoints:
    """``q`` with its insertion drawn back, if need be, until the lens is :data:`LENS_CLEARANCE_M` from
    the tissue (bisection along the shaft); the shallowest insertion if even that is too close. For the
    targets the console computes (the pedal, follow, look-at), which must not drive the lens into tissue."""
    if _too_close(q, surface) is None:
        return q
    lo, hi = LIVE_SCOPE.insertion_range_m[0], q.insertion_m  # lo: clear (or as clear as it gets)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if _too_close(replace(q, insertion_m=mid), surface) is None:
            lo = mid
        else:
            hi = mid
    return replace(q, insertion_m=lo)


def limits_json() -> dict[str, list[float]]:
    s = LIVE_SCOPE
    pivot = [-s.max_pivot_rad, s.max_pivot_rad]
    return {"pan_rad": pivot, "tilt_rad": pivot, "insertion_m": list(s.insertion_range_m),
            "roll_rad": [-s.max_roll_rad, s.max_roll_rad]}  # fmt: skip


def camera_json(
    arm: CameraArm, config: CameraConfig, p_fulcrum_tip_m: np.ndarray, pedal: bool = False
) -> dict[str, Any]:
    """The camera for the snapshot and ``GET /api/camera``: joints, target, the camera's pose in the
    fulcrum frame (OpenCV axes), its config, whether the instrument's tip is in the field of view, and the
    pointing error: the optical axis to the look-at point in the look_at mode, to the tip otherwise."""
    T, pose = arm.pose(config)
    aim = config.look_at_m if config.mode == "look_at" and config.look_at_m is not None else p_fulcrum_tip_m
    return {
        "mode": config.mode,
        "joints": dict(zip(JOINT_NAMES, arm.joints, strict=True)),
        "target": dict(zip(JOINT_NAMES, arm.target, strict=True)),
        "moving": arm.moving,
        "pose": _copy(pose),  # readers get their own lists: the cached ones stay as computed
        "trocar": _copy(_TROCAR_POSE),
        "lens_angle_deg": config.lens_angle_deg,
        "fov_deg": config.fov_deg,
        "video_latency_ms": config.video_latency_ms,
        "look_at_m": None if config.look_at_m is None else list(config.look_at_m),
        "mapping_frame": config.mapping_frame,
        "follow_dead_zone_deg": config.follow_dead_zone_deg,
        "pedal": pedal,
        "tool_in_view": in_view(T, p_fulcrum_tip_m, config.fov_deg),
        "pointing_error_deg": math.degrees(pointing_error_rad(T, aim)),
        "limits": limits_json(),
    }


def _pose(T: np.ndarray) -> dict[str, list[float]]:
    return {"position_m": [float(v) for v in T[:3, 3]], "wxyz": [float(v) for v in quat_wxyz(T[:3, :3])]}


def _copy(pose: dict[str, list[float]]) -> dict[str, list[float]]:
    return {k: list(v) for k, v in pose.items()}


_TROCAR_POSE = _pose(LIVE_SCOPE.T_fulcrum_trocar)
