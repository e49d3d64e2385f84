"""Commands to the world: validated first, applied whole or not at all (the loop never dies of one).

References: ARCHITECTURE.md (single owner of state: commands are the only way in).
"""

from __future__ import annotations

import math
import time

import numpy as np

from console.config import MASTER_REACH_M, WATCHDOG_S
from console.kinematics import se3
from console.plant import tissue as tissue_mod
from console.plant.tissue_grid import height_grid_from_mesh
from console.safety import monitor as monitor_mod
from console.safety.events import Event
from console.safety.hybrid import SafetyState
from console.sim import camera_arm, camera_control, lease, plan_commands, tissue_commands
from console.sim import commands as cmd
from console.sim.liveconfig import CameraConfig, ConfigError, apply_patch
from console.sim.world_snapshot import bound_covers
from console.teleop import channel as chan


def handle(w, command):
    if isinstance(command, cmd.Signed):
        return lease.handle(w, command.actor, command.command)
    if isinstance(command, cmd.PatchConfig):
        return _patch(w, command.patch)
    if isinstance(command, cmd.SetMasterTarget):
        return _set_target(w, command)
    if isinstance(command, cmd.SetCamera):
        return _set_camera(w, command.patch)
    if isinstance(command, cmd.SubmitPlan | cmd.AbortPlan | cmd.ReadPlan):
        return plan_commands.handle(w, command)
    if isinstance(command, cmd.LookAtRay):
        point = _first_hit(w, command.origin_m, command.direction)
        return _set_camera(w, {"mode": "look_at", "look_at_m": point})
    if isinstance(command, cmd.TissueHit):
        point = _first_hit(w, command.origin_m, command.direction)
        return {"point_m": point, "normal": _outward(w, np.asarray(point))}
    if isinstance(command, cmd.Clutch):
        if not command.engaged and not w.clutched:
            w.freeze()
            w.clutched = True
        elif command.engaged and w.clutched:
            w.clutched = False
            w.realign()  # re-anchors unless a hold or e-stop still freezes the command
        return {"clutched": w.clutched}
    if isinstance(command, cmd.EStop):
        # Every press stands (one between a reset and the next tick included); a press while the e-stop is
        # latched, or already pressed for this tick, is not logged twice.
        if not w.estop_requested and (w.reset_requested or not _estopped(w)):
            w.log(Event(w.t_s, "estop", f"e-stop requested: {command.reason}", {}, "critical"))
        w.estop_requested = True
        return {"mode": "estop"}
    if isinstance(command, cmd.Reset):
        return _reset(w, command.home)
    if isinstance(command, cmd.Enable):
        if _estopped(w):
            raise ValueError("the e-stop is latched: reset it first")
        if w.link_health()["status"] != "ok":
            # Not remembered for later: resuming takes an Enable once the device answers again.
            raise ValueError("the device link is lost: Enable once it is back")
        w.holding = False
        for dev in (w.master, w.slave):  # linked devices held after a stall may enable again
            enable = getattr(dev, "enable", None)
            if enable is not None:
                enable()
        w.realign()
        return {"mode": w.mode}
    if isinstance(command, cmd.SetTissueMesh):
        return _set_tissue_mesh(w, command)
    if isinstance(command, cmd.RestoreDefaultTissue):
        return restore_default_tissue(w)
    if isinstance(command, cmd.SetTissueScene):
        return tissue_commands.set_scene(w, command.patch)
    if isinstance(command, cmd.ReadTactileMap):
        return tissue_commands.read_map(w)
    raise ValueError(f"unknown command {type(command).__name__}")


def _estopped(w) -> bool:
    """The e-stop is latched, by the monitor or by a tick that raised: only a reset ends it."""
    return w.mode == "estop" or w.fault_info is not None


#: A tissue mesh larger than this is refused (the contact query must stay cheap at 1 kHz).
MAX_TISSUE_FACES = 200_000


