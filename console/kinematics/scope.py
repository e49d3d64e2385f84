"""The 4-DOF laparoscope holder (report section 7.1: "the camera will be mounted on a 4 DOF robotic
manipulator"): pan and tilt about the scope's own trocar, insertion along the scope, roll about it.

Product of exponentials with twists written ``(v, omega)`` (the report's order), all through the scope's
trocar, in the trocar's frame:
``T_trocar_cam = exp(xi_pan pan) exp(xi_tilt tilt) exp(xi_ins insertion) exp(xi_roll roll) T_shaft_cam``
with ``xi_pan = (0,0,0, 0,1,0)``, ``xi_tilt = (0,0,0, 1,0,0)``, ``xi_ins = (0,0,1, 0,0,0)``,
``xi_roll = (0,0,0, 0,0,1)``; ``T_fulcrum_cam = T_fulcrum_trocar T_trocar_cam``. The trocar frame's z
axis points into the body along the scope's neutral axis. The camera frame has OpenCV axes (x right,
y down, z along the optical axis); it sits at the lens and looks along the shaft (a 0-degree scope) or
tilted by the lens angle about its x axis.

:data:`LIVE_SCOPE` is the workstation's camera arm: its trocar is :data:`SCOPE_TROCAR_OFFSET_M` (50 mm)
beside the instrument's, on the abdominal wall (the fulcrum frame's z = 0 plane, on its -x side), tilted
about the fulcrum's y axis so that the neutral axis passes through the tissue patch's centre
(:data:`SCOPE_AIM_M`, 120 mm below the instrument's fulcrum): at zero joints a 0-degree scope looks at
the site, with the instrument's resting tip (100 mm in) near the middle of the view.

These kinematics live here, beside the slave's and the master's, because the loop (``console.sim``, below
``console.vision`` in the layer order) moves the arm; ``console.vision.scope`` re-exports them for the
reconstruction code, whose default holder pivots about the instrument's own fulcrum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

#: Lens angles scopes come in (degrees; chapter 7: 0, 30 and 45 degrees are typical).
LENS_ANGLES_DEG = (0.0, 30.0, 45.0)
#: Diagonal fields of view accepted (degrees): the report's scope has 68, typical ones 76-90.
FOV_RANGE_DEG = (68.0, 90.0)
#: The scope's trocar beside the instrument's, along the fulcrum frame's -x axis (m).
SCOPE_TROCAR_OFFSET_M = 0.05
#: The point the live scope's neutral axis passes through: the tissue patch's centre (fulcrum frame, m).
SCOPE_AIM_M = (0.0, 0.0, 0.12)


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_T(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The 4x4 rigid transform of rotation ``R`` and translation ``p``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


@dataclass(frozen=True)
class ScopeJoints:
    """Joint values of the scope holder: pivots about the trocar's y (pan) and x (tilt) axes, insertion
    of the lens past the trocar, roll about the scope's axis."""

    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    insertion_m: float = 0.08
    roll_rad: float = 0.0

    def to_json(self) -> dict[str, float]:
        return {"pan_rad": self.pan_rad, "tilt_rad": self.tilt_rad, "insertion_m": self.insertion_m,
                "roll_rad": self.roll_rad}  # fmt: skip


JOINT_NAMES = ("pan_rad", "tilt_rad", "insertion_m", "roll_rad")


