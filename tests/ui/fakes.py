"""Test doubles for the console's UI: a controller registry and a small kinematic world.

The world implements the loop's commands and snapshot shape (``console.sim.snapshot``) with simple
first-order motion and a spring tissue, so the UI can be driven end to end without the plant, controllers or
safety layer. The real controller registry is used when it exists; otherwise a fake one of the same shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from console.sim import liveconfig
from console.sim.commands import Clutch, Enable, EStop, PatchConfig, Reset, SetMasterTarget, SetTissueMesh
from console.ui import layout


def trusting(cmd):
    """``(answer, command)`` of a test double for a possibly signed command: the real world checks roles and
    the lease (console.sim.lease); a double trusts the signer, answers the lease's own commands as if
    granted (``answer``), and handles any other command as it is (``answer`` None)."""
    if type(cmd).__name__ != "Signed":
        return None, cmd
    actor, inner = cmd.actor, cmd.command
    answers = {
        "ReadEvents": {"events": [], "total": 0, "dropped": 0},
        "TakeLease": {"held": True, "holder": {**actor.to_json(), "since_unix_s": 0.0}},
        "ReleaseLease": {"held": False, "holder": None},
        "Note": {"noted": True},
    }
    return answers.get(type(inner).__name__), inner


@dataclass(frozen=True)
class FakeGainSpec:
    name: str
    unit: str
    min: float
    max: float
    default: float
    help: str = ""


@dataclass(frozen=True)
class FakeController:
    title: str
    gains_schema: tuple


FAKE_CONTROLLERS = {
    "position": FakeController(
        "Position (PD), no force feedback",
        (FakeGainSpec("kp", "N/m", 0.0, 5000.0, 800.0), FakeGainSpec("kd", "N s/m", 0.0, 100.0, 20.0)),
    ),
    "kff_rsc": FakeController(
        "Kinesthetic force feedback with remote site compliance",
        (
            FakeGainSpec("kp", "N/m", 0.0, 5000.0, 800.0),
            FakeGainSpec("kf", "", 0.0, 2.0, 1.0, "force feedback gain"),
            FakeGainSpec("kc", "N/m", 10.0, 2000.0, 300.0),
        ),
    ),
    "wave": FakeController("Wave variables", (FakeGainSpec("b", "N s/m", 1.0, 100.0, 20.0),)),
}


def _real_registry_works() -> bool:
    try:
        liveconfig.default_config()
        return True
    except Exception:  # not written yet, or not in the shape the live config expects
        return False


def registry() -> dict:
    """The real controller registry when the live config can use it, else the fake one."""
    _install_registry()
    return dict(liveconfig.controller_specs())


def _install_registry() -> None:
    if not _real_registry_works():
        liveconfig.controller_specs = lambda: FAKE_CONTROLLERS


MASTER_HOME_M = np.array([0.0, -0.05, 0.17])  # the stylus handle point at the zero configuration
SLAVE_HOME_M = np.array([0.0, 0.0, 0.08])
TISSUE_DEPTH_M = layout.DEFAULT_TISSUE_DEPTH_M
K_HAND_N_PER_M = 300.0  # the simulated hand's stiffness towards the operator's target
TAU_HAND_S = 0.03
TAU_SLAVE_S = 0.02
K_SERVO_N_PER_M = 3000.0
HISTORY = 2200  # samples of delay history (> 2 s at 1 kHz)


def _pose(p, q=(1.0, 0.0, 0.0, 0.0)) -> dict:
    return {"position_m": [float(x) for x in p], "wxyz": [float(x) for x in q]}


class FakeWorld:
    def __init__(self, dt_s: float = 1e-3):
        _install_registry()
        self.dt = dt_s
        self.config = liveconfig.default_config()
        self.R = layout.R_fulcrum_master_base()
        self.tissue_name = "plane"
        self._home()

    # joint states for the snapshot: from the kinematics when they exist, so the machines draw right --------
    def _master_joints(self) -> list[float]:
        try:
            from console.kinematics.master import forward_kinematics_and_jacobian
        except ImportError:
            return [0.0] * 6
        import viser.transforms as vtf

        q = self.q_m
        R_goal = vtf.SO3(self.target_q).as_matrix()
        for _ in range(3):  # damped least squares, warm-started: the handle moves little between snapshots
            T, J = forward_kinematics_and_jacobian(q)
            R = T[:3, :3]
            e = np.concatenate([R.T @ (self.p_m - T[:3, 3]), vtf.SO3.from_matrix(R.T @ R_goal).log()])
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e)
            q[2] = np.clip(q[2], -0.075, 0.075)
        self.q_m = q
        return q.tolist()

    def _slave_joints(self) -> tuple[list[float], list[float]]:
        try:
            from console.kinematics.slave import inverse_kinematics
        except ImportError:
            return [0.0, 0.0, 0.0, float(np.linalg.norm(self.p_s)), 0.0, 0.0], [0.0] * 6
        T = np.eye(4)
        T[:3, 3] = self.p_s
        try:
            self.j_s = inverse_kinematics(T, previous=self.j_s)
        except Exception:
            pass  # outside the workspace: keep the last joints
        if self.j_s is None:
            return [0.0, 0.0, 0.0, float(np.linalg.norm(self.p_s)), 0.0, 0.0], [0.0] * 6
        return [float(x) for x in self.j_s.serial], [float(x) for x in self.j_s.actuators]

    def _home(self) -> None:
        self.t = 0.0
        self.mode = "following"
        self.target = MASTER_HOME_M.copy()
        self.target_q = np.array([1.0, 0.0, 0.0, 0.0])
        self.p_m = MASTER_HOME_M.copy()
        self.p_s = SLAVE_HOME_M.copy()
        self.setpoint = SLAVE_HOME_M.copy()
        self.offset = SLAVE_HOME_M - self.config.scale * self.R @ MASTER_HOME_M
        self.hist_m = np.tile(self.p_m, (HISTORY, 1))
        self.hist_f = np.zeros((HISTORY, 3))
        self.k = 0
        self.f_env = np.zeros(3)
        self.f_fb = np.zeros(3)
        self.v_n = 0.0
        self.energy = 0.0
        self.events: list[dict] = []
        self.q_m = np.zeros(6)
        self.j_s = None

    # commands ---------------------------------------------------------------------------------------
    def handle(self, cmd):
        answer, cmd = trusting(cmd)
        if answer is not None:
            return answer
        if isinstance(cmd, PatchConfig):
            self.config = liveconfig.apply_patch(self.config, cmd.patch)
            return self.config.to_json()
        if isinstance(cmd, SetMasterTarget):
            self.target = np.asarray(cmd.position_m, dtype=float)
            self.target_q = np.asarray(cmd.wxyz, dtype=float)
        elif isinstance(cmd, Clutch):
            if cmd.engaged and self.mode == "clutched":
                self.offset = self.setpoint - self.config.scale * self.R @ self.p_m
                self.mode = "following"
            elif not cmd.engaged and self.mode == "following":
                self.mode = "clutched"
        elif isinstance(cmd, EStop):
            self.mode = "estop"
            self._event("estop", cmd.reason)
        elif isinstance(cmd, Reset):
            self._home()
        elif isinstance(cmd, Enable):
            if self.mode != "estop":
                self.mode = "following"
        elif isinstance(cmd, SetTissueMesh):
            self.tissue_name = cmd.name
        else:
            raise ValueError(f"unknown command {cmd!r}")
        return {"mode": self.mode}

    def _event(self, kind: str, message: str) -> None:
        self.events = [*self.events[-9:], {"time_s": self.t, "kind": kind, "message": message, "values": {}}]

    # stepping ---------------------------------------------------------------------------------------
    def step(self) -> None:
        cfg = self.config
        if not cfg.running:
            return
        dt = self.dt
        self.t += dt
        # The hand pulls the handle towards the operator's target; the displayed force pushes back.
        rest = self.target + self.f_fb / K_HAND_N_PER_M
        self.p_m = self.p_m + (rest - self.p_m) * (dt / TAU_HAND_S)
        self.k += 1
        self.hist_m[self.k % HISTORY] = self.p_m
        p_m_delayed = self.hist_m[(self.k - cfg.delay_ms.forward) % HISTORY]
        if self.mode == "following" or self.mode == "safety_override":
            self.setpoint = cfg.scale * self.R @ p_m_delayed + self.offset
        if self.mode != "estop":
            goal = self.setpoint.copy()
            k = cfg.tissue.stiffness_n_per_m
            if goal[2] > TISSUE_DEPTH_M:  # the servo spring against the tissue spring
                goal[2] = (K_SERVO_N_PER_M * goal[2] + k * TISSUE_DEPTH_M) / (K_SERVO_N_PER_M + k)
            p_prev = self.p_s
            self.p_s = self.p_s + (goal - self.p_s) * (dt / TAU_SLAVE_S)
            self.v_n = (self.p_s[2] - p_prev[2]) / dt
        pen = self.p_s[2] - TISSUE_DEPTH_M
        f_prev = self.f_env
        self.f_env = np.array([0.0, 0.0, -cfg.tissue.stiffness_n_per_m * pen]) if pen > 0 else np.zeros(3)
        self.energy += float(f_prev[2] * self.v_n * dt)  # energy the tissue force did on the tool
        self.hist_f[self.k % HISTORY] = self.f_env
        f_delayed = self.hist_f[(self.k - cfg.delay_ms.backward) % HISTORY]
        gain = cfg.gains.get("kf", 1.0)
        self.f_fb = gain * self.R.T @ f_delayed if self.mode != "clutched" else np.zeros(3)
        active = cfg.safety.enabled and np.linalg.norm(self.f_env) > cfg.safety.f_max_n
        if self.mode == "following" and active:
            self.mode = "safety_override"
            self._event("safety", "force bound reached")
        elif self.mode == "safety_override" and not active:
            self.mode = "following"

    def snapshot(self) -> dict:
        cfg = self.config
        serial, actuators = self._slave_joints()
        return {
            "time_s": self.t,
            "mode": self.mode if cfg.running else "paused",
            "controller": cfg.controller,
            "delay_ms": cfg.delay_ms.model_dump(),
            "config": cfg.to_json(),
            "master": {
                "joints_rad": self._master_joints(),
                "pose": _pose(self.p_m, self.target_q),
                "target": _pose(self.target, self.target_q),
                "mapped": _pose(self.config.scale * self.R @ self.p_m + self.offset, self.target_q),
                "gripper": 1.0,
            },
            "slave": {
                "serial": serial,
                "actuators": actuators,
                "actuators_setpoint": actuators,
                "gripper_opening_m": 0.004,
                "pose": _pose(self.p_s),
                "setpoint": _pose(self.setpoint),
            },
            "forces": {
                "environment_n": self.f_env.tolist(),
                "feedback_n": self.f_fb.tolist(),
                "commanded_n": [0.0, 0.0, 0.0],
            },
            "safety": {
                "enabled": cfg.safety.enabled,
                "f_min_n": cfg.safety.f_min_n,
                "f_max_n": cfg.safety.f_max_n,
                "active": self.mode == "safety_override",
                "normal_velocity_m_s": self.v_n,
                "normal_force_n": float(np.linalg.norm(self.f_env)),
                "distance_m": TISSUE_DEPTH_M - float(self.p_s[2]),
                "events": list(self.events),
            },
            "tissue": {
                "kind": "plane",
                "point_m": [0.0, 0.0, TISSUE_DEPTH_M],
                "normal": [0.0, 0.0, -1.0],
                "revision": self.tissue_name,
            },
            "passivity_energy_j": self.energy,
            "link": {"status": "ok", "kind": "sim"},
            "loop": {"rate_hz": 0.0, "step_p99_ms": 0.0, "compute_p99_ms": 0.0, "overruns": 0, "ticks": 0},
        }


class InlineLoop:
    """The LoopClient's methods over a FakeWorld in this process, stepped by hand (fast GUI tests)."""

    def __init__(self, world: FakeWorld | None = None):
        self.world = world or FakeWorld()
        self.sent: list = []

    def snapshot(self) -> dict:
        return self.world.snapshot()

    def send(self, cmd) -> None:
        self.sent.append(cmd)
        self.world.handle(cmd)

    def call(self, cmd, timeout_s: float = 2.0):
        from console.sim.client import LoopError
        from console.sim.runner import _error_payload

        self.sent.append(cmd)
        try:
            return self.world.handle(cmd)
        except Exception as exc:
            raise LoopError(_error_payload(exc)) from exc

    def run(self, steps: int) -> dict:
        for _ in range(steps):
            self.world.step()
        return self.snapshot()
