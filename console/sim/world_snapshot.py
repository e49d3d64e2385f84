"""Reading a :class:`~console.sim.world.World`: its snapshot (shape: :mod:`console.sim.snapshot`) and its
row of the 1 kHz record (:mod:`console.sim.samples`)."""

from __future__ import annotations

import numpy as np

from console.config import LOOP_LATENCY_SAMPLES
from console.kinematics.master import ACTUATED_JOINTS
from console.kinematics.se3 import quat_wxyz
from console.plant import tissue as tissue_mod
from console.sim import oscillation
from console.sim.samples import MODE_CODES
from console.teleop import channel as chan
from console.teleop import twoport, virtual_wall

#: The master joints that carry the force feedback (the actuated ones that move the handle's position).
_FEEDBACK_JOINTS = [j for j in ACTUATED_JOINTS if j < 3]

#: Events kept in snapshots.
SNAPSHOT_EVENTS = 8


def _pose_json(p: np.ndarray, R: np.ndarray) -> dict:
    return {"position_m": [float(v) for v in p], "wxyz": [float(v) for v in quat_wxyz(R)]}


def tissue_json(w) -> dict:
    """The tissue surface for the viewer: its kind and shape, and a revision that changes with it."""
    surf = w.surface
    out = {"revision": w.tissue_revision, "stiffness_n_per_m": w.config.tissue.stiffness_n_per_m}
    if isinstance(surf, tissue_mod.BumpPatch | tissue_mod.ParaboloidPatch):
        out["kind"] = "bump" if isinstance(surf, tissue_mod.BumpPatch) else "paraboloid"
        out["origin_m"] = _list(surf.origin_m)
        out["R_fulcrum_patch"] = np.asarray(surf.R_fulcrum_patch).tolist()
        for f in ("height_m", "width_m", "curvature_per_m"):
            if hasattr(surf, f):
                out[f] = float(getattr(surf, f))
    elif isinstance(surf, tissue_mod.Plane):
        out.update(kind="plane", point_m=_list(surf.point_m), normal=_list(surf.normal))
    else:
        out.update(kind="mesh", name=w.tissue_name)
    rig = getattr(w, "palpation", None)
    if rig is not None:
        out["palpation"] = rig.tissue_json()
    return out


def rendering_json(w) -> dict:
    """Whether the master can render the tissue passively at the loop's rate: Colgate's condition with the
    loop's latency, ``b > K T (1/2 + d)``, with ``K`` the stiffness felt at the handle (the two-port's
    low-frequency value times the motion scale squared, as force feedback is scaled with the motion), ``b``
    the master's own damping at the handle in its current pose (through the joints that carry the force:
    the unactuated wrist joints move the handle point too, with far less damping), ``T`` the sample time and
    ``d`` the samples from a master position to its force (``LOOP_LATENCY_SAMPLES`` of ``console.config``
    plus both channels' delays). A stiffer tissue may still feel stable to a damping hand, but the sampled
    wall is then not passive. ``passive`` is None for a device whose damping the console does not know (a
    linked master)."""
    c = w.config
    k_tissue = c.tissue.stiffness_n_per_m
    felt = c.scale**2 * twoport.felt_stiffness_n_per_m(w.controller_name(), c.gains, k_tissue)
    damping = getattr(getattr(w.master, "params", None), "damping_si", None)
    dt = w.params.dt_s
    delay = LOOP_LATENCY_SAMPLES + sum(
        int(chan.delay_samples_from_ms(ms, dt)) for ms in (c.delay_ms.forward, c.delay_ms.backward)
    )
    out: dict = {"felt_stiffness_n_per_m": felt, "sample_time_s": dt, "latency_samples": delay}
    if damping is None:
        unknown = {"handle_damping_n_s_per_m": None, "max_passive_stiffness_n_per_m": None, "passive": None}
        return {**out, **unknown}
    j = np.asarray(w.master.J_b)[:3, _FEEDBACK_JOINTS]
    b = virtual_wall.handle_damping_n_s_per_m(j, np.asarray(damping)[_FEEDBACK_JOINTS])
    k_max = float(virtual_wall.colgate_kmax(b, 0.0, dt, delay))
    passive = bool(felt < k_max)
    return {**out, "handle_damping_n_s_per_m": b, "max_passive_stiffness_n_per_m": k_max, "passive": passive}


