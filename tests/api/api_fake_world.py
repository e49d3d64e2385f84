"""A test double of the loop's World (same ``handle``/``step``/``snapshot`` protocol) and of the
experiment runner, for the API tests. Importable by name in spawned children (conftest puts this folder on
``sys.path``, which spawn passes on).
"""

from __future__ import annotations

import os
import threading
import time
from collections import namedtuple

from console.sim import camera_arm, liveconfig
from console.sim.client import LoopError
from console.sim.commands import (
    AbortPlan,
    Clutch,
    Enable,
    EStop,
    PatchConfig,
    ReadPlan,
    Reset,
    SetCamera,
    SetMasterTarget,
    SetTissueMesh,
    SubmitPlan,
)
from console.sim.plan_commands import PlanNotFound
from console.sim.runner import _error_payload
from console.sim.snapshot_history import SnapshotHistory
from tests.ui.fakes import trusting

TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
VIEWER_URL = "http://127.0.0.1:8080"
FAKE_RUNNER = "api_fake_world:run_experiment"

GainSpec = namedtuple("GainSpec", "name unit min max default help")


class _Controller:
    def __init__(self, summary, *gains):
        self.summary = summary
        self.gains_schema = gains


CONTROLLERS = {
    "kff_rsc": _Controller(
        "Kinesthetic force feedback with rate-scaled compliance.",
        GainSpec("kp", "N/m", 0.0, 5000.0, 500.0, "position gain"),
        GainSpec("kd", "N s/m", 0.0, 100.0, 10.0, "damping"),
    ),
    "pd": _Controller("Position-position PD.", GainSpec("kp", "N/m", 0.0, 2000.0, 300.0, "position gain")),
    "wave": _Controller("Wave variables.", GainSpec("b", "N s/m", 0.1, 200.0, 20.0, "wave impedance")),
}


def fake_specs():
    return CONTROLLERS


def install_registry() -> None:
    """Point the live config at the fake registry (in the child process, or under monkeypatch)."""
    liveconfig.controller_specs = fake_specs


HOME = [0.0, 0.0, -0.05]
IDENTITY = [1.0, 0.0, 0.0, 0.0]


class FakeWorld:
    def __init__(self, link_lost: bool = False, stall_s: float = 0.0):
        install_registry()
        self.config = liveconfig.default_config()
        self.time_s = 0.0
        self.mode = "link_lost" if link_lost else "following"
        self.target = {"position_m": list(HOME), "wxyz": list(IDENTITY)}
        self.gripper = 1.0
        self.events: list[dict] = []
        self.stall_s = stall_s
        self.patches = 0
        self.camera = camera_arm.CameraArm()

    def _event(self, kind, message):
        event = {"time_s": self.time_s, "kind": kind, "message": message, "values": {}}
        self.events = [*self.events[-9:], event]

    def handle(self, cmd):
        answer, cmd = trusting(cmd)
        if answer is not None:
            return answer
        if isinstance(cmd, PatchConfig):
            if self.stall_s:
                time.sleep(self.stall_s)
            self.config = liveconfig.apply_patch(self.config, cmd.patch)
            self.patches += 1
            return self.config.to_json()
        if isinstance(cmd, SetMasterTarget):
            if self.mode == "estop":
                raise RuntimeError("e-stop latched: reset first")
            self.target = {"position_m": list(cmd.position_m), "wxyz": list(cmd.wxyz)}
            if cmd.gripper is not None:
                self.gripper = cmd.gripper
            return None
        if isinstance(cmd, Clutch):
            if self.mode in ("following", "clutched"):
                self.mode = "following" if cmd.engaged else "clutched"
            return None
        if isinstance(cmd, EStop):
            self.mode = "estop"
            self._event("estop", cmd.reason)
            return None
        if isinstance(cmd, Reset):
            self.mode = "following"
            if cmd.home:
                self.target = {"position_m": list(HOME), "wxyz": list(IDENTITY)}
            return None
        if isinstance(cmd, Enable):
            if self.mode in ("link_lost", "holding"):
                self.mode = "following"
            return None
        if isinstance(cmd, SetTissueMesh):
            return None
        if isinstance(cmd, SetCamera):
            return self._set_camera(cmd.patch)
        if isinstance(cmd, ReadPlan | AbortPlan):
            raise PlanNotFound("no plan yet" if cmd.plan_id is None else f"no plan {cmd.plan_id}")
        if isinstance(cmd, SubmitPlan):
            raise ValueError(
                f"plans run in the supervisory mode (PATCH /api/config mode), not {self.config.mode}"
            )
        raise TypeError(f"unknown command {type(cmd).__name__}")

    def _set_camera(self, patch: dict) -> dict:
        """The world's camera patch, all or nothing (without the motion: the fake arm stands still)."""
        fields = {k: v for k, v in patch.items() if k != "joints"}
        config = liveconfig.apply_patch(self.config, {"camera": fields}) if fields else self.config
        target = camera_arm.target_from_patch(self.camera, patch["joints"]) if "joints" in patch else None
        if target is not None and self.mode == "estop":
            raise RuntimeError("e-stop latched: reset first")
        self.config = config
        if target is not None:
            self.camera.set_target(target)
        return self.camera_json()

    def camera_json(self) -> dict:
        return camera_arm.camera_json(self.camera, self.config.camera, HOME)

    def step(self):
        self.time_s += 0.001

    def snapshot(self) -> dict:
        c = self.config
        pose = {"position_m": list(self.target["position_m"]), "wxyz": list(self.target["wxyz"])}
        return {
            "time_s": self.time_s,
            "mode": self.mode,
            "controller": c.controller,
            "delay_ms": c.delay_ms.model_dump(),
            "config": c.to_json(),
            "master": {"joints_rad": [0.0] * 6, "pose": pose, "target": pose, "gripper": self.gripper},
            "slave": {
                "serial": [0.0] * 6,
                "actuators": [0.0] * 6,
                "actuators_setpoint": [0.0] * 6,
                "gripper_opening_m": 0.005,
                "pose": pose,
                "setpoint": pose,
            },
            "forces": {"environment_n": [0.0] * 3, "feedback_n": [0.0] * 3, "commanded_n": [0.0] * 3},
            "safety": {
                "enabled": c.safety.enabled,
                "f_min_n": c.safety.f_min_n,
                "f_max_n": c.safety.f_max_n,
                "active": False,
                "normal_velocity_m_s": 0.0,
                "normal_force_n": 0.0,
                "distance_m": 0.01,
                "events": list(self.events),
            },
            "rendering": {
                "felt_stiffness_n_per_m": 50.0,
                "sample_time_s": 1e-3,
                "latency_samples": 2,
                "handle_damping_n_s_per_m": 0.4,
                "max_passive_stiffness_n_per_m": 800.0,
                "passive": True,
            },
            "camera": self.camera_json(),
            "passivity_energy_j": 0.0,
            "link": {"status": "lost" if self.mode == "link_lost" else "ok", "kind": "sim"},
        }


