"""Headless experiments: scripted tasks through the simulated workstation, metrics as one JSON object.

The 6-DOF tasks drive the full :class:`~console.sim.world.World` (master, channel, controller, safety layer,
slave, tissue) with a scripted operator: the hand impedance tracks an intended handle path, so runs are
repeatable without a person and deterministic for a seed. ``approach`` and ``contact-sine`` without a
controller reproduce the report's 1-DOF hybrid-control simulations of section 6.2.3 (figs. 6.2, 6.3).
``press-points`` (:mod:`console.sim.press_points`) reaches and presses three tissue points, by direct
teleoperation (``mode="direct"``, a move-and-wait operator) or as one supervisory plan.

References: Cavusoglu 1997, section 5.2.2 (tasks and metrics) and section 6.2.3.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from console.plant import operator as op
from console.sim.liveconfig import LiveConfig, apply_patch, default_config
from console.sim.orientation import R_FULCRUM_MASTER
from console.sim.world import World, WorldParams
from console.teleop.metrics import task_metrics

TASKS = ("pointing", "constant-force", "approach", "contact-sine", "press-points")
#: How ``press-points`` is done (the other tasks are direct teleoperation).
MODES = ("direct", "supervisory")
DURATION_S = {"pointing": 4.0, "constant-force": 4.0, "approach": 3.0, "contact-sine": 5.0}
#: Handle offsets of the pointing targets in the master base frame (m): right, forward-down, left.
POINTING_TARGETS_M = ((0.03, 0.0, 0.0), (0.0, 0.02, -0.02), (-0.03, 0.0, 0.01))
#: Force the constant-force operator tries to hold on the tissue (N) and its own correction rate.
TARGET_FORCE_N = 2.0
OPERATOR_FORCE_GAIN_M_PER_N_S = 0.01
#: Samples between progress reports.
PROGRESS_EVERY = 100
#: Samples between readings of the camera (its own update rate, 100 Hz).
CAMERA_EVERY = 10


def run_experiment(
    task: str,
    controller: str | None = None,
    delay_ms: float = 0.0,
    gains: dict | None = None,
    seed: int = 0,
    duration_s: float | None = None,
    progress: Callable[[float], None] | None = None,
    safety: bool = True,
    config_patch: dict | None = None,
    mode: str = "direct",
) -> dict:
    """Run ``task`` and return its metrics (JSON-ready). Raises ValueError for bad arguments.

    ``config_patch``: more of the live config, as ``PATCH /api/config`` takes it (e.g. the safety bounds),
    applied after the controller, delay and gains. ``mode``: direct or supervisory (``press-points`` only;
    the other tasks are direct)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid: {', '.join(TASKS)}")
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; valid: {', '.join(MODES)}")
    if mode != "direct" and task != "press-points":
        raise ValueError(f"mode {mode!r} is for the press-points task; {task} is direct teleoperation")
    if not (isinstance(delay_ms, int | float) and math.isfinite(delay_ms) and delay_ms >= 0.0):
        raise ValueError(f"delay_ms must be a finite number >= 0, got {delay_ms!r}")
    if duration_s is not None and not (math.isfinite(duration_s) and 0.0 < duration_s <= 120.0):
        raise ValueError("duration_s must be in (0, 120] s")
    if controller is None and task in ("approach", "contact-sine"):
        return _report_scenario(task, seed, duration_s, progress)
    config = _config(controller, delay_ms, gains or {}, safety, config_patch)
    world = World(WorldParams(seed=seed), config)
    if task == "press-points":
        from console.sim.press_points import run_press_points

        return run_press_points(world, mode, duration_s, progress)
    duration = duration_s or DURATION_S[task]
    return _run_world(world, task, duration, progress)


def _config(
    controller: str | None, delay_ms: float, gains: dict, safety: bool, more: dict | None = None
) -> LiveConfig:
    base = default_config()
    patch: dict = {"delay_ms": {"forward": delay_ms, "backward": delay_ms}, "safety": {"enabled": safety}}
    if controller is not None:
        patch["controller"] = controller
    if gains:
        patch["gains"] = gains
    try:
        config = apply_patch(base, patch)
        return apply_patch(config, more) if more else config
    except ValueError as exc:
        raise ValueError(str(exc)) from None


def _report_scenario(task, seed, duration_s, progress) -> dict:
    from console.safety import scenarios

    kwargs = {"seed": seed} | ({"duration_s": duration_s} if duration_s else {})
    out = scenarios.run_approach(**kwargs) if task == "approach" else scenarios.run_contact_sine(**kwargs)
    if progress is not None:
        progress(1.0)
    return {"model": "1dof-report-6.2.3", **out}