def oscillation_json(w) -> dict:
    """The sustained-oscillation warning (:mod:`console.sim.oscillation`), its cause said when it is on."""
    watch, c = w.oscillation, w.config
    why = None
    if watch.active(w.t_s):
        round_trip = float(c.delay_ms.forward + c.delay_ms.backward)
        why = oscillation.cause(c.controller, dict(c.gains), c.tissue.stiffness_n_per_m, round_trip,
                                w.params.dt_s, bool(w.safety_active))  # fmt: skip
    return watch.to_json(w.t_s, why)


def bound_covers(w, stiffness_n_per_m: float) -> bool:
    """Whether the force bound's robust stiffness range holds a tissue of this stiffness."""
    return w.params.safety_k_min_n_per_m <= stiffness_n_per_m <= w.params.safety_k_max_n_per_m


def _safety_params_json(w) -> dict:
    """The force bound's plant parameters, read from the world's own (building the law's parameters may
    refuse a config, and the snapshot must still be readable then)."""
    p = w.params
    return {"m_kg": p.slave_mass_kg, "tau_max_n": p.slave_force_limit_n,
            "k_min_n_per_m": p.safety_k_min_n_per_m, "k_max_n_per_m": p.safety_k_max_n_per_m}  # fmt: skip


def _list(a) -> list[float]:
    return [float(v) for v in np.asarray(a).ravel()]


def build_snapshot(w) -> dict:
    snap = _build_snapshot(w)
    rig = getattr(w, "palpation", None)
    if rig is not None:  # a palpation scene: the latest taxel frame the master received
        snap["tactile"] = rig.frame_json(w.t_s)
    return snap


def _build_snapshot(w) -> dict:
    c = w.config
    x_m, _, R_m = w.mapped()
    T_meas = w.slave.T_measured
    inward = -w.contact.normal
    finite = bool(np.all(np.isfinite(inward)))
    v_n = float(w.v_s @ inward) if finite else 0.0
    f_n = float(max(-w.f_tissue @ inward, 0.0)) if finite else 0.0
    pen = float(w.contact.penetration_m)
    events = [e.to_json() for e in w.events.latest(SNAPSHOT_EVENTS)]
    return {
        "time_s": float(w.t_s),
        "mode": w.mode if c.running else "paused",
        "fault": dict(w.fault_info) if w.fault_info is not None else None,
        "controller": c.controller,
        "delay_ms": c.delay_ms.model_dump(),
        "config": c.to_json(),
        "master": {
            "joints_rad": _list(w.master.state.q_si),
            "pose": _pose_json(w.master.position_m, w.master.rotation),
            "target": _pose_json(w.target_p, w.target_R),
            "mapped": _pose_json(x_m, R_m),
            "gripper": float(w.gripper_cmd),
        },
        "slave": {
            "serial": _list(w.slave.joints.serial),
            "actuators": w.slave.actuators_measured,
            "actuators_setpoint": _list(w.slave.target),
            "gripper_opening_m": float(w.slave.joints.gripper_opening_m),
            "pose": _pose_json(T_meas[:3, 3], T_meas[:3, :3]),
            "setpoint": _pose_json(w.x_s, w.R_s),
            "workspace_limit": w.workspace_limit,
        },
        "forces": {
            "environment_n": _list(w.f_tissue),
            "feedback_n": _list(w.f_handle),  # what the master's motors render
            "commanded_n": _list(w.f_s),
            "applied_n": _list(w.f_applied),
        },
        "safety": {
            "enabled": c.safety.enabled,
            "f_min_n": c.safety.f_min_n,
            "f_max_n": c.safety.f_max_n,
            "active": bool(w.safety_active),
            "in_contact": bool(np.any(w.safety_state.in_contact)),
            "normal_velocity_m_s": v_n,
            "normal_force_n": f_n,
            "distance_m": -pen if np.isfinite(pen) else None,
            "normal": _list(inward) if finite else None,
            "events": events,
            "events_total": w.events.total,
            # The bound is exact only for tissue within the stiffness range it was designed for.
            "guaranteed": bool(c.safety.enabled and bound_covers(w, c.tissue.stiffness_n_per_m)),
            "k_range_n_per_m": [w.params.safety_k_min_n_per_m, w.params.safety_k_max_n_per_m],
            "params": _safety_params_json(w),
        },
        "tissue": tissue_json(w),
        "camera": w.camera_json(),
        "lease": lease_holder(w),
        "rendering": rendering_json(w),
        "oscillation": oscillation_json(w),
        "plan": w.supervisory.plan_json(),
        "assist": w.supervisory.assist_json(w),
        "passivity_energy_j": float(w.energy_j),
        "link": w.link_health(),
        "loop": {"rate_hz": 0.0, "step_p99_ms": 0.0, "compute_p99_ms": 0.0, "overruns": 0, "ticks": w.tick},
    }


