"""The live configuration of the loop: what the GUI, the REST API and scripts may change while it runs.

The loop process owns the one current :class:`LiveConfig`; everything else sends it a patch (a partial JSON
object, the same shape as :meth:`LiveConfig.to_json`) and the loop applies it with :func:`apply_patch`.
A patch is validated as a whole before anything changes: on any error :class:`ConfigError` names the field
and the allowed range, and the old config stays in force.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from console.config import SLAVE_FORCE_LIMIT_N
from console.kinematics.scope import FOV_RANGE_DEG, LENS_ANGLES_DEG
from console.teleop.channel import MAX_DELAY_MS, MAX_JITTER_MS

#: Ranges of the scalar fields: (min, max, unit). Delays: 0 to MAX_DELAY_MS per direction. The force bound
#: goes up to the slave's force limit; ``f_min_n = 0`` switches the bound's contact keeping off.
RANGES: dict[str, tuple[float, float, str]] = {
    "delay_ms": (0.0, float(MAX_DELAY_MS), "ms"),
    "jitter_ms": (0.0, float(MAX_JITTER_MS), "ms"),
    "loss": (0.0, 0.5, "fraction of packets"),
    "scale": (0.01, 10.0, "slave motion per master motion"),
    "f_min_n": (0.0, SLAVE_FORCE_LIMIT_N, "N"),
    "f_max_n": (0.1, SLAVE_FORCE_LIMIT_N, "N"),
    "stiffness_n_per_m": (10.0, 1e5, "N/m"),
    "fov_deg": (*FOV_RANGE_DEG, "degrees (diagonal)"),
    "video_latency_ms": (0.0, 500.0, "ms"),
    "follow_dead_zone_deg": (1.0, 30.0, "degrees off the optical axis"),
}
#: Camera modes: fixed (the arm holds its joint target), clutch (the master drives the scope while the
#: camera pedal is held), follow (the scope keeps the instrument tip in view), look_at (the scope turns to
#: ``look_at_m``).
CAMERA_MODES = ("fixed", "clutch", "follow", "look_at")
#: How the operator drives the slave: direct teleoperation, shared (direct, with move-and-wait assistance:
#: the snapshot says when the slave confirmed the last command), supervisory (the slave runs plans locally).
CONTROL_MODES = ("direct", "shared", "supervisory")
#: Frames the master's motion is mapped in: the lab's fixed registration, or the scope's view.
MAPPING_FRAMES = ("lab", "scope")

DEFAULT_CONTROLLER = "kff_rsc"


def force_over_limit(force_n: float) -> str | None:
    """Why a force bound of ``force_n`` cannot be enforced (the slave's actuators cannot hold it), or None."""
    if force_n > SLAVE_FORCE_LIMIT_N:
        return f"{force_n:g} N exceeds the slave's force limit (tau_max_n = {SLAVE_FORCE_LIMIT_N:g} N)"
    return None


class ConfigError(ValueError):
    """A rejected patch: ``field`` is the dotted path of the offending field."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class _Frozen(BaseModel):
    """The live config's models: frozen (a change is a new config, :func:`apply_patch`); extra fields are
    kept, as the snapshot's models keep them (a newer loop may add some)."""

    model_config = ConfigDict(frozen=True, extra="allow")


class Delay(_Frozen):
    forward: int = Field(0, description="Master-to-slave delay (ms).")
    backward: int = Field(0, description="Slave-to-master delay (ms).")


class SafetyConfig(_Frozen):
    enabled: bool = Field(True, description="Force-bounding safety layer on or off.")
    f_min_n: float = Field(0.5, description="Least contact force the layer keeps once in contact (0: none).")
    f_max_n: float = Field(5.0, description="Force bound the layer enforces (N).")


class TissueConfig(_Frozen):
    stiffness_n_per_m: float = Field(500.0, description="Tissue stiffness (N/m).")


class CameraConfig(_Frozen):
    """The laparoscope on the camera arm: how it is driven and what it sees."""

    mode: str = Field(
        "fixed",
        description="Camera mode: fixed (the arm holds its joint target), clutch (the master moves the scope "
        "while the camera pedal is held), follow (the scope keeps the instrument tip in view), look_at (the "
        "scope turns to look_at_m).",
    )
    lens_angle_deg: float = Field(0.0, description="Scope angulation: 0, 30 or 45 degrees.")
    fov_deg: float = Field(68.0, description="Diagonal field of view (degrees; report 7: 68).")
    video_latency_ms: float = Field(
        0.0, description="Camera-to-display latency added to the backward delay for the operator's view (ms)."
    )
    look_at_m: tuple[float, float, float] | None = Field(
        None, description="The point (fulcrum frame, m) the look_at mode turns the optical axis onto."
    )
    mapping_frame: str = Field(
        "lab",
        description="Frame the master's motion is mapped in: lab (the fixed registration) or scope (the "
        "scope's view: the hand to the right moves the tool to the right on the screen).",
    )
    follow_dead_zone_deg: float = Field(
        12.0, description="Follow mode re-centres once the tip is this far off the optical axis (degrees)."
    )


class LiveConfig(_Frozen):
    """The full live config, as the loop holds it; its JSON (:meth:`to_json`) is what the snapshot carries,
    ``GET /api/config`` returns and a patch has the shape of. Declared once: the REST API's response model is
    this model (:mod:`console.sim.snapshot`), its patch model names these fields (``console.api.schemas``)."""

    controller: str = Field(DEFAULT_CONTROLLER, description="Controller name, one of GET /api/controllers.")
    mode: str = Field(
        "direct",
        description="direct (teleoperation), shared (direct, the snapshot's assist says when the slave "
        "confirmed the last command) or supervisory (the slave runs plans, POST /api/plans).",
    )
    predictive_display: bool = Field(
        False, description="Show the predicted slave (a phantom) to the operator."
    )
    gains: dict[str, float] = Field(default_factory=dict, description="Gains of the controller.")
    tdpa: bool = Field(False, description="Time-domain passivity controller on the channel.")
    delay_ms: Delay = Field(default_factory=Delay)
    delay_linked: bool = Field(True, description="One delay for both directions.")
    jitter_ms: float = Field(0.0, description="Delay jitter (ms).")
    loss: float = Field(0.0, description="Packet loss (fraction).")
    scale: float = Field(1.0 / 3.0, description="Motion scale (slave motion per master motion).")
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    tissue: TissueConfig = Field(default_factory=TissueConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    operators_may_tune: bool = Field(
        False, description="Operators (not only instructors) may change the controller and its gains."
    )
    running: bool = Field(True, description="Pause (false) or run the simulation.")
    recording: bool = Field(True, description="Record 1 kHz samples.")

    def to_json(self) -> dict[str, Any]:
        return self.model_dump()


#: The live config's top-level fields: a patch may name these only.
TOP_FIELDS = frozenset(LiveConfig.model_fields)


def _fields(model: type[BaseModel]) -> set[str]:
    return set(model.model_fields)


def controller_specs() -> dict[str, Any]:
    """The registry of teleoperation controllers (name -> controller with ``gains_schema``)."""
    from console.teleop.controllers import CONTROLLERS

    return CONTROLLERS


def default_gains(controller: str) -> dict[str, float]:
    return {g.name: float(g.default) for g in controller_specs()[controller].gains_schema}


def default_config() -> LiveConfig:
    return LiveConfig(gains=default_gains(DEFAULT_CONTROLLER))


def _number(path: str, value: Any, key: str | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(path, f"must be a number, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(path, "must be finite")
    if key is not None:
        lo, hi, unit = RANGES[key]
        if not lo <= x <= hi:
            raise ConfigError(path, f"{x:g} is outside [{lo:g}, {hi:g}] {unit}")
    return x


def _bool(path: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(path, f"must be true or false, got {value!r}")
    return value


def _object(path: str, value: Any, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(path, f"must be an object, got {type(value).__name__}")
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise ConfigError(
            f"{path}.{unknown[0]}" if path else unknown[0],
            f"unknown field; allowed: {', '.join(sorted(allowed))}",
        )
    return value


def validate_gains(controller: str, gains: dict[str, Any]) -> dict[str, float]:
    """Check every gain against the controller's schema; returns them as floats."""
    schema = {g.name: g for g in controller_specs()[controller].gains_schema}
    out: dict[str, float] = {}
    for name, value in gains.items():
        path = f"gains.{name}"
        if name not in schema:
            raise ConfigError(path, f"unknown gain for {controller}; allowed: {', '.join(sorted(schema))}")
        x = _number(path, value)
        spec = schema[name]
        if not spec.min <= x <= spec.max:
            raise ConfigError(path, f"{x:g} is outside [{spec.min:g}, {spec.max:g}] {spec.unit}")
        out[name] = x
    return out


def apply_patch(config: LiveConfig, patch: Any) -> LiveConfig:
    """Return ``config`` with ``patch`` applied, or raise :class:`ConfigError` and change nothing.

    A new ``controller`` starts from its default gains, overridden by any ``gains`` in the same patch.
    With ``delay_linked`` true (the default), setting one direction's delay sets both.
    """
    patch = _object("", patch, TOP_FIELDS)
    new = config
    if "mode" in patch:
        error = control_mode_error(patch["mode"])
        if error:
            raise ConfigError("mode", error)
        new = new.model_copy(update={"mode": patch["mode"]})
    if "predictive_display" in patch:
        new = new.model_copy(
            update={"predictive_display": _bool("predictive_display", patch["predictive_display"])}
        )
    if "controller" in patch:
        name = patch["controller"]
        valid = sorted(controller_specs())
        if not isinstance(name, str) or name not in valid:
            raise ConfigError("controller", f"unknown controller {name!r}; valid: {', '.join(valid)}")
        if name != config.controller:
            new = new.model_copy(update={"controller": name, "gains": default_gains(name)})
    if "gains" in patch:
        gains = validate_gains(new.controller, _object("gains", patch["gains"], set(patch["gains"] or {})))
        new = new.model_copy(update={"gains": {**new.gains, **gains}})
    if "tdpa" in patch:
        new = new.model_copy(update={"tdpa": _bool("tdpa", patch["tdpa"])})
    if "delay_linked" in patch:
        new = new.model_copy(update={"delay_linked": _bool("delay_linked", patch["delay_linked"])})
    if "delay_ms" in patch:
        d = _object("delay_ms", patch["delay_ms"], _fields(Delay))
        fwd, bwd = new.delay_ms.forward, new.delay_ms.backward
        if "forward" in d:
            fwd = round(_number("delay_ms.forward", d["forward"], "delay_ms"))
        if "backward" in d:
            bwd = round(_number("delay_ms.backward", d["backward"], "delay_ms"))
        if new.delay_linked and len(d) == 1:
            fwd = bwd = fwd if "forward" in d else bwd
        new = new.model_copy(update={"delay_ms": Delay(forward=int(fwd), backward=int(bwd))})
    for key in ("jitter_ms", "loss", "scale"):
        if key in patch:
            new = new.model_copy(update={key: _number(key, patch[key], key)})
    if "safety" in patch:
        s = _object("safety", patch["safety"], _fields(SafetyConfig))
        safety = new.safety
        if "enabled" in s:
            safety = safety.model_copy(update={"enabled": _bool("safety.enabled", s["enabled"])})
        for key in ("f_min_n", "f_max_n"):
            if key in s:
                x = _number(f"safety.{key}", s[key])
                over = force_over_limit(x)
                if over:
                    raise ConfigError(f"safety.{key}", over)
                safety = safety.model_copy(update={key: _number(f"safety.{key}", x, key)})
        if safety.f_min_n >= safety.f_max_n:
            raise ConfigError("safety.f_min_n", f"must be below f_max_n ({safety.f_max_n:g} N)")
        new = new.model_copy(update={"safety": safety})
    if "tissue" in patch:
        t = _object("tissue", patch["tissue"], _fields(TissueConfig))
        if "stiffness_n_per_m" in t:
            k = _number("tissue.stiffness_n_per_m", t["stiffness_n_per_m"], "stiffness_n_per_m")
            new = new.model_copy(update={"tissue": TissueConfig(stiffness_n_per_m=k)})
    if "camera" in patch:
        new = new.model_copy(update={"camera": _camera(new.camera, patch["camera"])})
    for key in ("running", "recording", "operators_may_tune"):
        if key in patch:
            new = new.model_copy(update={key: _bool(key, patch[key])})
    return new


def control_mode_error(mode: Any) -> str | None:
    """Why ``mode`` is not a control mode, or None."""
    if mode in CONTROL_MODES:
        return None
    return f"unknown mode {mode!r}; the modes: {', '.join(CONTROL_MODES)}"


def camera_mode_error(mode: Any) -> str | None:
    """Why ``mode`` is not a camera mode, or None."""
    if mode in CAMERA_MODES:
        return None
    return f"unknown camera mode {mode!r}; the modes: {', '.join(CAMERA_MODES)}"


def mapping_frame_error(frame: Any) -> str | None:
    """Why ``frame`` is not a frame the master's motion can be mapped in, or None."""
    if frame in MAPPING_FRAMES:
        return None
    return f"unknown mapping frame {frame!r}; the frames: {', '.join(MAPPING_FRAMES)}"


def point_error(value: Any) -> str | None:
    """Why ``value`` is not a point (3 finite numbers, m), or None."""
    ok = isinstance(value, list | tuple) and len(value) == 3
    numbers = ok and all(not isinstance(x, bool) and isinstance(x, int | float) for x in value)
    ok = numbers and all(math.isfinite(x) for x in value)
    return None if ok else f"must be 3 finite numbers (m) or null, got {value!r}"


def lens_angle_error(value: Any) -> str | None:
    """Why ``value`` is not a lens angle scopes come in, or None."""
    allowed = ", ".join(f"{a:g}" for a in LENS_ANGLES_DEG)
    if isinstance(value, bool) or not isinstance(value, int | float) or float(value) not in LENS_ANGLES_DEG:
        return f"{value!r} is not a scope's lens angle; allowed: {allowed} degrees"
    return None


def _camera(camera: CameraConfig, value: Any) -> CameraConfig:
    c = _object("camera", value, _fields(CameraConfig))
    update: dict[str, Any] = {}
    if "mode" in c:
        error = camera_mode_error(c["mode"])
        if error:
            raise ConfigError("camera.mode", error)
        update["mode"] = c["mode"]
    if "lens_angle_deg" in c:
        error = lens_angle_error(c["lens_angle_deg"])
        if error:
            raise ConfigError("camera.lens_angle_deg", error)
        update["lens_angle_deg"] = float(c["lens_angle_deg"])
    if "mapping_frame" in c:
        error = mapping_frame_error(c["mapping_frame"])
        if error:
            raise ConfigError("camera.mapping_frame", error)
        update["mapping_frame"] = c["mapping_frame"]
    if "look_at_m" in c:
        point = c["look_at_m"]
        error = None if point is None else point_error(point)
        if error:
            raise ConfigError("camera.look_at_m", error)
        update["look_at_m"] = None if point is None else tuple(float(x) for x in point)
    for key in ("fov_deg", "video_latency_ms", "follow_dead_zone_deg"):
        if key in c:
            update[key] = _number(f"camera.{key}", c[key], key)
    new = camera.model_copy(update=update)
    if new.mode == "look_at" and new.look_at_m is None:
        raise ConfigError("camera.look_at_m", "the look_at mode needs a point to look at")
    return new
