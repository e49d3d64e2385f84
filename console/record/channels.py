"""The channels of a console recording: topics, JSON schemas, and the encoders that make their messages.

Every channel is JSON-encoded with a JSON Schema (MCAP's ``json`` message encoding, ``jsonschema`` schema
encoding), so Foxglove and the ``mcap`` CLI read a recording without any console code. The layout is
documented for users in ``console/record/CHANNELS.md``; this module is its single source of truth.

Non-finite floats (which JSON cannot carry) are written as ``null`` and read back as NaN.
"""

from __future__ import annotations

import json
import math
from types import ModuleType
from typing import Any

import numpy as np

from console.sim.samples import GROUPS

#: MCAP profile string: a console recording (not ROS).
PROFILE = "console"
#: Metadata record with the session's facts (version, start time, loop step, row layout).
SESSION_METADATA = "console.session"

SAMPLES = "/loop/samples"
CONFIG = "/config"
EVENTS = "/events"
LINK = "/link"
MASTER_POSE = "/master/measured_cp"
SLAVE_POSE = "/slave/measured_cp"
#: Palpation scenes only: the taxel frames the master received (schema in console.record.tactile).
TACTILE = "/tactile"

#: Frames of the pose channels (the console's frame names; Foxglove shows them as frame ids).
MASTER_FRAME = "master_base"
SLAVE_FRAME = "fulcrum"

_NUMBER = {"type": ["number", "null"]}
_INDEX = {"type": "integer", "minimum": 0, "description": "index of the first sample (row) this applies to"}
_TIME = {"type": "number", "description": "loop time (s)"}


def samples_schema(groups: tuple[tuple[str, int], ...] = GROUPS) -> dict:
    """Schema of ``/loop/samples``: one message per drained chunk, one array per column group."""
    props: dict[str, Any] = {
        "first_index": {"type": "integer", "minimum": 0, "description": "index of the chunk's first row"},
        "n": {"type": "integer", "minimum": 1, "description": "rows in this chunk"},
    }
    for name, width in groups:
        if width == 1:
            props[name] = {"type": "array", "items": _NUMBER}
        else:
            vec = {"type": "array", "items": _NUMBER, "minItems": width, "maxItems": width}
            props[name] = {"type": "array", "items": vec}
    return {
        "title": "console.LoopSamples",
        "description": "Rows of the 1 kHz loop record (console.sim.samples), column-major by group: "
        "scalars are arrays of n numbers, vectors arrays of n arrays. Units are in the group names.",
        "type": "object",
        "properties": props,
        "required": ["first_index", "n", *(name for name, _ in groups)],
    }


CONFIG_SCHEMA = {
    "title": "console.Config",
    "description": "The live configuration (controller, gains, delays, safety, tissue, recording): the "
    "session's first message, then one per accepted change.",
    "type": "object",
    "properties": {
        "sample_index": _INDEX,
        "time_s": _TIME,
        "patch": {"type": ["object", "null"], "description": "the accepted patch (null: the initial config)"},
        "config": {
            "type": "object",
            "properties": {
                "controller": {"type": "string"},
                "gains": {"type": "object", "additionalProperties": {"type": "number"}},
                "tdpa": {"type": "boolean"},
                "delay_ms": {
                    "type": "object",
                    "properties": {"forward": {"type": "number"}, "backward": {"type": "number"}},
                    "required": ["forward", "backward"],
                },
                "scale": {"type": "number"},
                "safety": {"type": "object"},
                "tissue": {"type": "object"},
                "running": {"type": "boolean"},
                "recording": {"type": "boolean"},
            },
            "required": ["controller", "gains", "delay_ms"],
        },
    },
    "required": ["sample_index", "time_s", "patch", "config"],
}

EVENT_SCHEMA = {
    "title": "console.Event",
    "description": "A safety or supervisor event (force bound, limits, watchdog, e-stop).",
    "type": "object",
    "properties": {
        "sample_index": _INDEX,
        "time_s": _TIME,
        "kind": {"type": "string"},
        "message": {"type": "string"},
        "values": {"type": "object"},
        "severity": {"type": "string", "enum": ["info", "warning", "error", "critical"]},
    },
    "required": ["sample_index", "time_s", "kind", "message", "values", "severity"],
}

LINK_SCHEMA = {
    "title": "console.Link",
    "description": "Link health and loop timing, once a second and whenever the link status changes.",
    "type": "object",
    "properties": {
        "sample_index": _INDEX,
        "time_s": _TIME,
        "status": {"type": "string", "description": "ok or lost"},
        "kind": {"type": "string", "description": "sim, udp, itp"},
        "master": {"type": "object", "description": "the master device link's own report (linked devices)"},
        "slave": {"type": "object", "description": "the slave device link's own report (linked devices)"},
        "loop": {
            "type": "object",
            "properties": {
                "rate_hz": _NUMBER,
                "step_p99_ms": _NUMBER,
                "compute_p99_ms": _NUMBER,
                "overruns": {"type": "integer"},
                "ticks": {"type": "integer"},
            },
        },
    },
    "required": ["sample_index", "time_s", "status", "kind", "loop"],
}

_XYZ = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}, "required": list("xyz")}
_XYZW = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}, "required": list("xyzw")}

#: Foxglove's well-known schema (by name), so its 3D and plot panels understand the pose channels.
POSE_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose in a named frame (Foxglove schema), at the chunk rate (100 Hz).",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0},
            },
            "required": ["sec", "nsec"],
        },
        "frame_id": {"type": "string"},
        "pose": {
            "type": "object",
            "properties": {"position": _XYZ, "orientation": _XYZW},
            "required": ["position", "orientation"],
        },
    },
    "required": ["timestamp", "frame_id", "pose"],
}