@dataclass(frozen=True)
class ScopeHolder:
    """Kinematics of the 4-DOF scope holder about its trocar.

    ``lens_angle_rad`` is the scope's angulation (a tilt of the optical axis about the camera's x axis);
    the trocar sits at ``trocar_position_m`` in the fulcrum frame, its frame turned by ``trocar_pitch_rad``
    about the fulcrum's y axis (the defaults: the instrument's own fulcrum, as the reconstruction code
    uses). Limits: ``|pan|, |tilt| <= max_pivot_rad``, insertion in ``insertion_range_m``,
    ``|roll| <= max_roll_rad``.
    """

    lens_angle_rad: float = 0.0
    max_pivot_rad: float = math.radians(45.0)
    insertion_range_m: tuple[float, float] = (0.0, 0.30)
    max_roll_rad: float = math.inf
    trocar_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    trocar_pitch_rad: float = 0.0

    def limit_error(self, q: ScopeJoints) -> str | None:
        """Why ``q`` is outside the holder's limits (naming the joint), or None."""
        for name in JOINT_NAMES:
            x = getattr(q, name)
            if not math.isfinite(x):
                return f"{name} must be finite, got {x}"
        for name in ("pan_rad", "tilt_rad"):
            x = getattr(q, name)
            if abs(x) > self.max_pivot_rad:
                return f"pivot {name} {x:.4g} is beyond " + _limit(self.max_pivot_rad)
        lo, hi = self.insertion_range_m
        if not lo <= q.insertion_m <= hi:
            return f"insertion_m {q.insertion_m:.4g} is outside [{lo:g}, {hi:g}] m"
        if abs(q.roll_rad) > self.max_roll_rad:
            return f"roll_rad {q.roll_rad:.4g} is beyond " + _limit(self.max_roll_rad)
        return None

    def check(self, q: ScopeJoints) -> None:
        """Raise ValueError for joints outside the limits."""
        error = self.limit_error(q)
        if error is not None:
            raise ValueError(f"scope joints outside the holder's limits: {error}")

    @property
    def T_fulcrum_trocar(self) -> np.ndarray:
        """The scope's trocar frame in the fulcrum frame (z: the scope's neutral axis, into the body)."""
        return make_T(rot_y(self.trocar_pitch_rad), np.asarray(self.trocar_position_m, float))

    def T_fulcrum_shaft(self, q: ScopeJoints) -> np.ndarray:
        """The shaft's frame at the lens (z along the shaft, into the body), before the lens angle."""
        self.check(q)
        R_trocar_shaft = rot_y(q.pan_rad) @ rot_x(q.tilt_rad) @ rot_z(q.roll_rad)
        # Insertion is along the already pivoted shaft, so the lens sits on the line through the trocar.
        p_trocar_lens = R_trocar_shaft @ np.array([0.0, 0.0, q.insertion_m])
        return self.T_fulcrum_trocar @ make_T(R_trocar_shaft, p_trocar_lens)

    def T_fulcrum_cam(self, q: ScopeJoints) -> np.ndarray:
        """Pose of the camera (OpenCV axes) in the fulcrum frame: maps camera coordinates to fulcrum ones."""
        T = self.T_fulcrum_shaft(q)
        T[:3, :3] = T[:3, :3] @ rot_x(self.lens_angle_rad)
        return T

    def joints_for_lens(self, p_fulcrum_lens_m: np.ndarray, roll_rad: float = 0.0) -> ScopeJoints:
        """Inverse kinematics for the lens position (the pivots and insertion are fixed by the point, through
        the trocar; roll is free): in the trocar frame ``p = |p| (sin pan cos tilt, -sin tilt, cos pan cos
        tilt)``. The joints are not checked against the limits (:meth:`limit_error` says)."""
        T = self.T_fulcrum_trocar
        p = T[:3, :3].T @ (np.asarray(p_fulcrum_lens_m, float) - T[:3, 3])
        d = float(np.linalg.norm(p))
        if d <= 0:
            raise ValueError("the lens cannot sit at the trocar")
        tilt = math.asin(max(-1.0, min(1.0, -p[1] / d)))
        pan = math.atan2(p[0], p[2])
        return ScopeJoints(pan, tilt, d, roll_rad)

    def joints_for_pose(self, T_fulcrum_cam: np.ndarray) -> ScopeJoints:
        """Inverse kinematics of a camera pose the holder can reach (its lens on a line through the trocar):
        pivots and insertion from the lens position, roll from the orientation."""
        T = np.asarray(T_fulcrum_cam, float)
        q = self.joints_for_lens(T[:3, 3])
        R_trocar_shaft = self.T_fulcrum_trocar[:3, :3].T @ T[:3, :3] @ rot_x(-self.lens_angle_rad)
        R_roll = (rot_y(q.pan_rad) @ rot_x(q.tilt_rad)).T @ R_trocar_shaft
        return ScopeJoints(q.pan_rad, q.tilt_rad, q.insertion_m, math.atan2(R_roll[1, 0], R_roll[0, 0]))


