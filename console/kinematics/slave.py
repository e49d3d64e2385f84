"""Slave manipulator: inverse and forward kinematics, parallel-stage forward kinematics, link poses.

World frame: the fulcrum frame F (origin at the incision, z vertical *into* the patient, as the report's
zero configuration has the shaft; x, y horizontal). ``T_fulcrum_tool`` is the tool *tip* frame: origin at
the closed jaw tips, z along the grasper axis (pointing away from the wrist), x the wrist's pitch-free axis.
Its wrist centre lies ``geometry.gripper_offset_m`` back along z. The other frames (M, W) are described in
:mod:`console.kinematics._slave_geometry`. Metres and radians throughout.

Joints: the serial chain theta_s1..theta_s6 (ball joint at the fulcrum, insertion, wrist pitch and roll,
(3.1)-(3.3)) and the actuators (lead screws t_p3, l1, l2, tool roll t_p6, wrist pitch t_s5, wrist roll t_s6).

References: Cavusoglu 1997, section 3.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from console.kinematics import _slave_inverse, _slave_stage
from console.kinematics._slave_geometry import (
    DEFAULT_GEOMETRY_PATH,
    T_ZUP_FULCRUM,
    SlaveGeometry,
    default_slave_geometry,
    load_slave_geometry,
)
from console.kinematics._slave_parallel import (
    ParallelJoints,
    parallel_inverse,
    platform_pose,
)
from console.kinematics._slave_serial import (
    WRIST_SINGULAR_M,
    _refuse,
    serial_forward,
)
from console.kinematics.limits import (
    SlaveLimits,
    WorkspaceError,
    actuated_ok,
    check_finite,
    check_range,
    gripper_ok,
    shaft_cone_rad,
    shaft_ok,
)

__all__ = [
    "DEFAULT_GEOMETRY_PATH",
    "LINK_NAMES",
    "T_ZUP_FULCRUM",
    "WRIST_SINGULAR_M",
    "ParallelJoints",
    "SerialJoints",
    "SlaveActuators",
    "SlaveGeometry",
    "SlaveJoints",
    "SlaveLimits",
    "WorkspaceError",
    "default_slave_geometry",
    "forward_floats",
    "forward_kinematics",
    "inverse_kinematics",
    "link_poses",
    "load_slave_geometry",
    "parallel_forward_kinematics",
    "parallel_forward_kinematics_from",
    "parallel_joints",
]

#: Tolerance on ``R^T R = I`` for an input pose; looser than rounding, tight enough to catch a non-rotation.
ORTHONORMAL_TOL = 1e-6

#: Rigid bodies placed by :func:`link_poses`. Each lead-screw leg is a telescoping actuator of three bodies,
#: all with z along the leg (base joint to platform joint): ``leg_*`` (motor and outer tube, frame at the
#: base joint), ``leg_*_mid`` (middle tube, frame at the leg's midpoint) and ``leg_*_rod`` (rod, frame at
#: the platform joint).
LINK_NAMES = (
    "base",
    "leg_p3",
    "leg_p3_mid",
    "leg_p3_rod",
    "leg_l1",
    "leg_l1_mid",
    "leg_l1_rod",
    "leg_l2",
    "leg_l2_mid",
    "leg_l2_rod",
    "platform",
    "tool_arm",
    "wrist",
    "gripper",
    "jaw_1",
    "jaw_2",
)


class SerialJoints(NamedTuple):
    """theta_s1..theta_s6: ball joint about z, y, x at the fulcrum, insertion, wrist pitch, wrist roll."""

    theta_s1_rad: float
    theta_s2_rad: float
    theta_s3_rad: float
    theta_s4_m: float
    theta_s5_rad: float
    theta_s6_rad: float


class SlaveActuators(NamedTuple):
    """The slave's actuated coordinates (the gripper apart)."""

    t_p3_m: float  # lead screw of the 5-DOF arm
    l1_m: float  # lead screw of 6-DOF arm 1
    l2_m: float  # lead screw of 6-DOF arm 2
    t_p6_rad: float  # tool-arm roll (motor on the platform)
    t_s5_rad: float  # wrist pitch (hydraulic)
    t_s6_rad: float  # wrist roll (hydraulic)


@dataclass(frozen=True)
class SlaveJoints:
    """A joint state of the slave: the serial chain, the actuators and the gripper opening (jaw tips, m)."""

    serial: SerialJoints
    actuators: SlaveActuators
    gripper_opening_m: float = 0.0