def faulted_snapshot(w, last: dict | None) -> dict:
    """What readers get when the world's state cannot be read: the last good snapshot, marked with the
    fault, the e-stop, the time and the events (a fault before any snapshot: the fields that can be read)."""
    snap = dict(last) if last is not None else {}
    snap["time_s"] = float(w.t_s)
    snap["mode"] = "estop"
    snap["fault"] = dict(w.fault_info) if w.fault_info is not None else {"time_s": float(w.t_s), "error": "?"}
    safety = dict(snap.get("safety", {}))
    safety["events"] = [e.to_json() for e in w.events.latest(SNAPSHOT_EVENTS)]
    safety["events_total"] = w.events.total
    snap["safety"] = safety
    loop = dict(snap.get("loop", {}))
    loop["ticks"] = w.tick
    snap["loop"] = loop
    return snap


def record_row(w, r: np.ndarray) -> None:
    """Fill one row of the 1 kHz record (columns: :data:`console.sim.samples.FIELDS`, in this order).

    The row is gathered as floats and written with one assignment (a slice assignment per group costs
    more than the whole gathering).
    """
    x_m, _, _ = w.mapped()
    T = w.slave.T_measured
    master = w.master
    vals = [w.t_s]
    record_floats = getattr(master, "record_floats", None)
    if record_floats is not None:
        vals += record_floats()
    else:
        vals += np.asarray(master.state.q_si, dtype=float).tolist()
        vals += np.asarray(master.position_m, dtype=float).tolist()
        vals += quat_wxyz(master.rotation)
    vals += _floats(w.target_p)
    vals += _target_quat(w)
    vals.append(w.gripper_cmd)
    vals += x_m.tolist()
    vals += w.x_s.tolist()
    vals += quat_wxyz(w.R_s)
    vals += T[:3, 3].tolist()
    vals += quat_wxyz(T[:3, :3])
    vals += _floats(w.slave.actuators_measured)
    vals += _floats(w.slave.target)
    vals += w.f_tissue.tolist()
    vals += w.f_handle.tolist()
    vals += w.f_s.tolist()
    vals += w.f_applied.tolist()
    vals += (w.energy_j, MODE_CODES.index(w.mode), float(w.safety_active))
    vals += w.camera.joints  # already plain floats, in the record's order
    r[:] = vals


def _target_quat(w) -> tuple:
    """The operator's intended orientation as a quaternion, converted again only when it is replaced."""
    cached = w.target_quat
    if cached is None or cached[0] is not w.target_R:
        cached = w.target_quat = (w.target_R, quat_wxyz(w.target_R))
    return cached[1]


def _floats(a) -> list:
    return a.tolist() if isinstance(a, np.ndarray) else list(a)


def lease_holder(w) -> dict | None:
    """The control lease's holder for the snapshot (None: nobody; a world without a lease: None)."""
    held = getattr(w, "lease", None)
    return None if held is None else held.to_json()