def in_view(T_fulcrum_cam: np.ndarray, p_fulcrum_m, fov_deg: float) -> bool:
    """Whether the point projects inside the circular field of view: in front of the lens, within half the
    (diagonal) field of view of the optical axis."""
    T = np.asarray(T_fulcrum_cam, float)
    x, y, z = (T[:3, :3].T @ (np.asarray(p_fulcrum_m, float) - T[:3, 3])).tolist()
    return z > 0.0 and math.atan2(math.hypot(x, y), z) <= 0.5 * math.radians(fov_deg)


def _limit(rad: float) -> str:
    return f"+-{rad:.4g} rad ({math.degrees(rad):.0f} degrees)"


def _live_scope_pitch() -> float:
    """The trocar's tilt about the fulcrum's y axis that aims the neutral axis at :data:`SCOPE_AIM_M`."""
    ax, _, az = SCOPE_AIM_M
    return math.atan2(ax + SCOPE_TROCAR_OFFSET_M, az)


#: The workstation's camera arm (lens angle 0 here; the live config's lens angle replaces it):
#: pivots +-40 degrees, insertion 20-160 mm past its trocar, roll +-180 degrees.
LIVE_SCOPE = ScopeHolder(
    max_pivot_rad=math.radians(40.0), insertion_range_m=(0.02, 0.16), max_roll_rad=math.pi,
    trocar_position_m=(-SCOPE_TROCAR_OFFSET_M, 0.0, 0.0), trocar_pitch_rad=_live_scope_pitch(),
)  # fmt: skip
#: The camera arm's home: the lens 60 mm past its trocar, about 70 mm from the tissue patch.
LIVE_SCOPE_HOME = ScopeJoints(0.0, 0.0, 0.06, 0.0)


def pointing_error_rad(T_fulcrum_cam: np.ndarray, p_fulcrum_m) -> float:
    """Angle between the optical axis and the ray from the lens to the point (rad; pi behind the lens)."""
    T = np.asarray(T_fulcrum_cam, float)
    x, y, z = (T[:3, :3].T @ (np.asarray(p_fulcrum_m, float) - T[:3, 3])).tolist()
    return math.atan2(math.hypot(x, y), z)


#: Newton steps and the tolerance (rad) of :func:`aim_joints`.
AIM_ITERATIONS = 12
AIM_TOLERANCE_RAD = 1e-9


def aim_joints(holder: ScopeHolder, q: ScopeJoints, p_fulcrum_m) -> ScopeJoints:
    """Pan and tilt that put the point on the optical axis, with the insertion and roll of ``q`` kept.

    A 0-degree scope looks along its shaft, so the pivots are the direction from the trocar to the point
    (:meth:`ScopeHolder.joints_for_lens`). An angled scope's axis leaves the lens at the lens angle: Newton's
    method on the point's normalized image coordinates ``(x/z, y/z)`` over ``(pan, tilt)``, from the
    0-degree answer, with a central-difference Jacobian. The result is not checked against the limits
    (:meth:`ScopeHolder.limit_error` says); ValueError if the point cannot be brought before the lens."""
    p = np.asarray(p_fulcrum_m, float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError("the point to aim at must be 3 finite numbers")
    straight = holder.joints_for_lens(p)
    pan, tilt = straight.pan_rad, straight.tilt_rad
    free = replace(holder, max_pivot_rad=math.pi, max_roll_rad=math.inf, insertion_range_m=(0.0, math.inf))

    def image(a: float, b: float) -> np.ndarray:
        T = free.T_fulcrum_cam(ScopeJoints(a, b, q.insertion_m, q.roll_rad))
        x, y, z = T[:3, :3].T @ (p - T[:3, 3])
        if z <= 1e-6:
            raise ValueError("the point cannot be brought before the lens")
        return np.array([x / z, y / z])

    h = 1e-6
    for _ in range(AIM_ITERATIONS):
        e = image(pan, tilt)
        if float(np.max(np.abs(e))) < AIM_TOLERANCE_RAD:
            break
        J = np.column_stack([(image(pan + h, tilt) - image(pan - h, tilt)) / (2 * h),
                             (image(pan, tilt + h) - image(pan, tilt - h)) / (2 * h)])  # fmt: skip
        step = np.linalg.solve(J, e)
        pan, tilt = pan - float(step[0]), tilt - float(step[1])
    if float(np.max(np.abs(image(pan, tilt)))) > 1e-6:
        raise ValueError("the optical axis cannot be turned onto the point")
    return ScopeJoints(pan, tilt, q.insertion_m, q.roll_rad)
