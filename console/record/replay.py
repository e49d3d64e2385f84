"""Replay a recording as the loop's snapshots: what the scene, readouts and plots draw, as it was.

:meth:`ReplaySource.snapshot_at` turns the recorded row at a replay time into a dict of the shape of
:mod:`console.sim.snapshot` (and of the simulated world's extra fields), so the browser console renders a
recording exactly as it renders the live loop. Replay time runs from 0 to :attr:`ReplaySource.duration_s`
over the recorded rows (one per loop tick), so pauses of the recording and resets of the loop clock do not
break the timeline; each snapshot's ``time_s`` is still the loop time that was recorded.

The rows are read from the recording as they are shown (:meth:`Recording.window`): a snapshot decodes the
chunk it lies in (kept in the recording's cache while playback runs through it), and the overview
(:meth:`ReplaySource.series`) decodes only the rows it plots, so a long recording never sits in memory whole.

Fields the record does not hold are rebuilt: the slave's serial joints by inverse kinematics of the measured
tool pose, the safety state point from the world's default tissue surface at the commanded tip (a mesh set
during the session is not in the recording), the gripper opening from the gripper command.
"""

from __future__ import annotations

import math

import numpy as np

from console.record.reader import Recording
from console.sim.samples import MODE_CODES, offset

#: Events shown in a snapshot (as the live loop's snapshots do).
SNAPSHOT_EVENTS = 8
#: Gripper opening for a fully open master gripper (m): the simulated world's default.
GRIPPER_MAX_M = 0.008


def _pose(row: np.ndarray, p: str, q: str) -> dict:
    return {"position_m": row[offset(p)].tolist(), "wxyz": row[offset(q)].tolist()}


def _clean(values: list[float]) -> list[float]:
    return [v if math.isfinite(v) else 0.0 for v in values]