def _set_tissue_mesh(w, c: cmd.SetTissueMesh) -> dict:
    """A triangle mesh in the fulcrum frame (e.g. a reconstructed surface) becomes the tissue."""
    v = np.asarray(c.vertices_m, dtype=float)
    f = np.asarray(c.faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.all(np.isfinite(v)):
        raise ValueError("tissue mesh: vertices_m must be finite, shape (V >= 3, 3)")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 1 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError("tissue mesh: faces must be integers, shape (F >= 1, 3)")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError("tissue mesh: a face index is outside the vertex list")
    if len(f) > MAX_TISSUE_FACES:
        raise ValueError(f"tissue mesh: {len(f)} faces, at most {MAX_TISSUE_FACES}")
    # A height field (any reconstructed depth map) is resampled for microsecond contact queries; anything
    # else keeps the exact mesh distance, which costs about a millisecond per query.
    grid = height_grid_from_mesh(v, f.astype(int))
    w.surface = grid if grid is not None else tissue_mod.MeshSurface.from_arrays(v, f.astype(int))
    w.palpation = None
    w.tissue_revision += 1
    w.tissue_name = str(c.name)[:64]
    return {"tissue": w.tissue_name, "revision": w.tissue_revision}


def restore_default_tissue(w) -> dict:
    """The tissue the world starts with, under a new revision (the viewer redraws it)."""
    from console.sim.world import default_surface

    w.surface = default_surface()
    w.palpation = None
    w.tissue_revision += 1
    w.tissue_name = "default"
    return {"tissue": w.tissue_name, "revision": w.tissue_revision}


def _set_target(w, c: cmd.SetMasterTarget) -> dict:
    if c.refuse_in_estop and _estopped(w):
        raise ValueError("the e-stop is latched: the master target is refused until a reset")
    p = np.asarray(c.position_m, dtype=float)
    q = np.asarray(c.wxyz, dtype=float)
    if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError("master target needs a finite position_m (3) and wxyz (4)")
    if np.linalg.norm(p) > MASTER_REACH_M:
        raise ValueError(
            f"master target is {np.linalg.norm(p):.3f} m from the base; reach is {MASTER_REACH_M} m"
        )
    if not 0.5 < np.linalg.norm(q) < 2.0:
        raise ValueError("wxyz must be a (near) unit quaternion")
    if c.gripper is not None:
        if not (math.isfinite(c.gripper) and 0.0 <= c.gripper <= 1.0):
            raise ValueError("gripper must be in [0, 1]")
        w.gripper_cmd = float(c.gripper)
    w.target_p = p
    w.target_R = se3.quaternion_wxyz_to_matrix(q / np.linalg.norm(q))
    return {"accepted": True}


#: The fields of a camera patch besides the live config's camera fields.
_CAMERA_FIELDS = frozenset({"joints", "pedal", *CameraConfig.model_fields})


def _set_camera(w, patch) -> dict:
    """Validate the whole camera patch, then apply it: the config's camera fields and the arm's target."""
    if not isinstance(patch, dict):
        raise ConfigError("camera", f"must be an object, got {type(patch).__name__}")
    unknown = sorted(set(patch) - _CAMERA_FIELDS)
    if unknown:
        raise ConfigError(unknown[0], f"unknown field; allowed: {', '.join(sorted(_CAMERA_FIELDS))}")
    fields = {k: v for k, v in patch.items() if k not in ("joints", "pedal")}
    try:
        new = apply_patch(w.config, {"camera": fields}) if fields else w.config
        look = _look_at(w, w.config, new)
    except ConfigError as exc:  # the camera's own fields, as PATCH /api/camera names them
        raise ConfigError(exc.field.removeprefix("camera."), exc.message) from None
    target = camera_arm.target_from_patch(w.camera, patch["joints"]) if "joints" in patch else None
    if target is not None:
        error = camera_arm.clearance_error(target, w.surface)
        if error is not None:
            raise ConfigError("joints.insertion_m", error)
    if target is not None and _estopped(w):
        raise ValueError("the e-stop is latched: the camera target is refused until a reset")
    if target is not None and new.camera.mode in ("follow", "look_at"):
        raise ConfigError("joints", f"the {new.camera.mode} mode drives the arm: set the mode to fixed first")
    pedal = patch.get("pedal")
    if pedal is not None:
        if not isinstance(pedal, bool):
            raise ConfigError("pedal", f"must be true or false, got {pedal!r}")
        if pedal and new.camera.mode != "clutch":
            mode = new.camera.mode
            raise ConfigError("pedal", f"the camera pedal drives the scope in the clutch mode, not {mode}")
        if pedal and _estopped(w):
            raise ValueError("the e-stop is latched: the camera pedal is refused until a reset")
    if new is not w.config:
        _apply(w, {"camera": fields}, new, look)
    if target is not None:
        w.camera.set_target(target)
    if pedal is True:
        w.press_camera_pedal()
    elif pedal is False:
        w.release_camera_pedal()
    return w.camera_json()


#: Ray marching onto the tissue: at most this many steps, this far (m), to within this gap (m).
RAY_STEPS = 400
RAY_REACH_M = 1.0
RAY_TOLERANCE_M = 1e-5


def _first_hit(w, origin_m, direction) -> list[float]:
    """Where the ray first meets the tissue (sphere tracing on the surface's signed distance), or
    ValueError if it misses within :data:`RAY_REACH_M`."""
    o, d = np.asarray(origin_m, dtype=float), np.asarray(direction, dtype=float)
    if o.shape != (3,) or d.shape != (3,) or not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
        raise ValueError("a ray needs a finite origin (3) and direction (3)")
    norm = float(np.linalg.norm(d))
    if norm < 1e-9:
        raise ValueError("a ray needs a non-zero direction")
    d = d / norm
    s = 0.0
    for _ in range(RAY_STEPS):
        gap = tissue_mod.gap_m(w.surface, o + s * d)
        if not math.isfinite(gap) or s > RAY_REACH_M:
            break
        if gap < RAY_TOLERANCE_M:
            return [float(x) for x in o + s * d]
        s += max(gap, RAY_TOLERANCE_M)
    raise ValueError("the ray misses the tissue")


def _outward(w, point: np.ndarray, step_m: float = 1e-5) -> list[float]:
    """The tissue's outward unit normal at ``point``: the signed distance's gradient (central differences)."""
    grad = np.array([
        tissue_mod.gap_m(w.surface, point + step_m * e) - tissue_mod.gap_m(w.surface, point - step_m * e)
        for e in np.eye(3)
    ])  # fmt: skip
    norm = float(np.linalg.norm(grad))
    return [float(x) for x in (grad / norm if norm > 0.0 and math.isfinite(norm) else (0.0, 0.0, -1.0))]


def _look_at(w, old, new):
    """The joint target a new look-at asks for (the mode, the point or the lens changed), None if none, or
    ConfigError naming ``camera.look_at_m`` when the point is out of reach (nothing changes then)."""
    c = new.camera
    if c.mode != "look_at" or c.look_at_m is None:
        return None
    o = old.camera
    if (o.mode, o.look_at_m, o.lens_angle_deg) == (c.mode, c.look_at_m, c.lens_angle_deg):
        return None
    if _estopped(w):
        raise ValueError("the e-stop is latched: the camera target is refused until a reset")
    try:
        return camera_control.look_at_target(camera_arm.holder(c), w.camera.scope_joints(), c.look_at_m)
    except ValueError as exc:
        raise ConfigError("camera.look_at_m", str(exc)) from None


def _reset(w, home: bool) -> dict:
    if w.fault_info is not None:
        return _reset_fault(w)
    faults = monitor_mod.measured_faults(w.monitor_limits, w.measured_now())
    if w.mode == "estop" and faults:
        raise ValueError(f"reset refused while {', '.join(sorted(faults))} persists")
    config = w.config
    if home:
        w.home()
        w.config = config
    else:
        w.reset_requested = True
        w.holding = False
        # While the joints were held the Cartesian setpoint kept moving under the brake: resume from where
        # the tool is, with the master anchored there, so nothing jumps.
        w.reseat()
    if _devices_held(w):  # a linked device held by a stall or a pause stays held until Enable
        w.holding = True
        w.log(Event(w.t_s, "estop_reset", "reset: a linked device is held, Enable to resume", {"home": home},
                     "info"))  # fmt: skip
        return {"mode": "holding"}
    w.log(Event(w.t_s, "estop_reset", "reset", {"home": home}, "info"))
    return {"mode": "following"}


def _devices_held(w) -> bool:
    return any(getattr(dev, "held", False) for dev in (w.master, w.slave))


def _check_bound(w, config) -> None:
    """The force bound this world can enforce with ``config``, or ConfigError (this world's slave may be
    weaker than the range's limit): a bound the tick would refuse is refused here, where nothing changed."""
    try:
        params = w.build_safety_params(config)
        params.check_dt(w.params.dt_s)
    except ValueError as exc:
        field = "safety.f_max_n" if "f_max_n" in str(exc) else "safety.f_min_n"
        raise ConfigError(field, str(exc)) from None


def _reset_fault(w) -> dict:
    """Out of a tick fault: the whole world goes home (its state when the tick raised is not to be
    trusted), with the config in force. If the home state itself cannot be built the fault stays."""
    config = w.config
    error = w.fault_info
    try:
        w.home()
    except Exception as exc:
        w.fault_info = error
        w.mode = "estop"
        raise ValueError(f"reset refused: the world cannot be rebuilt ({type(exc).__name__}: {exc})") from exc
    w.config = config
    w.fault_info = None
    w.estop_requested = False  # an e-stop pressed while held: this reset is what clears it
    w.log(Event(w.t_s, "estop_reset", "reset after a fault: the robot is home", {"home": True}, "info"))
    return {"mode": w.mode}


def _pause_or_resume(w, running: bool) -> None:
    """A pause freezes the mapping (as a clutch does), so a target moved meanwhile moves the handle first
    and the slave follows only from where it stood (:meth:`World._resync`). A pause sends linked devices
    nothing, so past the watchdog they hold themselves with a latched fault: resuming then is a stall like
    any other (event, hold, the devices kept holding until Enable), never a silent re-enable."""
    if not running:
        w.paused_at_s = time.monotonic()
        if not (w.clutched or w.holding):
            w.freeze()  # a target moved while paused moves the handle first, not the slave
            w.resync_until_s = math.inf
        return
    since, w.paused_at_s = w.paused_at_s, None
    if since is None:
        return
    gap_s = time.monotonic() - since
    if gap_s > WATCHDOG_S and any(hasattr(dev, "hold") for dev in (w.master, w.slave)):
        w.stalled(gap_s, "was paused")


def _patch(w, patch) -> dict:
    old = w.config
    new = apply_patch(old, patch)  # raises ConfigError: nothing changes
    if new.safety != old.safety:
        _check_bound(w, new)
    if new.mode != old.mode:
        plan_commands.check_mode_change(w, old, new)
    return _apply(w, patch, new, _look_at(w, old, new))


def apply_config(w, patch, new) -> dict:
    """Put a validated config in force (one whose change asks no camera target)."""
    return _apply(w, patch, new, None)


def _apply(w, patch, new, look_at) -> dict:
    """Put a validated config in force (``look_at``: the joint target its look-at asks for, or None)."""
    old = w.config
    w.config = new
    w.changes.append({"time_s": w.t_s, "patch": patch, "config": new.to_json()})
    if new.running != old.running:
        _pause_or_resume(w, new.running)
    if new.mode != old.mode:
        plan_commands.change_mode(w, old.mode, new.mode)
    if (new.controller, new.tdpa) != (old.controller, old.tdpa) or new.gains != old.gains:
        w.switch_controller()
    dt = w.params.dt_s
    if (new.delay_ms.forward, new.delay_ms.backward) != (old.delay_ms.forward, old.delay_ms.backward):
        chan.set_delay(w.ch_fwd, chan.delay_samples_from_ms(new.delay_ms.forward, dt))
        chan.set_delay(w.ch_bwd, chan.delay_samples_from_ms(new.delay_ms.backward, dt))
        if w.palpation is not None:
            w.palpation.set_delay(chan.delay_samples_from_ms(new.delay_ms.backward, dt))
        grow_s = max(new.delay_ms.forward - old.delay_ms.forward, 0) * 1e-3
        w.grace_until_s = max(w.grace_until_s, w.t_s + grow_s + 2 * dt)
    if (new.jitter_ms, new.loss) != (old.jitter_ms, old.loss):
        w.apply_channel_noise()
    _camera_changes(w, old.camera, new.camera, look_at)
    if new.scale != old.scale or new.camera.mapping_frame != old.camera.mapping_frame:
        w.rescale()
    if new.safety != old.safety and new.safety.enabled and not old.safety.enabled:
        w.safety_state, w.leaving = SafetyState.initial(()), False
    k = new.tissue.stiffness_n_per_m
    if k != old.tissue.stiffness_n_per_m and not bound_covers(w, k):
        lo, hi = w.params.safety_k_min_n_per_m, w.params.safety_k_max_n_per_m
        msg = (f"tissue stiffness {k:g} N/m is outside the force bound's robust range [{lo:g}, {hi:g}] N/m: "
               "the bound is not guaranteed")  # fmt: skip
        values = {"stiffness_n_per_m": k, "k_range_n_per_m": [lo, hi]}
        w.log(Event(w.t_s, "bound_not_guaranteed", msg, values))
    return new.to_json()


def _camera_changes(w, old: CameraConfig, new: CameraConfig, look_at) -> None:
    """A new camera mode: the pedal is let go outside the clutch mode, follow starts afresh, a look-at
    target is set; the lens angle re-registers a scope-frame mapping at the arm's next update."""
    if new.mode != "clutch" and w.camera_pedal:
        w.release_camera_pedal()
    if new.mode != old.mode:
        w.follow_recentring = False
        w.tip_video.clear()
    if look_at is not None:
        w.camera.set_target(camera_arm.clear_of_tissue(look_at, w.surface))


def fault(w, exc: Exception, latch: bool = True) -> None:
    text = f"{type(exc).__name__}: {exc}"[:300]
    if not latch:  # a fire-and-forget command the world refused
        w.log(Event(w.t_s, "non_finite_command", text, {}, "error"))
        return
    w.estop_requested = True
    if w.fault_info is not None:
        return  # already holding: one event per fault, not one per tick
    w.fault_info = {"time_s": float(w.t_s), "error": text}
    w.log(Event(w.t_s, "fault", f"the loop faulted and holds the robot until a reset: {text}"[:300],
                 {}, "critical"))  # fmt: skip
    w.mode = "estop"
    w.holding = True
    try:
        w.freeze()
    except Exception:  # the mapping itself may be what broke; the hold does not depend on it
        pass
