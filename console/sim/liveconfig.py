"""The live configuration of the loop: what the GUI, the REST API and scripts may change while it runs.

The loop process owns the one current :class:`LiveConfig`; everything else sends it a patch (a partial JSON
object, the same shape as :meth:`LiveConfig.to_json`) and the loop applies it with :func:`apply_patch`.
A patch is validated as a whole before anything changes: on any error :class:`ConfigError` names the field
and the allowed range, and the old config stays in force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from console.config import SLAVE_FORCE_LIMIT_N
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
}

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


@dataclass(frozen=True)
class SafetyConfig:
    enabled: bool = True
    f_min_n: float = 0.5
    f_max_n: float = 5.0


@dataclass(frozen=True)
class TissueConfig:
    stiffness_n_per_m: float = 500.0


@dataclass(frozen=True)
class LiveConfig:
    controller: str = DEFAULT_CONTROLLER
    gains: dict[str, float] = field(default_factory=dict)
    tdpa: bool = False
    delay_forward_ms: int = 0
    delay_backward_ms: int = 0
    delay_linked: bool = True
    jitter_ms: float = 0.0
    loss: float = 0.0
    scale: float = 1.0 / 3.0
    safety: SafetyConfig = SafetyConfig()
    tissue: TissueConfig = TissueConfig()
    running: bool = True
    recording: bool = True

    def to_json(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "gains": dict(self.gains),
            "tdpa": self.tdpa,
            "delay_ms": {"forward": self.delay_forward_ms, "backward": self.delay_backward_ms},
            "delay_linked": self.delay_linked,
            "jitter_ms": self.jitter_ms,
            "loss": self.loss,
            "scale": self.scale,
            "safety": {
                "enabled": self.safety.enabled,
                "f_min_n": self.safety.f_min_n,
                "f_max_n": self.safety.f_max_n,
            },
            "tissue": {"stiffness_n_per_m": self.tissue.stiffness_n_per_m},
            "running": self.running,
            "recording": self.recording,
        }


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


TOP_FIELDS = {
    "controller",
    "gains",
    "tdpa",
    "delay_ms",
    "delay_linked",
    "jitter_ms",
    "loss",
    "scale",
    "safety",
    "tissue",
    "running",
    "recording",
}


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
    if "controller" in patch:
        name = patch["controller"]
        valid = sorted(controller_specs())
        if not isinstance(name, str) or name not in valid:
            raise ConfigError("controller", f"unknown controller {name!r}; valid: {', '.join(valid)}")
        if name != config.controller:
            new = replace(new, controller=name, gains=default_gains(name))
    if "gains" in patch:
        gains = validate_gains(new.controller, _object("gains", patch["gains"], set(patch["gains"] or {})))
        new = replace(new, gains={**new.gains, **gains})
    if "tdpa" in patch:
        new = replace(new, tdpa=_bool("tdpa", patch["tdpa"]))
    if "delay_linked" in patch:
        new = replace(new, delay_linked=_bool("delay_linked", patch["delay_linked"]))
    if "delay_ms" in patch:
        d = _object("delay_ms", patch["delay_ms"], {"forward", "backward"})
        fwd = new.delay_forward_ms
        bwd = new.delay_backward_ms
        if "forward" in d:
            fwd = round(_number("delay_ms.forward", d["forward"], "delay_ms"))
        if "backward" in d:
            bwd = round(_number("delay_ms.backward", d["backward"], "delay_ms"))
        if new.delay_linked and len(d) == 1:
            fwd = bwd = fwd if "forward" in d else bwd
        new = replace(new, delay_forward_ms=int(fwd), delay_backward_ms=int(bwd))
    for key in ("jitter_ms", "loss", "scale"):
        if key in patch:
            new = replace(new, **{key: _number(key, patch[key], key)})
    if "safety" in patch:
        s = _object("safety", patch["safety"], {"enabled", "f_min_n", "f_max_n"})
        safety = new.safety
        if "enabled" in s:
            safety = replace(safety, enabled=_bool("safety.enabled", s["enabled"]))
        for key in ("f_min_n", "f_max_n"):
            if key in s:
                x = _number(f"safety.{key}", s[key])
                over = force_over_limit(x)
                if over:
                    raise ConfigError(f"safety.{key}", over)
                safety = replace(safety, **{key: _number(f"safety.{key}", x, key)})
        if safety.f_min_n >= safety.f_max_n:
            raise ConfigError("safety.f_min_n", f"must be below f_max_n ({safety.f_max_n:g} N)")
        new = replace(new, safety=safety)
    if "tissue" in patch:
        t = _object("tissue", patch["tissue"], {"stiffness_n_per_m"})
        if "stiffness_n_per_m" in t:
            k = _number("tissue.stiffness_n_per_m", t["stiffness_n_per_m"], "stiffness_n_per_m")
            new = replace(new, tissue=TissueConfig(stiffness_n_per_m=k))
    for key in ("running", "recording"):
        if key in patch:
            new = replace(new, **{key: _bool(key, patch[key])})
    return new