_tuple_new = tuple.__new__


def _joints(serial: SerialJoints, actuators: SlaveActuators, opening: float) -> SlaveJoints:
    """``SlaveJoints(serial, actuators, opening)`` with its ``__dict__`` filled: the frozen dataclass's
    ``__init__`` pays an ``object.__setattr__`` per field (it has no ``__post_init__``), and the loop builds
    two joint states every tick. Their fields' tuples likewise come from ``tuple.__new__``."""
    joints = object.__new__(SlaveJoints)
    d = joints.__dict__
    d["serial"], d["actuators"], d["gripper_opening_m"] = serial, actuators, opening
    return joints


def _geometry(geometry: SlaveGeometry | None) -> SlaveGeometry:
    return default_slave_geometry() if geometry is None else geometry


#: :func:`rigid_code` results: a valid pose, and what is wrong with another.
RIGID_OK, NOT_FINITE, NOT_ORTHONORMAL, NOT_RIGID = 0, 1, 2, 3


def rigid_code(a, b, c, x, d, e, f, y, g, h, i, z, l0, l1, l2, l3, tol) -> int:
    """Whether the 4x4 pose of these entries (row by row) is finite, orthonormal and rigid: a
    :data:`RIGID_OK` ... :data:`NOT_RIGID` code (floats only: the compiled tick checks its pose with it)."""
    # NaN or inf as soon as one entry is (a finite overflow to inf is no valid pose either); row by row,
    # as sum() of each row would add them.
    if not math.isfinite((a + b + c + x) + (d + e + f + y) + (g + h + i + z) + (l0 + l1 + l2 + l3)):
        return NOT_FINITE
    # Chained comparisons rather than max() of abs(): no calls, and every entry is finite here (an overflow
    # to inf fails them as it exceeds the tolerance).
    if not (
        -tol <= a * a + d * d + g * g - 1.0 <= tol and -tol <= b * b + e * e + h * h - 1.0 <= tol
        and -tol <= c * c + f * f + i * i - 1.0 <= tol and -tol <= a * b + d * e + g * h <= tol
        and -tol <= a * c + d * f + g * i <= tol and -tol <= b * c + e * f + h * i <= tol
    ):  # fmt: skip
        return NOT_ORTHONORMAL
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if det < 0 or not (
        -tol <= l0 <= tol and -tol <= l1 <= tol and -tol <= l2 <= tol and -tol <= l3 - 1.0 <= tol
    ):
        return NOT_RIGID
    return RIGID_OK


def _pose(T) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    """Rotation (row-major) and position of a 4x4 pose, checked finite, orthonormal and rigid."""
    if isinstance(T, np.ndarray) and T.shape == (4, 4):  # the loop's case: no per-row checks needed
        rows = T.tolist()
    else:
        rows = T.tolist() if isinstance(T, np.ndarray) else [list(map(float, r)) for r in T]
        if len(rows) != 4 or any(len(r) != 4 for r in rows):
            raise ValueError("T_fulcrum_tool: shape should be (4, 4)")
    (a, b, c, x), (d, e, f, y), (g, h, i, z), (l0, l1, l2, l3) = rows
    code = rigid_code(a, b, c, x, d, e, f, y, g, h, i, z, l0, l1, l2, l3, ORTHONORMAL_TOL)
    if code == NOT_FINITE:
        raise ValueError(f"T_fulcrum_tool must be finite, got {rows!r}")
    if code == NOT_ORTHONORMAL:
        raise ValueError("T_fulcrum_tool: rotation part is not orthonormal")
    if code == NOT_RIGID:
        raise ValueError("T_fulcrum_tool: not a rigid transform (last row or handedness)")
    return (a, b, c, d, e, f, g, h, i), (x, y, z)


# The checks run several times every tick: one chained comparison decides the usual in-range case, and
# only a value out of range goes through check_range (in the same order), which raises its error.


def _finite(name: str, values) -> None:
    """:func:`check_finite`, the sum deciding the usual case: a NaN or an infinity makes it non-finite."""
    if not math.isfinite(sum(values)):
        check_finite(name, values)


def _check_actuated(t3: float, l1: float, l2: float, t6: float, lim: SlaveLimits) -> None:
    if actuated_ok(t3, l1, l2, t6, lim.floats):
        return
    check_range("t_p3_m", t3, lim.lead_screw_min_m, lim.lead_screw_max_m)
    check_range("l1_m", l1, lim.lead_screw_min_m, lim.lead_screw_max_m)
    check_range("l2_m", l2, lim.lead_screw_min_m, lim.lead_screw_max_m)
    check_range("tool_roll_rad", t6, lim.tool_roll_min_rad, lim.tool_roll_max_rad)