def _intended(task: str, t: float, home: np.ndarray, world: World, state: dict) -> np.ndarray:
    """The operator's intended handle position at time ``t`` (master base frame)."""
    down = np.array([0.0, 0.0, -1.0])
    if task == "pointing":
        seg = min(int(t / 1.2), len(POINTING_TARGETS_M) - 1)
        x0 = home if seg == 0 else home + np.array(POINTING_TARGETS_M[seg - 1])
        x1 = home + np.array(POINTING_TARGETS_M[seg])
        return op.minimum_jerk(np.array(t), x0, x1, 0.6, t0_s=1.2 * seg).x_m
    if task == "approach":
        return home + down * min(0.025 * t, 0.055)
    if task == "contact-sine":
        press = min(0.025 * t, 0.05)
        wave = 0.01 * math.sin(2 * math.pi * 0.5 * (t - 2.0)) if t > 2.0 else 0.0
        return home + down * (press + wave)
    # constant-force: a slow human force loop on top of the hand impedance.
    f = float(np.linalg.norm(world.f_tissue))
    state["depth"] = float(np.clip(state.get("depth", 0.0) + OPERATOR_FORCE_GAIN_M_PER_N_S
                                   * (TARGET_FORCE_N - f) * world.params.dt_s * 10, 0.0, 0.07))  # fmt: skip
    return home + down * state["depth"]


class _CameraLog:
    """The scope over a run: whether the tool tip was in view, and the pointing error (the optical axis to
    the look-at point in the look_at mode, to the tool tip otherwise), at the camera's update rate."""

    def __init__(self, world: World):
        self.world = world
        self.in_view: list[bool] = []
        self.error_deg: list[float] = []

    def sample(self) -> None:
        cam = self.world.camera_json()
        self.in_view.append(cam["tool_in_view"])
        self.error_deg.append(cam["pointing_error_deg"])

    def metrics(self) -> dict:
        c = self.world.config.camera
        e = np.asarray(self.error_deg)
        return {
            "camera_mode": c.mode, "video_latency_ms": c.video_latency_ms, "mapping_frame": c.mapping_frame,
            "tool_in_view_fraction": float(np.mean(self.in_view)),
            "camera_pointing_error_deg": float(e.mean()), "camera_pointing_error_max_deg": float(e.max()),
        }  # fmt: skip


def _run_world(world: World, task: str, duration_s: float, progress) -> dict:
    dt = world.params.dt_s
    n = round(duration_s / dt)
    home = world.master.position_m.copy()
    f_env = np.zeros((n, 3))
    f_felt = np.zeros((n, 3))
    err = np.zeros((n, 3))
    energy = np.zeros(n)
    target_err = np.zeros((n, 3))
    state: dict = {}
    overrides = 0
    camera = _CameraLog(world)
    for k in range(n):
        t = k * dt
        world.set_target(_intended(task, t, home, world, state))
        world.step()
        x_m, _, _ = world.mapped()
        f_env[k] = world.f_tissue
        f_felt[k] = world.f_m  # F_m: force resisting the operator, slave coordinates, before power scaling
        err[k] = x_m - world.slave.T_measured[:3, 3]
        energy[k] = world.energy_j
        if task == "pointing":
            goal = world.clutch.p_slave_anchor + world.config.scale * (
                R_FULCRUM_MASTER @ np.array(POINTING_TARGETS_M[-1])
            )
            target_err[k] = world.slave.T_measured[:3, 3] - goal
        overrides += bool(world.safety_active)
        if k % CAMERA_EVERY == 0:
            camera.sample()
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k / n)
    t_s = np.arange(n) * dt
    c = world.config
    # Force error F_m - F_e, with F_e = -(tissue force on the tip) in the 1-DOF sign convention.
    m = task_metrics(
        t_s, f_env, position_error=err, force_error=f_felt + f_env,
        target_error=target_err if task == "pointing" else None, energy=energy[:, None],
        force_limit_n=c.safety.f_max_n, contact_threshold_n=0.05, dt_s=dt, vector=True,
    )  # fmt: skip
    if progress is not None:
        progress(1.0)
    out = {k: (None if np.isnan(v) else float(v)) if np.ndim(v) == 0 else np.asarray(v).tolist()
           for k, v in m.items()}  # fmt: skip
    if task == "constant-force":
        tail = np.linalg.norm(f_env[n // 2 :], axis=1)
        out["force_hold_rms_n"] = float(np.sqrt(np.mean((tail - TARGET_FORCE_N) ** 2)))
    out.update(camera.metrics())
    out.update(
        task=task, model="6dof", controller=c.controller, delay_ms=c.delay_ms.forward, gains=c.gains,
        duration_s=duration_s, safety_enabled=c.safety.enabled, safety_override_samples=overrides,
        events=world.events.total, final_mode=world.mode,
    )  # fmt: skip
    return out