LOOP_STATS = {"rate_hz": 1000.0, "step_p99_ms": 1.0, "compute_p99_ms": 0.1, "overruns": 0, "ticks": 1}


class InlineLoop:
    """The LoopClient methods over a FakeWorld in this process: pure route tests, no loop process."""

    def __init__(self, world: FakeWorld | None = None):
        self.world = world or FakeWorld()
        self.alive = True
        self.timeout = False
        self.stopped = False  # the loop process ended while a request waited (LoopClient: "Stopped")
        self._lock = threading.Lock()
        self.history = SnapshotHistory()  # as LoopClient's: every snapshot published
        self._snap = self._publish()

    def _publish(self) -> dict:
        self.world.step()
        snap = self.world.snapshot()
        snap["loop"] = dict(LOOP_STATS)
        self.history.push(snap)
        return snap

    def snapshot(self) -> dict:
        with self._lock:
            return self._snap

    def run(self, ticks: int, every: int = 10) -> dict:
        """``ticks`` ticks of the world, a snapshot published after every ``every`` (the loop's 100 Hz)."""
        with self._lock:
            for i in range(1, ticks + 1):
                if i % every:
                    self.world.step()
                else:
                    self._snap = self._publish()
            return self._snap

    def send(self, cmd) -> None:
        with self._lock:
            self.world.handle(cmd)
            self._snap = self._publish()

    def call(self, cmd, timeout_s: float = 2.0):
        if self.timeout:
            raise LoopError({"error": f"the loop did not answer within {timeout_s:g} s", "type": "Timeout"})
        if self.stopped:
            raise LoopError({"error": "the loop process has stopped", "type": "Stopped"})
        with self._lock:
            try:
                payload = self.world.handle(cmd)
            except Exception as exc:
                raise LoopError(_error_payload(exc)) from exc
            self._snap = self._publish()
            return payload


# -- experiments -------------------------------------------------------------------------------------
TASKS = ("reach", "palpate", "fail", "slow", "crash")


def run_experiment(task, controller=None, delay_ms=0.0, gains=None, seed=0, duration_s=None, progress=None):
    """Pretend to run: a few progress steps, then metrics that echo the parameters."""
    if task == "crash":
        os._exit(3)  # the worker process dies mid-run
    steps = 100 if task == "slow" else 5
    for i in range(steps):
        time.sleep(0.02 if task == "slow" else 0.01)
        if progress is not None:
            progress((i + 1) / steps)
    if task == "fail":
        raise ValueError("the fake task failed on purpose")
    return {
        "task": task,
        "controller": controller,
        "delay_ms": delay_ms,
        "seed": seed,
        "gains": dict(gains or {}),
        "rms_error_m": 0.001 * (1 + delay_ms / 100),
    }