def _check_shaft(n_f, d: float, lim: SlaveLimits) -> None:
    if shaft_ok(n_f[0], n_f[1], n_f[2], d, lim.floats):
        return
    check_range("cone_half_angle_rad", shaft_cone_rad(*n_f), 0.0, lim.cone_half_angle_rad)
    check_range("insertion_m", d, lim.insertion_min_m, lim.insertion_max_m)


def _check_gripper(opening: float, lim: SlaveLimits) -> float:
    if gripper_ok(opening, lim.floats):
        return float(opening)  # in range, so finite
    check_finite("gripper_opening_m", [opening])
    return check_range(
        "gripper_opening_m", float(opening), lim.gripper_opening_min_m, lim.gripper_opening_max_m
    )


def inverse_kinematics(
    T_fulcrum_tool,
    geometry: SlaveGeometry | None = None,
    gripper_opening_m: float = 0.0,
    previous: SlaveJoints | None = None,
) -> SlaveJoints:
    """Joints placing the tool tip at ``T_fulcrum_tool`` (4x4), serial then parallel part.

    Serial (3.5)-(3.10): the gripper offset is peeled off to get the wrist pose ``g_d``; ``theta_s4 = |p_d|``;
    the wrist branch and the singular ``t5 = 0`` follow :func:`console.kinematics._slave_serial.wrist_angles`
    (in limits; nearest ``previous``, else smaller wrist roll; at the singularity the previous roll is kept).
    Parallel (3.11)-(3.37): lead screws and tool roll in closed form.

    Raises :class:`WorkspaceError` (its ``limit`` names the limit) for a pose outside the workspace, and
    ``ValueError`` for NaN/inf or a non-rigid input.

    References: Cavusoglu 1997, eqs. (3.5)-(3.37).
    """
    geom = _geometry(geometry)
    lim = geom.limits
    R, p = _pose(T_fulcrum_tool)
    opening = _check_gripper(gripper_opening_m, lim)
    if previous is None:
        has_prev, p5, p6 = False, 0.0, 0.0
    else:
        has_prev, p5, p6 = True, float(previous.serial.theta_s5_rad), float(previous.serial.theta_s6_rad)
    code, *v = _slave_inverse.inverse_floats(
        R, p[0], p[1], p[2], float(geom.gripper_offset_m), has_prev, p5, p6, lim.floats, geom._stage_constants
    )
    if code != _slave_inverse.OK:
        _refuse_inverse(code, v, lim)
    return solved_joints(v, opening)


def solved_joints(v, opening: float) -> SlaveJoints:
    """The joint state of :func:`~._slave_inverse.inverse_floats`' ten values (theta_s1..theta_s6, t_p3, l1,
    l2, t_p6) and a gripper opening already checked."""
    t1, t2, t3, t4, t5, t6, t_p3, l1, l2, t_p6 = v
    serial = _tuple_new(SerialJoints, (t1, t2, t3, t4, t5, t6))
    return _joints(serial, _tuple_new(SlaveActuators, (t_p3, l1, l2, t_p6, t5, t6)), opening)


def _refuse_inverse(code: int, v, lim: SlaveLimits) -> None:
    """Raise the :class:`WorkspaceError` of an inverse-kinematics refusal (:mod:`._slave_inverse`)."""
    if code == _slave_inverse.SHORT:
        raise WorkspaceError("insertion_m", v[0], lim.insertion_min_m, lim.insertion_max_m)
    if code == _slave_inverse.SHAFT:
        _check_shaft(v[:3], v[3], lim)
    elif code == _slave_inverse.WRIST:
        _refuse(v[0], v[1], lim)
    elif code == _slave_inverse.ACTUATED:
        _check_actuated(v[0], v[1], v[2], v[3], lim)
    raise AssertionError(f"inverse kinematics refused ({code}) but no limit is violated: {v}")


def forward_kinematics(joints: SlaveJoints, geometry: SlaveGeometry | None = None) -> np.ndarray:
    """``T_fulcrum_tool`` (4x4) from ``joints.serial``: the product of exponentials (3.3) and the gripper
    offset. For actuator readings, first solve :func:`parallel_forward_kinematics`.

    References: Cavusoglu 1997, eqs. (3.1)-(3.3).
    """
    geom = _geometry(geometry)
    serial = tuple(map(float, joints.serial))
    _finite("serial joints", serial)
    return forward_floats(serial, geom)