def schemas(groups: tuple[tuple[str, int], ...] = GROUPS) -> dict[str, dict]:
    """Topic -> JSON schema, for every channel a recording has."""
    return {
        SAMPLES: samples_schema(groups),
        CONFIG: CONFIG_SCHEMA,
        EVENTS: EVENT_SCHEMA,
        LINK: LINK_SCHEMA,
        MASTER_POSE: POSE_SCHEMA,
        SLAVE_POSE: POSE_SCHEMA,
    }


def groups_text(groups: tuple[tuple[str, int], ...] = GROUPS) -> str:
    """The row layout as channel metadata: ``name:width,...`` in column order."""
    return ",".join(f"{name}:{width}" for name, width in groups)


def parse_groups(text: str) -> tuple[tuple[str, int], ...]:
    out = []
    for item in text.split(","):
        name, _, width = item.partition(":")
        if not name or not width.isdigit() or int(width) < 1:
            raise ValueError(f"bad column group {item!r} in the row layout")
        out.append((name, int(width)))
    return tuple(out)


# encoders ------------------------------------------------------------------------------------------------
_orjson: ModuleType | None
try:  # The same numbers ~15x faster (numpy arrays straight to shortest round-trip decimals; exponents are
    # spelled differently): the recorder's main cost is formatting 66 000 floats a second.
    import orjson as _orjson
except ImportError:  # pragma: no cover - the standard library's encoder writes the same values
    _orjson = None


def _dumps(obj: Any) -> bytes:
    # allow_nan=False: a stray NaN must fail here, not produce a file other readers reject. An object JSON
    # cannot carry (in an event's values, say) is written as its repr rather than lose the message.
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=repr).encode()


def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (JSON has no NaN or infinity)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    if isinstance(obj, np.generic | np.ndarray):
        return finite(obj.tolist())
    return obj


def encode_samples(rows: np.ndarray, first_index: int, groups: tuple[tuple[str, int], ...] = GROUPS) -> bytes:
    """One ``/loop/samples`` message from ``rows`` ``(n, width)`` laid out as ``groups``."""
    assert rows.ndim == 2 and rows.shape[0] > 0, f"rows: shape should be (n, width), got {rows.shape}"
    if _orjson is not None:
        return _encode_samples_orjson(rows, first_index, groups)
    block: np.ndarray = rows
    if not np.isfinite(rows).all():
        # An object array: tolist() gives None there (None spelled as the 0-d array np.where makes of it).
        block = np.where(np.isfinite(rows), rows, np.array(None, dtype=object))
    msg: dict[str, Any] = {"first_index": int(first_index), "n": int(rows.shape[0])}
    o = 0
    for name, width in groups:
        msg[name] = block[:, o].tolist() if width == 1 else block[:, o : o + width].tolist()
        o += width
    return _dumps(msg)


def _encode_samples_orjson(rows: np.ndarray, first_index: int, groups) -> bytes:
    # orjson writes NaN and infinities as null, as the json path does explicitly.
    assert _orjson is not None, "called only when orjson imported"
    msg: dict[str, Any] = {"first_index": int(first_index), "n": int(rows.shape[0])}
    rows = np.asarray(rows, dtype=np.float64)
    o = 0
    for name, width in groups:
        msg[name] = np.ascontiguousarray(rows[:, o] if width == 1 else rows[:, o : o + width])
        o += width
    return _orjson.dumps(msg, option=_orjson.OPT_SERIALIZE_NUMPY)


def encode_arrays(msg: dict[str, Any]) -> bytes:
    """A message whose values are numbers or float arrays (non-finite written as null), via orjson when
    it is there."""
    if _orjson is not None:
        msg = {k: np.ascontiguousarray(v, dtype=np.float64) if isinstance(v, np.ndarray) else v
               for k, v in msg.items()}  # fmt: skip
        return _orjson.dumps(msg, option=_orjson.OPT_SERIALIZE_NUMPY)
    return _dumps(finite(msg))


def encode_config(sample_index: int, time_s: float, patch: dict | None, config: dict) -> bytes:
    return _dumps(finite({"sample_index": sample_index, "time_s": time_s, "patch": patch, "config": config}))


def encode_event(sample_index: int, event: dict) -> bytes:
    e = {
        "sample_index": sample_index,
        "time_s": float(event.get("time_s", 0.0)),
        "kind": str(event.get("kind", "")),
        "message": str(event.get("message", "")),
        "values": dict(event.get("values") or {}),
        "severity": str(event.get("severity", "warning")),
    }
    return _dumps(finite(e))


def encode_link(sample_index: int, time_s: float, link: dict, loop: dict) -> bytes:
    msg = {
        "sample_index": sample_index,
        "time_s": time_s,
        "status": str(link.get("status", "ok")),
        "kind": str(link.get("kind", "sim")),
        **{role: dict(link[role]) for role in ("master", "slave") if isinstance(link.get(role), dict)},
        "loop": {
            k: loop[k] for k in ("rate_hz", "step_p99_ms", "compute_p99_ms", "overruns", "ticks") if k in loop
        },
    }
    return _dumps(finite(msg))


def encode_pose(log_time_ns: int, frame_id: str, position_m, wxyz) -> bytes:
    w, x, y, z = (float(v) for v in wxyz)
    px, py, pz = (float(v) for v in position_m)
    msg = {
        "timestamp": {"sec": log_time_ns // 1_000_000_000, "nsec": log_time_ns % 1_000_000_000},
        "frame_id": frame_id,
        "pose": {"position": {"x": px, "y": py, "z": pz}, "orientation": {"x": x, "y": y, "z": z, "w": w}},
    }
    return _dumps(finite(msg))
