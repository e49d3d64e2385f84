"""The slave robot below its Cartesian setpoint: inverse kinematics, joint servos, actuators, sensing.

Each tick the commanded tool-tip pose goes through the closed-form inverse kinematics to actuator setpoints;
the gross stage's lead screws and the tool roll are servoed by PID loops with anti-windup and a dead-band
against backlash (section 4.2), measured on the load side; the wrist and gripper go through the hydraulic
lines (delay of eq. 4.1 and the tube-bladder lag). The measured actuator values give the measured pose by
the numerical parallel-stage forward kinematics, seeded from the previous solution.

A setpoint outside the workspace is not applied: the last reachable setpoint is held and the violated limit
is reported (the monitor turns it into an event).

References: Cavusoglu 1997, chapter 3 (kinematics) and chapter 4 (low-level control).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from console.devices import measure_kernel as mk
from console.devices import servo_kernel as sk
from console.devices.slave_command import SlaveCommand, six_actuators
from console.kinematics import slave as slave_kin
from console.kinematics._slave_parallel import PARALLEL_FK_ACCEPT_M, PARALLEL_FK_MAX_ITER, PARALLEL_FK_TOL_M
from console.kinematics._slave_serial import tool_pose
from console.kinematics._slave_stage import solved_stage
from console.kinematics.limits import WorkspaceError
from console.plant import hydraulics, leadscrew, pid
from console.plant.delay_line import DelayLineState
from console.plant.leadscrew import LeadScrewInputs, LeadScrewParams, LeadScrewState
from console.plant.pid import PIDParams, PIDState

_R = 2e-3 / (2 * math.pi)  # m of carriage per motor rad (2 mm lead)


def default_servo() -> PIDParams:
    """Lead-screw and roll servos: ~15 Hz closed loop on the ~100 kg reflected motor inertia.

    Gains are motor torque per unit load error (N m/m for the screws, N m/rad for the roll); the dead-band
    of 40 um (a little under half the 0.1 mm backlash) stops the hunting inside the gap.
    """
    return PIDParams(
        kp=(300.0, 300.0, 300.0, 0.2),
        ki=(1500.0, 1500.0, 1500.0, 0.5),
        kd=(4.5, 4.5, 4.5, 0.01),
        derivative_filter_s=0.002,
        output_min_si=-0.1,
        output_max_si=0.1,
        integrator_limit_si=0.05,
        deadband_si=(4e-5, 4e-5, 4e-5, math.radians(0.2)),
    )


@dataclass
class SlaveArm(SlaveCommand):
    """The simulated slave: :class:`~console.devices.slave_command.SlaveCommand` with its plant below."""

    screw_params: LeadScrewParams = field(default_factory=LeadScrewParams)
    servo: PIDParams = field(default_factory=default_servo)
    hydraulic_params: hydraulics.HydraulicParams = field(default_factory=hydraulics.HydraulicParams)

    def __post_init__(self) -> None:
        self._screws: LeadScrewState | None = None
        self._servo: PIDState | None = None
        # Servo and screw state as the servo kernel's float array (console.devices.servo_kernel), and its
        # screw columns as lists, built when first read.
        self._servo_x: np.ndarray | None = None
        self._screws_f: tuple | None = None
        self._consts_src: tuple = ((), ())
        self._consts: tuple | None = None
        self._hydro: hydraulics.HydraulicState | None = None
        self._hydro_f: tuple | None = None
        self._lag_src: tuple | None = None
        self._lag: np.ndarray | None = None
        # The compiled tick's measured stage, kept as its floats until the joints are read (see _settle).
        self._measured: tuple | None = None
        super().__post_init__()

    def reset(self) -> None:
        super().reset()
        j = self.setpoint
        a = j.actuators
        self.screws = leadscrew.init(self.screw_params, np.array([a.t_p3_m, a.l1_m, a.l2_m, a.t_p6_rad]))
        self.servo_state = pid.init(self.screws.x_load_si)
        self.hydro = hydraulics.init(
            self.hydraulic_params, self.dt_s, np.array([a.t_s5_rad, a.t_s6_rad, j.gripper_opening_m])
        )
        # The gross stage's last solved pose and the joint state it belongs to (see _stage_seed).
        self._stage: slave_kin.ParallelJoints | None = None
        self._stage_of: slave_kin.SlaveJoints | None = None
        self._hydro_rate = (0.0, 0.0)
        # The tick's kernel compiled (or loaded from the cache) now, not in the loop's first tick (the
        # inverse kinematics above compiled its own): one tick of a copy, the state kept as it is.
        self._warm_up()
        try:
            slave_kin.parallel_forward_kinematics(j.actuators, self.geometry, j, j.gripper_opening_m)
        except WorkspaceError:
            pass  # a home the stage cannot assemble: the first step keeps the pose, as it would anyway

    def actuator_velocity(self) -> np.ndarray:
        return np.array([*self._screw_floats()[3], *self._hydro_rate])

    # The servo and screw states live in the servo kernel's array between ticks, the hydraulic one as
    # floats; the public ``servo_state``, ``screws`` and ``hydro`` are built from them when read, and may be
    # assigned.
    @property
    def screws(self) -> LeadScrewState:
        if self._screws is None:
            bounds = (sk.X_MOTOR, sk.V_MOTOR, sk.X_LOAD, sk.V_LOAD, sk.STATE_SIZE)
            self._screws = LeadScrewState(*_read_only(self._servo_x, bounds))
        return self._screws

    @screws.setter
    def screws(self, value: LeadScrewState) -> None:
        if self._servo_x is not None:
            self._servo = self.servo_state  # keep the servo's half of the array
        self._screws, self._servo_x, self._screws_f = value, None, None

    @property
    def servo_state(self) -> PIDState:
        if self._servo is None:
            bounds = (sk.INTEGRAL, sk.DERIVATIVE, sk.Y_PREV, sk.X_MOTOR)
            self._servo = PIDState(*_read_only(self._servo_x, bounds))
        return self._servo

    @servo_state.setter
    def servo_state(self, value: PIDState) -> None:
        if self._servo_x is not None:
            self._screws = self.screws  # keep the screws' half of the array
        self._servo, self._servo_x = value, None

    @property
    def hydro(self) -> hydraulics.HydraulicState:
        if self._hydro is None:
            in_flight, head, position = self._hydro_f
            buffer = np.array(in_flight, dtype=float).reshape(len(in_flight), len(position)).T.copy()
            self._hydro = hydraulics.HydraulicState(DelayLineState(buffer, head), np.array(position))
        return self._hydro

    @hydro.setter
    def hydro(self, value: hydraulics.HydraulicState) -> None:
        self._hydro, self._hydro_f = value, None

    def _hydro_floats(self) -> tuple | None:
        """``(line, head, position)``: the delay line as one row of three commands per sample (the oldest
        at ``head``), and the three positions; None for a state of other shape (a batched one)."""
        if self._hydro_f is None:
            (buffer, head), position = self._hydro
            buffer, position = np.asarray(buffer, dtype=float), np.asarray(position, dtype=float)
            if position.shape != (3,) or buffer.ndim != 2 or buffer.shape[0] != 3:
                return None
            # A copy: the compiled tick advances the line in place, never an assigned state's buffer.
            self._hydro_f = (buffer.T.copy(), int(head), tuple(position.tolist()))
        return self._hydro_f

    def _screw_floats(self) -> tuple:
        """The screws' ``(x_motor, v_motor, x_load, v_load)`` as lists of floats."""
        if self._screws_f is None:
            if self._servo_x is not None:
                flat = self._servo_x[sk.X_MOTOR :].tolist()
                self._screws_f = (flat[0:4], flat[4:8], flat[8:12], flat[12:16])
            else:
                self._screws_f = tuple(np.asarray(c, dtype=float).tolist() for c in self._screws)
        return self._screws_f

    def _servo_array(self) -> np.ndarray | None:
        """The servo kernel's state array; None when the states are not four unbatched axes."""
        x = self._servo_x
        if x is None:
            cols = [np.asarray(c, dtype=float) for c in (*self._servo, *self._screws)]
            if any(c.shape != (sk.N_AXES,) for c in cols):
                return None
            x = self._servo_x = np.concatenate(cols)
            self._servo = self._screws = None
        return x

    def _servo_constants(self) -> tuple | None:
        """The servo kernel's constants, rebuilt when the parameters change; None without a float form."""
        src = (pid._joints_of(self.servo, sk.N_AXES), leadscrew.axes_of(self.screw_params, self.dt_s))
        if src[0] is not self._consts_src[0] or src[1] is not self._consts_src[1]:
            self._consts_src = src
            ok = len(src[0]) == sk.N_AXES == len(src[1])
            self._consts = (sk.pid_constants(src[0]), sk.screw_constants(src[1])) if ok else None
        return self._consts

    def _lag_constants(self) -> np.ndarray | None:
        """The hydraulic lines' per-axis ``(1 - a, rate_limit dt, lo, hi)`` as the compiled tick takes them;
        None when the parameters are not one float set of three axes."""
        lag = hydraulics._per_axis(self.hydraulic_params, self.dt_s, (3,))
        if lag is not self._lag_src:
            self._lag_src = lag
            self._lag = np.array(lag, dtype=float) if len(lag) == 3 else None
        return self._lag

    def _warm_up(self) -> None:
        """One call of the tick's kernel on a copy of the delay line, the arm's state kept as it is."""
        inputs = self._kernel_inputs()
        if inputs is not None:
            state, consts = inputs
            mk.step(state._replace(line=state.line.copy()), consts, self.target, self._opening())

    def _opening(self) -> float:
        return float(self.setpoint.gripper_opening_m)

    def _kernel_inputs(self) -> tuple[mk.TickState, mk.TickConstants] | None:
        """The compiled tick's state and constants records; None when the parameters or states have no
        float form there."""
        consts, state = self._kernel_constants(), self._kernel_state()
        if consts is None or state is None:
            return None
        return state, consts

    def _kernel_constants(self) -> mk.TickConstants | None:
        """The constants the compiled tick takes: functions of ``servo``, ``screw_params``,
        ``hydraulic_params``, ``dt_s`` and ``geometry`` only; None when they have no float form there."""
        if not self.dt_s > 0:
            return None
        consts, lag = self._servo_constants(), self._lag_constants()
        if consts is None or lag is None:
            return None
        geom = self.geometry
        return mk.TickConstants(
            pid=consts[0], screw=consts[1], dt_s=float(self.dt_s), lag=lag, stage=geom._stage_constants,
            tol_m=PARALLEL_FK_TOL_M, accept_m=PARALLEL_FK_ACCEPT_M, max_iter=PARALLEL_FK_MAX_ITER,
            limits=geom.limits.floats, gripper_offset_m=float(geom.gripper_offset_m),
        )  # fmt: skip

    def _kernel_state(self) -> mk.TickState | None:
        """The state the compiled tick takes; None when it has no float form there."""
        x, hydro = self._servo_array(), self._hydro_floats()
        if x is None or hydro is None:
            return None
        line, head, wrist = hydro
        measured = self._measured
        if measured is not None:  # the stage the compiled tick solved last: its floats are the seed
            i = measured[0]
            seed = (i[mk.STAGE], i[mk.STAGE + 1], i[mk.STAGE + 2], i[mk.STAGE + 3])
        else:
            stage = self._stage_seed()
            seed = (float(stage[0]), float(stage[1]), float(stage[3]), float(stage[4]))
        return mk.TickState(servo=x, line=line, head=head, wrist=wrist, seed=seed)

    def _step_compiled(self, target: np.ndarray) -> bool:
        """The tick in :mod:`console.devices.measure_kernel`; False when the parameters or states have
        no float form there (then :meth:`step` uses the array steps)."""
        inputs = self._kernel_inputs()
        if inputs is None:
            return False
        state, consts = inputs
        self._take_step(state.line, *mk.step(state, consts, target, self._opening()))
        return True

    def _take_step(self, line: np.ndarray, servo: np.ndarray, T: np.ndarray, info: np.ndarray) -> None:
        """The state after :func:`console.devices.measure_kernel.step` (which advanced ``line``)."""
        self._servo_x, self._screws, self._servo, self._screws_f = servo, None, None, None
        i = info.tolist()
        y = (i[mk.WRIST], i[mk.WRIST + 1], i[mk.WRIST + 2])
        self._hydro, self._hydro_f = None, (line, int(i[mk.HEAD]), y)
        self._hydro_rate = (i[mk.RATE], i[mk.RATE + 1])
        t3, l1, l2, t6 = self._screw_floats()[2]
        if not i[mk.OK]:
            self._measure((t3, l1, l2, t6, y[0], y[1]), y[2])  # the Python checks name what failed
            return
        self._measured, self.T_measured = (i, t3, l1, l2, t6, y), T

    @property
    def joints(self) -> slave_kin.SlaveJoints:
        """The measured joint state (built from the compiled tick's floats when first read)."""
        if self._measured is not None:
            self._settle()
        return self._joints

    @joints.setter
    def joints(self, value: slave_kin.SlaveJoints) -> None:
        self._measured, self._joints = None, value

    def _settle(self) -> None:
        """The stage and joint state of the compiled tick's last measurement, from its floats."""
        i, t3, l1, l2, t6, y = self._measured
        self._measured = None
        f = mk.FRAME
        frame = (
            (i[f], i[f + 1], i[f + 2]),
            i[f + 3],
            (i[f + 4], i[f + 5], i[f + 6]),
            (i[f + 7], i[f + 8], i[f + 9]),
        )
        stage = solved_stage(
            i[mk.STAGE : mk.STAGE + 4], t3, l1, l2, t6, i[mk.EXACT] == 1.0, frame,
            tuple(i[mk.BALL_R : mk.BALL_R + 9]), self.geometry,
        )  # fmt: skip
        joints = slave_kin.stage_joints(stage, (t3, l1, l2, t6, y[0], y[1]), y[2])
        self._stage, self._stage_of, self._joints = stage, joints, joints

    def step(self) -> None:
        target = self.target = six_actuators(self.target)  # also an assigned one: the kernel reads six values
        if self._step_compiled(target):
            return
        self.servo_state, out = pid.step(
            self.servo, self.servo_state, target[:4], self.screws.x_load_si, self.dt_s
        )
        self.screws, _ = leadscrew.step(
            self.screw_params, self.screws, LeadScrewInputs(out.u_si, np.zeros(4)), self.dt_s
        )
        t = target.tolist()
        before = self.hydro.position_si
        self.hydro, hout = hydraulics.step(
            self.hydraulic_params, self.hydro, (t[4], t[5], float(self.setpoint.gripper_opening_m)), self.dt_s
        )
        self._hydro_rate = tuple(((hout.position_si[:2] - before[:2]) / self.dt_s).tolist())
        y = hout.position_si.tolist()
        x = self._screw_floats()[2]
        self._measure((x[0], x[1], x[2], x[3], y[0], y[1]), y[2])

    def _measure(self, actuators: tuple, opening: float) -> None:
        """The measured joints and pose from actuator values, in Python: the numerical stage solve, then the
        tool pose; a transient outside the modelled range keeps the last measured pose."""
        try:
            joints, stage = slave_kin.parallel_forward_kinematics_from(
                actuators, self._stage_seed(), self.geometry, opening
            )
        except WorkspaceError:
            return
        self._stage, self._stage_of = stage, joints
        self.joints = joints
        # The solve's own ball rotation: t1..t3 were derived from it, and their trig would give it back
        # only to the last bits.
        _, t4, t5, t6 = joints.serial[2:]
        R, p = tool_pose(stage.shaft[2], t4, t5, t6, self.geometry.gripper_offset_m)
        self.T_measured = np.fromiter(
            (R[0], R[1], R[2], p[0], R[3], R[4], R[5], p[1], R[6], R[7], R[8], p[2], 0.0, 0.0, 0.0, 1.0),
            float,
            16,
        ).reshape(4, 4)

    def _stage_seed(self) -> slave_kin.ParallelJoints:
        """Start of the gross stage's Newton solve: its last solution, or, when :attr:`joints` was set from
        elsewhere (a device link, a reset), the stage joints of that state. (Extrapolating the last two
        solutions was tried: the screws' stick-slip leaves the start ~1e-6 m off, still two iterations.)"""
        if self._measured is not None:
            self._settle()
        if self._stage is None or self._stage_of is not self.joints:
            return slave_kin.parallel_joints(self.joints, self.geometry)
        return self._stage

    @property
    def actuators_measured(self) -> list[float]:
        y = self._hydro_floats()
        wrist = y[2][:2] if y is not None else self.hydro.position_si[:2].tolist()
        return [*self._screw_floats()[2], *wrist]


def _read_only(x: np.ndarray, bounds: tuple[int, ...]) -> list[np.ndarray]:
    """Read-only views ``x[bounds[i]:bounds[i + 1]]``: the published state never changes under a reader."""
    views = [x[lo:hi] for lo, hi in itertools.pairwise(bounds)]
    for v in views:
        v.flags.writeable = False
    return views