def forward_floats(serial, geometry: SlaveGeometry) -> np.ndarray:
    """:func:`forward_kinematics` of serial joints already known to be finite floats, e.g. those of
    :func:`parallel_forward_kinematics_from`, whose checks imply it: the loop's measured pose, unchecked
    again every tick."""
    R, p = serial_forward(serial, geometry.gripper_offset_m)
    # One flat sequence: numpy builds it faster than four nested rows.
    return np.fromiter(
        (R[0], R[1], R[2], p[0], R[3], R[4], R[5], p[1], R[6], R[7], R[8], p[2], 0.0, 0.0, 0.0, 1.0),
        float,
        16,
    ).reshape(4, 4)


def parallel_joints(joints: SlaveJoints, geometry: SlaveGeometry | None = None) -> ParallelJoints:
    """All gross-stage joints (passive ones too) for a joint state: (3.11)-(3.37) on its serial part."""
    geom = _geometry(geometry)
    s = joints.serial
    check_finite("serial joints", s)
    check_finite("gripper_opening_m", [joints.gripper_opening_m])
    R, _ = serial_forward((s[0], s[1], s[2], 0.0, 0.0, 0.0), 0.0)  # the ball-joint rotation alone
    return parallel_inverse((R[2], R[5], R[8]), s.theta_s4_m, R, geom)


def _home_seed(geom: SlaveGeometry) -> ParallelJoints:
    lim = geom.limits
    d = 0.5 * (lim.insertion_min_m + lim.insertion_max_m)
    return parallel_inverse((0.0, 0.0, 1.0), d, (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), geom)


def parallel_forward_kinematics(
    actuators,
    geometry: SlaveGeometry | None = None,
    seed: SlaveJoints | None = None,
    gripper_opening_m: float = 0.0,
) -> SlaveJoints:
    """Joint state from actuator values ``(t_p3, l1, l2, t_p6, t_s5, t_s6)``: the gross stage's pose solved
    numerically with the trocar constraint, seeded from ``seed`` (the last solution) or the home pose.

    Raises :class:`WorkspaceError` when a length is outside its stroke, when the lengths do not assemble
    (``limit="assembly_residual_m"``), or when the result leaves the workspace.

    References: Cavusoglu 1997, section 3.1.2 (the forward problem the report leaves open).
    """
    geom = _geometry(geometry)
    act, opening = _actuators(actuators, gripper_opening_m, geom)
    start = _home_seed(geom) if seed is None else parallel_joints(seed, geom)
    return _solve_stage(act, start, geom, opening)[0]


def parallel_forward_kinematics_from(
    actuators, start: ParallelJoints, geometry: SlaveGeometry | None = None, gripper_opening_m: float = 0.0
) -> tuple[SlaveJoints, ParallelJoints]:
    """:func:`parallel_forward_kinematics` seeded with the gross stage's joints themselves, e.g. the last
    tick's solution (or its extrapolation), which spares re-deriving them from a joint state; returns the
    joint state and the stage's solved joints (the next seed). Same checks and errors.
    """
    geom = _geometry(geometry)
    act, opening = _actuators(actuators, gripper_opening_m, geom)
    if type(start) is not _slave_stage.SolvedStage:  # a solved stage passed the acceptance: finite
        _finite("start", start)
    return _solve_stage(act, start, geom, opening)


def _actuators(actuators, gripper_opening_m: float, geom: SlaveGeometry) -> tuple[SlaveActuators, float]:
    act = _tuple_new(SlaveActuators, map(float, actuators))
    if len(act) != 6:
        SlaveActuators._make(act)  # raises its TypeError
    _finite("actuators", act)
    return act, _check_gripper(gripper_opening_m, geom.limits)


def _solve_stage(act: SlaveActuators, start, geom: SlaveGeometry, opening: float):
    lim = geom.limits
    t3, l1, l2, t6 = act.t_p3_m, act.l1_m, act.l2_m, act.t_p6_rad
    pj = _slave_stage.reuse(start, t3, l1, l2, t6, geom)  # the lead screws did not move since ``start``
    # ``start`` returned as it is passed both checks for these values when it was solved.
    if pj is not start:
        _check_actuated(t3, l1, l2, t6, lim)
    if pj is None:
        pj = _slave_stage.solve_stage(t3, l1, l2, t6, (start[0], start[1], start[3], start[4]), geom)
    n_f, d, _ = pj.shaft
    if pj is not start:
        _check_shaft(n_f, d, lim)
    return stage_joints(pj, act, opening), pj


