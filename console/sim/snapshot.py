"""The loop's snapshot: what every reader (scene, REST ``GET /api/state``, plots) sees of the loop.

The loop publishes one at 100 Hz as a plain JSON-ready dict (it crosses a process boundary by pickle and
leaves the REST API as JSON unchanged). The shape is a contract for scripts; fields may be added, never
renamed. ``TypedDict`` declarations below document it; :func:`check_snapshot` asserts it in tests.
"""

from __future__ import annotations

from typing import NotRequired, TypedDict, get_args, get_origin, get_type_hints, is_typeddict

#: Operating states, after CRTK/dVRK (``mode`` field).
MODES = ("following", "clutched", "safety_override", "link_lost", "estop", "paused", "holding")


class PoseJson(TypedDict):
    position_m: list[float]  # 3
    wxyz: list[float]  # 4


class MasterJson(TypedDict):
    joints_rad: list[float]  # m0..m5 (m2 is prismatic, metres)
    pose: PoseJson  # handle in the master base frame (measured_cp)
    target: PoseJson  # operator's intended handle pose
    gripper: float  # 0 closed .. 1 open


class SlaveJson(TypedDict):
    serial: list[float]  # theta_s1..theta_s6 (s4 in metres)
    actuators: list[float]  # t_p3, l1, l2 (m), tool roll t_p6, wrist pitch t_s5, wrist roll t_s6 (rad)
    actuators_setpoint: list[float]  # same order, what the joint controllers were asked for
    gripper_opening_m: float
    pose: PoseJson  # tool tip in the fulcrum frame (measured_cp)
    setpoint: PoseJson  # commanded tool tip (setpoint_cp)


class ForcesJson(TypedDict):
    environment_n: list[float]  # contact force on the tool tip, fulcrum frame
    feedback_n: list[float]  # force displayed to the operator, master base frame
    commanded_n: list[float]  # slave-side controller output before the safety layer, fulcrum frame


class SafetyJson(TypedDict):
    enabled: bool
    f_min_n: float
    f_max_n: float
    active: bool  # the force-bounding law is overriding the teleoperation command
    normal_velocity_m_s: float  # state point of the safe-set plot: velocity into the tissue
    normal_force_n: float  # and contact force along the normal
    distance_m: float  # distance from the tool tip to the tissue along the normal (negative: penetration)
    events: list[dict]  # most recent events, newest last: {time_s, kind, message, values}
    guaranteed: NotRequired[bool]  # on, and the tissue within the bound's robust stiffness range
    k_range_n_per_m: NotRequired[list[float]]  # that range [k_min, k_max]


class LinkJson(TypedDict):
    status: str  # "ok" or "lost"
    kind: str  # "sim", "udp", "itp"


class LoopJson(TypedDict):
    rate_hz: float
    step_p99_ms: float  # p99 of the tick-to-tick period over the last second
    compute_p99_ms: float  # p99 of the step's own compute time
    overruns: int
    ticks: int
    scheduler: NotRequired[str]  # "fifo" (real-time), "nice" or "normal": set by the runner
    real_time_factor: NotRequired[float]  # simulated seconds per clock second over the last second
    degraded: NotRequired[bool]  # the loop runs below 99 % of its rate: delays are felt longer than set
    cpu: NotRequired[
        int | None
    ]  # the CPU the loop process is pinned to (None: not pinned): set by the runner


class FaultJson(TypedDict):
    time_s: float  # when the tick raised
    error: str  # what raised


class RenderingJson(TypedDict):
    felt_stiffness_n_per_m: float  # at the handle: the law's low-frequency stiffness x scale^2
    sample_time_s: float
    latency_samples: int  # from a master position to its force: the loop's 2 plus both channels' delays
    handle_damping_n_s_per_m: float | None  # the master's least damping at the handle (None: linked device)
    max_passive_stiffness_n_per_m: float | None  # Colgate with latency d: 2 b / ((1 + 2 d) T)
    passive: bool | None  # felt stiffness below it


class Snapshot(TypedDict):
    time_s: float
    mode: str
    fault: FaultJson | None  # set while the world holds after a tick raised (until a reset)
    controller: str
    delay_ms: dict  # {"forward": int, "backward": int}
    config: dict  # LiveConfig.to_json()
    master: MasterJson
    slave: SlaveJson
    forces: ForcesJson
    safety: SafetyJson
    rendering: NotRequired[RenderingJson | None]  # live worlds; None or absent in a replay
    passivity_energy_j: float
    link: LinkJson
    loop: LoopJson


def check_snapshot(snap: dict) -> None:
    """Assert ``snap`` has every documented field (recursively for the nested TypedDicts)."""
    _check(snap, Snapshot, "snapshot")


def _check(value: dict, spec: type, path: str) -> None:
    assert isinstance(value, dict), f"{path} must be an object"
    for key, typ in get_type_hints(spec, include_extras=True).items():
        if get_origin(typ) is NotRequired:
            if key not in value:
                continue
            typ = get_args(typ)[0]
        assert key in value, f"{path}.{key} missing"
        if is_typeddict(typ):
            _check(value[key], typ, f"{path}.{key}")