class ReplaySource:
    """Snapshots of a :class:`~console.record.reader.Recording` over replay time."""

    def __init__(self, recording: Recording, name: str | None = None):
        if recording.n == 0:
            raise ValueError("the recording holds no samples")
        self.recording = recording
        self.name = name or (recording.path.name if recording.path is not None else "recording")
        self.dt_s = recording.dt_s
        self.n = recording.n
        self._config_rows = np.array([c["sample_index"] for c in recording.configs], dtype=int)
        self._event_rows = np.array([e.get("sample_index", 0) for e in recording.events], dtype=int)
        self._link_rows = np.array([m.get("sample_index", 0) for m in recording.link], dtype=int)
        self._ik_cache: tuple[int, object] | None = None
        self._surface = None

    @property
    def duration_s(self) -> float:
        return self.n * self.dt_s

    def index_at(self, t_s: float) -> int:
        """The row shown at replay time ``t_s`` (clamped to the recording)."""
        if not math.isfinite(t_s):
            return 0
        return int(min(max(math.floor(t_s / self.dt_s + 1e-9), 0), self.n - 1))

    def time_of(self, index: int) -> float:
        return index * self.dt_s

    def snapshot_at(self, t_s: float) -> dict:
        return self.snapshot(self.index_at(t_s))

    def snapshot(self, i: int) -> dict:
        i = int(min(max(i, 0), self.n - 1))
        rec = self.recording
        rows = rec.window(max(i - 1, 0), i + 1)  # the row and the one before it (for the tip's velocity)
        row, prev = rows[-1], rows[0]
        c = max(int(np.searchsorted(self._config_rows, i, side="right")) - 1, 0)
        config = _complete(rec.configs[c]["config"])
        code = row[offset("mode_code")][0]
        mode = MODE_CODES[int(code)] if math.isfinite(code) and 0 <= code < len(MODE_CODES) else "following"
        if not config.get("running", True):
            mode = "paused"
        delay = config.get("delay_ms", {"forward": 0, "backward": 0})
        safety_cfg = config.get("safety", {})
        master_pose = _pose(row, "master_position_m", "master_wxyz")
        slave_pose = _pose(row, "slave_position_m", "slave_wxyz")
        setpoint = _pose(row, "slave_setpoint_position_m", "slave_setpoint_wxyz")
        gripper = float(row[offset("gripper_cmd")][0])
        joints = self._slave_joints(i, row, gripper * GRIPPER_MAX_M)
        return {
            "time_s": float(row[0]),
            "mode": mode,
            "fault": None,  # a recording keeps the fault as its event
            "controller": config.get("controller", ""),
            "delay_ms": {"forward": delay.get("forward", 0), "backward": delay.get("backward", 0)},
            "config": config,
            "master": {
                "joints_rad": _clean(row[offset("master_joints_rad")].tolist()),
                "pose": master_pose,
                "target": _pose(row, "target_position_m", "target_wxyz"),
                # The mapped orientation is not recorded: the commanded tool orientation stands in.
                "mapped": {"position_m": row[offset("mapped_position_m")].tolist(), "wxyz": setpoint["wxyz"]},
                "gripper": gripper,
            },
            "slave": {
                "serial": joints[0],
                "actuators": _clean(row[offset("actuators")].tolist()),
                "actuators_setpoint": _clean(row[offset("actuators_setpoint")].tolist()),
                "gripper_opening_m": joints[1],
                "pose": slave_pose,
                "setpoint": setpoint,
                "workspace_limit": None,
            },
            "forces": {
                "environment_n": row[offset("environment_force_n")].tolist(),
                "feedback_n": row[offset("feedback_force_n")].tolist(),
                "commanded_n": row[offset("commanded_force_n")].tolist(),
                "applied_n": row[offset("applied_force_n")].tolist(),
            },
            "safety": self._safety(i, (prev, row), config, safety_cfg),
            "passivity_energy_j": float(row[offset("passivity_energy_j")][0]),
            "link": self._link(i, mode),
            "loop": self._loop(i),
            "replay": {
                "source": self.name,
                "t_s": self.time_of(i),
                "duration_s": self.duration_s,
                "sample_index": i,
                "truncated": rec.truncated,
            },
        }

    # rebuilt fields ---------------------------------------------------------------------------------
    def _slave_joints(self, i: int, row: np.ndarray, opening_m: float) -> tuple[list[float], float]:
        from console.kinematics import slave

        T = np.eye(4)
        T[:3, 3] = row[offset("slave_position_m")]
        q = row[offset("slave_wxyz")]
        previous = None
        if self._ik_cache is not None and abs(self._ik_cache[0] - i) <= 50:
            previous = self._ik_cache[1]  # nearby frame: keep the same wrist branch
        try:
            from console.kinematics.se3 import quaternion_wxyz_to_matrix

            T[:3, :3] = quaternion_wxyz_to_matrix(q)
            lim = slave.default_slave_geometry().limits
            opening = min(max(opening_m, lim.gripper_opening_min_m), lim.gripper_opening_max_m)
            joints = slave.inverse_kinematics(T, gripper_opening_m=opening, previous=previous)
        except (ValueError, ArithmeticError):
            if self._ik_cache is None:
                return [0.0, 0.0, 0.0, 0.1, 0.0, 0.0], opening_m
            joints = self._ik_cache[1]
        self._ik_cache = (i, joints)
        return [float(v) for v in joints.serial], float(joints.gripper_opening_m)

    def _safety(self, i: int, rows: tuple[np.ndarray, np.ndarray], config: dict, safety_cfg: dict) -> dict:
        from console.plant import tissue

        prev_row, row = rows
        if self._surface is None:
            from console.sim.world import default_surface

            self._surface = default_surface()
        x = row[offset("slave_setpoint_position_m")]
        prev = prev_row[offset("slave_setpoint_position_m")]
        v = (x - prev) / self.dt_s if i > 0 else np.zeros(3)
        f_env = row[offset("environment_force_n")]
        k = float(config.get("tissue", {}).get("stiffness_n_per_m", 500.0))
        ok = bool(np.isfinite(x).all() and np.isfinite(v).all())
        c = tissue.contact(self._surface, tissue.TissueParams(stiffness_n_per_m=k), x, v) if ok else None
        inward = -c.normal if c is not None else np.full(3, np.nan)
        finite = bool(np.isfinite(inward).all()) and float(np.linalg.norm(inward)) > 0.5
        pen = float(c.penetration_m) if c is not None else math.inf
        lo = max(int(np.searchsorted(self._event_rows, i, side="right")) - SNAPSHOT_EVENTS, 0)
        hi = int(np.searchsorted(self._event_rows, i, side="right"))
        return {
            "enabled": bool(safety_cfg.get("enabled", True)),
            "f_min_n": float(safety_cfg.get("f_min_n", 0.5)),
            "f_max_n": float(safety_cfg.get("f_max_n", 5.0)),
            "active": bool(row[offset("safety_active")][0] > 0.5),
            "in_contact": bool(c is not None and c.in_contact),
            "normal_velocity_m_s": float(v @ inward) if finite else 0.0,
            "normal_force_n": float(max(-f_env @ inward, 0.0)) if finite else 0.0,
            "distance_m": -pen if math.isfinite(pen) else None,
            "normal": inward.tolist() if finite else None,
            "events": self.recording.events[lo:hi],
            "events_total": hi,
        }

    def _last_link(self, i: int) -> dict | None:
        j = int(np.searchsorted(self._link_rows, i, side="right")) - 1
        return self.recording.link[j] if j >= 0 else None

    def _link(self, i: int, mode: str) -> dict:
        m = self._last_link(i)
        link = {"status": "ok", "kind": "sim"} if m is None else {"status": m["status"], "kind": m["kind"]}
        for role in ("master", "slave"):
            if m is not None and role in m:
                link[role] = m[role]
        if mode == "link_lost":
            link["status"] = "lost"
        return link

    def _loop(self, i: int) -> dict:
        m = self._last_link(i)
        loop = {"rate_hz": 0.0, "step_p99_ms": 0.0, "compute_p99_ms": 0.0, "overruns": 0, "ticks": i + 1}
        if m is not None:
            loop.update({k: v for k, v in (m.get("loop") or {}).items() if v is not None})
        return loop

    # whole-recording views --------------------------------------------------------------------------
    def series(self, max_points: int = 2000) -> dict[str, np.ndarray]:
        """Decimated curves over the whole recording, for overview plots: replay time (s), contact and
        felt force magnitudes (N), slave tip depth (m, fulcrum z) and passivity energy (J).

        Every ``ceil(n / max_points)``-th row, read alone (:meth:`Recording.take`: only the messages
        holding them are decoded)."""
        step = max(1, math.ceil(self.n / max_points))
        r = self.recording.take(np.arange(0, self.n, step))
        return {
            "t_s": np.arange(0, self.n, step) * self.dt_s,
            "environment_force_n": np.linalg.norm(r[:, offset("environment_force_n")], axis=1),
            "feedback_force_n": np.linalg.norm(r[:, offset("feedback_force_n")], axis=1),
            "slave_depth_m": r[:, offset("slave_position_m")][:, 2],
            "master_depth_m": r[:, offset("mapped_position_m")][:, 2],
            "passivity_energy_j": r[:, offset("passivity_energy_j")][:, 0],
        }


def _complete(config: dict) -> dict:
    """A recorded config with the fields an older (or partial) recording lacks taken from the defaults, so
    that its snapshots have the snapshot's shape: what it recorded wins, nested groups merged."""
    from console.sim.liveconfig import default_config

    out = default_config().to_json()
    for key, value in config.items():
        both = isinstance(out.get(key), dict) and isinstance(value, dict)
        out[key] = {**out[key], **value} if both else value
    return out
