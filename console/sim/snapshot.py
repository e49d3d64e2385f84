"""The loop's snapshot: what every reader (scene, REST ``GET /api/state``, plots) sees of the loop.

The loop publishes one at 100 Hz as a plain JSON-ready dict (it crosses a process boundary by pickle and
leaves the REST API as JSON unchanged). The shape is a contract for scripts; fields may be added, never
renamed. It is declared once, here, as pydantic models: the REST API serves and documents them
(``console.api.schemas.StatePublic`` adds the API's own fields), the builders (``console.sim.world_snapshot``,
a recording's replay) fill them, and :func:`check_snapshot` holds a snapshot against them in tests. Extra
fields are kept (a newer loop may add some).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from console.sim.liveconfig import CameraConfig, Delay, LiveConfig, SafetyConfig, TissueConfig

#: Operating states, after CRTK/dVRK (``mode`` field).
MODES = ("following", "clutched", "safety_override", "link_lost", "estop", "paused", "holding")


class Outgoing(BaseModel):
    model_config = ConfigDict(extra="allow")


Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vec4 = Annotated[list[float], Field(min_length=4, max_length=4)]


# -- the live config, as the snapshot carries it: its own models (console.sim.liveconfig) ----------------
DelayPublic = Delay
SafetyConfigPublic = SafetyConfig
TissueConfigPublic = TissueConfig
CameraConfigPublic = CameraConfig
ConfigPublic = LiveConfig


# -- state (mirrors console.sim.snapshot; tests check every field is covered) -------------------------
class PosePublic(Outgoing):
    position_m: Vec3
    wxyz: Vec4


class MasterPublic(Outgoing):
    joints_rad: list[float] = Field(description="m0..m5 (m2 is prismatic, in metres).")
    pose: PosePublic = Field(description="Handle pose in the master base frame (measured_cp).")
    target: PosePublic = Field(description="Operator's intended handle pose.")
    gripper: float = Field(description="0 closed .. 1 open.")
    mapped: PosePublic | None = Field(
        None, description="The master's command as it goes into the forward channel, before any delay: the "
        "tool tip in the fulcrum frame and the tool's orientation relative to the shaft (the predictive "
        "display's phantom stands there).",
    )  # fmt: skip


class SlavePublic(Outgoing):
    serial: list[float] = Field(description="theta_s1..theta_s6 (s4 in metres).")
    actuators: list[float]
    actuators_setpoint: list[float]
    gripper_opening_m: float
    pose: PosePublic = Field(description="Tool tip in the fulcrum frame (measured_cp).")
    setpoint: PosePublic = Field(description="Commanded tool tip (setpoint_cp).")


class ForcesPublic(Outgoing):
    environment_n: Vec3 = Field(description="Contact force on the tool tip, fulcrum frame.")
    feedback_n: Vec3 = Field(description="Force displayed to the operator, master base frame.")
    commanded_n: Vec3 = Field(description="Slave controller output before the safety layer.")


class SafetyEventPublic(Outgoing):
    time_s: float
    kind: str
    message: str
    values: dict[str, Any] = Field(default_factory=dict)


class OscillationPublic(Outgoing):
    """The contact force swinging by more than 0.5 N, three cycles and more in 1.5 s, not dying out."""

    active: bool
    since_s: float | None = Field(None, description="Session time the oscillation began (s).")
    frequency_hz: float | None = None
    swing_n: float | None = Field(None, description="Peak-to-peak swing of the contact force (N).")
    cause: str | None = Field(None, description="Why, by the two-port estimate of the law's delay margin.")


class RenderingPublic(Outgoing):
    """Whether the master renders the tissue passively at the loop's rate (Colgate with the loop's latency
    d: b > K T (1/2 + d))."""

    felt_stiffness_n_per_m: float = Field(
        description="Stiffness felt at the handle: the law's low-frequency transmitted stiffness on this "
        "tissue times the motion scale squared (0 without force feedback)."
    )
    sample_time_s: float
    latency_samples: int = Field(
        description="Samples from a master position to the force it comes back as (2 plus the delays)."
    )
    handle_damping_n_s_per_m: float | None = Field(
        description="The master's own least damping at the handle in its current pose (None: linked device)."
    )
    max_passive_stiffness_n_per_m: float | None = Field(
        description="2 b / ((1 + 2 d) T): the stiffest passive wall."
    )
    passive: bool | None = Field(
        description="felt stiffness below that; false: the sampled wall adds energy, and only the hand's "
        "damping keeps it stable."
    )


class SafetyPublic(Outgoing):
    enabled: bool
    f_min_n: float
    f_max_n: float
    active: bool = Field(description="The force-bounding law is overriding the teleoperation command.")
    normal_velocity_m_s: float | None
    normal_force_n: float | None
    distance_m: float | None = Field(description="Tool tip to tissue along the normal (negative: inside).")
    events: list[SafetyEventPublic] = Field(description="Most recent events, newest last.")
    guaranteed: bool | None = Field(
        None,
        description="The bound is on and the tissue's stiffness is inside the range it is exact for "
        "(k_range_n_per_m); false: a stiffer (or softer) tissue may see the bound overshot.",
    )
    k_range_n_per_m: list[float] | None = Field(None, description="The bound's robust stiffness range.")


class LinkPublic(Outgoing):
    status: Literal["ok", "lost"]
    kind: str = Field(description='"sim", "udp" or "itp".')


class LoopPublic(Outgoing):
    rate_hz: float
    step_p99_ms: float = Field(description="p99 of the tick-to-tick period over the last second.")
    compute_p99_ms: float
    overruns: int
    ticks: int
    scheduler: str = Field(
        "normal", description='How the loop process is scheduled: "fifo" (real-time), "nice" or "normal".'
    )
    cpu: int | None = Field(None, description="The CPU the loop process is pinned to (null: not pinned).")
    real_time_factor: float | None = Field(
        None, description="Simulated seconds per second of the clock over the last second (1: real time)."
    )
    degraded: bool = Field(
        False,
        description="The loop runs below 99 % of its rate: simulated time lags the clock, so delays are felt "
        "longer than set. Every browser shows a banner.",
    )


class ScopeJointsPublic(Outgoing):
    pan_rad: float = Field(description="Pivot about the scope trocar's y axis.")
    tilt_rad: float = Field(description="Pivot about the scope trocar's x axis.")
    insertion_m: float = Field(description="Lens past the scope's trocar (m).")
    roll_rad: float = Field(description="Roll about the scope's axis.")


class CameraPublic(Outgoing):
    """The laparoscope on its 4-DOF holder, whose trocar sits 50 mm beside the instrument's."""

    mode: str = Field(description="Camera mode: fixed, clutch, follow or look_at (GET /api/config's camera).")
    joints: ScopeJointsPublic = Field(description="The arm's joints now.")
    target: ScopeJointsPublic = Field(description="The joint target the arm moves to at its top speeds.")
    moving: bool
    pose: PosePublic = Field(description="The camera (OpenCV axes: z along the view) in the fulcrum frame.")
    trocar: PosePublic = Field(description="The scope's trocar frame in the fulcrum frame.")
    lens_angle_deg: float
    fov_deg: float = Field(description="Diagonal field of view (degrees).")
    video_latency_ms: float
    look_at_m: list[float] | None = Field(None, description="The look_at mode's point (fulcrum frame, m).")
    mapping_frame: str = Field("lab", description="Frame the master's motion is mapped in: lab or scope.")
    follow_dead_zone_deg: float = Field(12.0, description="Follow mode's dead zone off the optical axis.")
    pedal: bool = Field(False, description="The camera pedal is held: the master drives the scope.")
    tool_in_view: bool = Field(description="The instrument tip projects inside the circular field of view.")
    pointing_error_deg: float = Field(
        0.0, description="Optical axis to the look-at point (look_at mode) or to the tool tip (degrees)."
    )
    limits: dict[str, list[float]] = Field(description="Each joint's [min, max].")


