"""A 4-DOF laparoscope holder about the trocar (report section 7.1: "the camera will be mounted on a 4 DOF
robotic manipulator"): two pivot angles about the fulcrum, insertion along the scope, roll about it.

Product of exponentials with twists written ``(v, omega)`` (the report's order), all through the fulcrum:
``T_fulcrum_cam = exp(xi_pan pan) exp(xi_tilt tilt) exp(xi_ins insertion) exp(xi_roll roll) T_shaft_cam``
with ``xi_pan = (0,0,0, 0,1,0)``, ``xi_tilt = (0,0,0, 1,0,0)``, ``xi_ins = (0,0,1, 0,0,0)``,
``xi_roll = (0,0,0, 0,0,1)``. The fulcrum frame's z axis points into the body along the scope's neutral
axis; the camera looks along the shaft (0-degree scope) or tilted by the lens angle about its x axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from console.vision.pose import make_T


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class ScopeJoints:
    """Joint values of the scope holder: pivots about the fulcrum's y (pan) and x (tilt) axes, insertion
    of the lens past the fulcrum, roll about the scope's axis."""

    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    insertion_m: float = 0.08
    roll_rad: float = 0.0


@dataclass(frozen=True)
class ScopeHolder:
    """Kinematics of the 4-DOF scope holder; ``lens_angle_rad`` is the scope's angulation (0, 30, 45 degrees
    are typical, chapter 7), a tilt of the optical axis about the camera's x axis."""

    lens_angle_rad: float = 0.0
    max_pivot_rad: float = math.radians(45.0)
    insertion_range_m: tuple[float, float] = (0.0, 0.30)

    def check(self, q: ScopeJoints) -> None:
        if abs(q.pan_rad) > self.max_pivot_rad or abs(q.tilt_rad) > self.max_pivot_rad:
            raise ValueError(f"pivot angles beyond +-{math.degrees(self.max_pivot_rad):.0f} degrees: {q}")
        lo, hi = self.insertion_range_m
        if not lo <= q.insertion_m <= hi:
            raise ValueError(f"insertion {q.insertion_m} m outside [{lo}, {hi}] m")

    def T_fulcrum_cam(self, q: ScopeJoints) -> np.ndarray:
        """Pose of the camera (OpenCV axes) in the fulcrum frame: maps camera coordinates to fulcrum ones."""
        self.check(q)
        R_fulcrum_shaft = rot_y(q.pan_rad) @ rot_x(q.tilt_rad) @ rot_z(q.roll_rad)
        # Insertion is along the already pivoted shaft, so the lens sits on the line through the fulcrum.
        p_fulcrum_lens = R_fulcrum_shaft @ np.array([0.0, 0.0, q.insertion_m])
        return make_T(R_fulcrum_shaft @ rot_x(self.lens_angle_rad), p_fulcrum_lens)

    def joints_for_lens(self, p_fulcrum_lens_m: np.ndarray, roll_rad: float = 0.0) -> ScopeJoints:
        """Inverse kinematics for the lens position (the pivots and insertion are fixed by the point; roll is
        free): ``p = |p| (sin pan cos tilt, -sin tilt, cos pan cos tilt)``."""
        p = np.asarray(p_fulcrum_lens_m, float)
        d = float(np.linalg.norm(p))
        if d <= 0:
            raise ValueError("the lens cannot sit at the fulcrum")
        tilt = math.asin(-p[1] / d)
        pan = math.atan2(p[0], p[2])
        return ScopeJoints(pan, tilt, d, roll_rad)