def stage_joints(pj, act, opening: float) -> SlaveJoints:
    """The joint state of a solved stage (a :class:`~._slave_stage.SolvedStage`) and the six actuator
    values it was solved for (a tuple): ball angles and insertion from the stage, wrist from the
    actuators."""
    if type(act) is not SlaveActuators:
        act = _tuple_new(SlaveActuators, act)
    t1, t2, t3 = pj.ball
    return _joints(_tuple_new(SerialJoints, (t1, t2, t3, pj.shaft[1], act[4], act[5])), act, opening)


def _T(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float).reshape(3, 3)
    T[:3, 3] = p
    return T


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _universal(u) -> np.ndarray:
    """Rotation ``Ry(a) Rx(b)`` of a universal joint (like t_p1, t_p2) taking z to the unit vector ``u``."""
    return _rot("y", math.atan2(u[0], u[2])) @ _rot("x", math.atan2(-u[1], math.hypot(u[0], u[2])))


def link_poses(joints: SlaveJoints, geometry: SlaveGeometry | None = None) -> dict[str, np.ndarray]:
    """``{name: T_fulcrum_link}`` for every rigid body in :data:`LINK_NAMES` at ``joints``.

    Frames: ``base`` is M; ``platform`` is W; ``tool_arm`` sits at P (where the shaft crosses the platform)
    with z along the shaft and its roll t_p6; ``wrist`` at the wrist centre after the pitch; ``gripper``
    after the wrist roll (its frame is the wrist frame ``g_s`` of (3.3)); ``jaw_1``/``jaw_2`` at the jaw
    pivot, z along each jaw, so a jaw tip is ``(0, 0, jaw_length_m)`` in its own frame (the tool tip when
    closed). Meshes in ``assets/slave_links.glb`` are drawn in these frames.

    References: Cavusoglu 1997, figure 3.3 and eqs. (3.13)-(3.37).
    """
    geom = _geometry(geometry)
    pj = parallel_joints(joints, geom)
    s = joints.serial
    T_f_m = np.linalg.inv(geom.T_m_f)
    Rw, W = platform_pose(pj.t_p1_rad, pj.t_p2_rad, pj.t_p3_m, pj.t_p4_rad, pj.t_p5_rad)
    T_m_w = _T(Rw, W)
    out = {"base": T_f_m}
    leg = T_f_m @ _T(_universal(np.asarray(W) / pj.t_p3_m), np.zeros(3))
    legs = [("p3", leg, pj.t_p3_m)]
    for name, s_w, o_m in (("l1", geom.s1w_m, geom.p_o1m_m), ("l2", geom.s2w_m, geom.p_o2m_m)):
        v = (T_m_w @ np.array([*s_w, 1.0]))[:3] - np.asarray(o_m)
        length = float(np.linalg.norm(v))
        legs.append((name, T_f_m @ _T(_universal(v / length), o_m), length))
    for name, leg, length in legs:
        out[f"leg_{name}"] = leg
        out[f"leg_{name}_mid"] = leg @ _T(np.eye(3), (0, 0, 0.5 * length))
        out[f"leg_{name}_rod"] = leg @ _T(np.eye(3), (0, 0, length))
    out["platform"] = T_f_m @ T_m_w
    out["tool_arm"] = out["platform"] @ _T(_rot("z", pj.t_p6_rad), (0, geom.p_wy_m, 0))
    out["wrist"] = out["tool_arm"] @ _T(_rot("y", s.theta_s5_rad), (0, 0, geom.tool_arm_length_m))
    out["gripper"] = out["wrist"] @ _T(_rot("z", s.theta_s6_rad), np.zeros(3))
    half = math.asin(min(1.0, joints.gripper_opening_m / (2.0 * geom.jaw_length_m)))
    pivot = out["gripper"] @ _T(np.eye(3), (0, 0, geom.wrist_to_jaw_pivot_m))
    out["jaw_1"] = pivot @ _T(_rot("x", -half), np.zeros(3))  # tip towards +y
    out["jaw_2"] = pivot @ _T(_rot("x", half), np.zeros(3))
    return out