class LeasePublic(Outgoing):
    """The control lease's holder: only they may move the robot."""

    user: str
    role: str = Field(description="observer, operator or instructor.")
    via: str = Field(description="Through what: a browser (browser #N) or rest.")
    since_unix_s: float = Field(description="When they took it (Unix s).")


class PlanWaypointPublic(Outgoing):
    index: int
    state: str = Field(description="pending, running, reached, failed or aborted.")
    peak_force_n: float = Field(description="Largest normal force the slave reported at this waypoint (N).")
    position_m: Vec3 = Field(description="Tool tip, fulcrum frame.")
    speed_m_s: float
    press_n: float | None = None
    hold_s: float
    tolerance_m: float


class PlanMasterTimesPublic(Outgoing):
    """Master-side times (session s)."""

    created_s: float
    sent_s: float | None = Field(None, description="Put into the forward link.")
    abort_requested_s: float | None = None
    finished_s: float | None = Field(None, description="The slave's final report arrived.")


class PlanSlaveTimesPublic(Outgoing):
    """Slave-side times (session s), as its reports said."""

    received_s: float | None = Field(None, description="The plan arrived and started.")
    finished_s: float | None = Field(None, description="The plan ended on the slave.")
    report_s: float | None = Field(None, description="Time of the latest report the master has.")


class PlanPublic(Outgoing):
    """A supervisory plan, as the master side knows it (the slave's reports come with the backward delay)."""

    id: int
    state: str = Field(description="queued, sent, running, done, aborted or failed.")
    current_waypoint: int
    phase: str = Field(description="idle, approach, settle, press, hold, release or stopped.")
    failure: str | None = Field(None, description="Why the plan ended early.")
    normal_force_n: float = Field(description="The slave's normal contact force in its latest report (N).")
    waypoints: list[PlanWaypointPublic]
    master: PlanMasterTimesPublic
    slave: PlanSlaveTimesPublic


class AssistPublic(Outgoing):
    """Move-and-wait assistance (shared mode): the master's last command and the slave's confirmation."""

    target_moved_s: float | None = Field(None, description="When the master's target last changed.")
    handle_settled_s: float | None = Field(None, description="When the handle settled at that target.")
    confirmed: bool = Field(description="The slave has settled on a command sent after the handle settled.")
    confirmed_s: float | None = Field(None, description="When the confirmation came back.")
    confirmation_age_s: float | None = Field(None, description="How long ago it came back (s).")
    round_trip_s: float | None = Field(None, description="Handle settled to confirmation (s).")


class FaultPublic(Outgoing):
    time_s: float
    error: str


class Snapshot(Outgoing):
    """The loop's latest snapshot (published at 100 Hz)."""

    time_s: float
    mode: str = Field(description=f"Operating state: one of {', '.join(MODES)}.")
    fault: FaultPublic | None = Field(
        None, description="Set when a tick raised: the robot holds (mode estop) until POST /api/reset."
    )
    controller: str
    delay_ms: DelayPublic
    config: ConfigPublic
    master: MasterPublic
    slave: SlavePublic
    forces: ForcesPublic
    safety: SafetyPublic
    camera: CameraPublic | None = Field(None, description="The camera arm (none in older recordings).")
    lease: LeasePublic | None = Field(None, description="Who holds the control lease (none: nobody).")
    rendering: RenderingPublic | None = Field(None, description="Passive rendering of the tissue (live).")
    oscillation: OscillationPublic | None = Field(
        None, description="A sustained oscillation of the contact force, and its likely cause."
    )
    plan: PlanPublic | None = Field(None, description="The latest supervisory plan (none: no plan yet).")
    assist: AssistPublic | None = Field(None, description="Move-and-wait assistance (shared mode).")
    passivity_energy_j: float
    link: LinkPublic
    loop: LoopPublic


def check_snapshot(snap: dict) -> None:
    """Assert ``snap`` is a snapshot: every declared field there, each of its declared type."""
    assert isinstance(snap, dict), "a snapshot must be an object"
    try:
        Snapshot.model_validate(snap)
    except ValidationError as exc:
        raise AssertionError(f"not a snapshot: {exc}") from None
