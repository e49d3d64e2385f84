"""Bodies of the REST API, split by role: ``*Patch``/``*Request``/``*Create`` come in, ``*Public`` go out.

Every incoming number has its range and unit in the schema (``Field(ge=, le=, description=)``); NaN and
infinity are refused (``allow_inf_nan=False``), unknown fields too (``extra="forbid"``), and no string is
coerced into a number (``strict``). Ranges of the live config come from :data:`console.sim.liveconfig.RANGES`,
the one place the loop checks them too. Outgoing models allow extra fields: the snapshot and config may
grow fields (never rename them), and a script should see them without waiting for this file.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from console.config import MASTER_REACH_M
from console.kinematics.scope import LIVE_SCOPE
from console.sim.liveconfig import (
    DEFAULT_CONTROLLER,
    RANGES,
    camera_mode_error,
    force_over_limit,
    lens_angle_error,
    mapping_frame_error,
    point_error,
)
from console.sim.snapshot import (  # noqa: F401  (the snapshot's models, re-exported for the API)
    MODES,
    CameraConfigPublic,
    CameraPublic,
    ConfigPublic,
    DelayPublic,
    FaultPublic,
    ForcesPublic,
    LinkPublic,
    LoopPublic,
    MasterPublic,
    Outgoing,
    PosePublic,
    RenderingPublic,
    SafetyConfigPublic,
    SafetyEventPublic,
    SafetyPublic,
    SlavePublic,
    Snapshot,
    TissueConfigPublic,
    Vec3,
    Vec4,
)

#: Largest master target coordinate accepted, per axis (m): the master's reach, so a script that sends
#: millimetres as metres is told at once (the loop also checks the distance from the base).
MAX_POSITION_M = MASTER_REACH_M
#: One coordinate of a master target (m).
Coordinate = Annotated[float, Field(ge=-MAX_POSITION_M, le=MAX_POSITION_M)]
#: A quaternion this far from unit norm is a bug in the caller rather than rounding; closer ones are
#: normalized.
QUAT_NORM_TOLERANCE = 0.1
#: Longest headless experiment accepted (simulated seconds), as ``run_experiment`` accepts.
MAX_DURATION_S = 120.0


class Incoming(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


def ranged(key: str, what: str) -> Any:
    lo, hi, unit = RANGES[key]
    return Field(None, ge=lo, le=hi, description=f"{what}, in [{lo:g}, {hi:g}] {unit}.")


#: Names (controllers, tasks, gains) are short: a longer string is refused before it goes anywhere.
Name = Annotated[str, Field(max_length=64)]
#: A controller has a handful of gains (the OpenAPI document lists their names: console.api.app).
Gains = Annotated[dict[Name, float], Field(max_length=32)]


# -- config -------------------------------------------------------------------------------------------
class DelayPatch(Incoming):
    forward: float | None = ranged("delay_ms", "Master-to-slave delay")
    backward: float | None = ranged("delay_ms", "Slave-to-master delay")


class SafetyPatch(Incoming):
    enabled: bool | None = Field(None, description="Force-bounding safety layer on or off.")
    f_min_n: float | None = ranged(
        "f_min_n", "Least contact force the safety layer keeps once in contact (0: it keeps none)"
    )
    f_max_n: float | None = ranged(
        "f_max_n", "Force bound the safety layer enforces, at most the slave's force limit tau_max_n"
    )

    @model_validator(mode="after")
    def _ordered(self) -> SafetyPatch:
        if self.f_min_n is not None and self.f_max_n is not None and not self.f_min_n < self.f_max_n:
            raise ValueError(f"f_min_n ({self.f_min_n:g} N) must be below f_max_n ({self.f_max_n:g} N)")
        return self

    @field_validator("f_min_n", "f_max_n", mode="before")
    @classmethod
    def _within_the_actuator(cls, value: Any) -> Any:
        """Named for what it is: a bound the slave's actuators cannot enforce (before the range check)."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return value  # not a number: the field's own validation says so
        over = force_over_limit(value)
        if over:
            raise ValueError(over)
        return value


class TissuePatch(Incoming):
    stiffness_n_per_m: float | None = ranged("stiffness_n_per_m", "Tissue stiffness")


class CameraConfigPatch(Incoming):
    """The live config's camera fields (``PATCH /api/camera`` takes them too, beside the arm's joints)."""

    mode: Name | None = Field(None, description="Camera mode: fixed, clutch, follow or look_at.")
    lens_angle_deg: float | None = Field(None, description="Scope angulation: 0, 30 or 45 degrees.")
    fov_deg: float | None = ranged("fov_deg", "Diagonal field of view")
    video_latency_ms: float | None = ranged("video_latency_ms", "Camera-to-display latency")
    look_at_m: list[float] | None = Field(
        None, min_length=3, max_length=3,
        description="A point (fulcrum frame, m) for the look_at mode: the scope turns its optical axis onto "
        "it; outside the reachable cone: 422, nothing moves.",
    )  # fmt: skip
    mapping_frame: Name | None = Field(
        None, description="Frame the master's motion is mapped in: lab (fixed registration) or scope (view)."
    )
    follow_dead_zone_deg: float | None = ranged("follow_dead_zone_deg", "Follow mode's dead zone")

    @field_validator("mode")
    @classmethod
    def _built_mode(cls, value: str | None) -> str | None:
        error = None if value is None else camera_mode_error(value)
        if error:
            raise ValueError(error)
        return value

    @field_validator("mapping_frame")
    @classmethod
    def _known_frame(cls, value: str | None) -> str | None:
        error = None if value is None else mapping_frame_error(value)
        if error:
            raise ValueError(error)
        return value

    @field_validator("look_at_m")
    @classmethod
    def _finite_point(cls, value: list[float] | None) -> list[float] | None:
        error = None if value is None else point_error(value)
        if error:
            raise ValueError(error)
        return value

    @field_validator("lens_angle_deg")
    @classmethod
    def _scope_lens(cls, value: float | None) -> float | None:
        error = None if value is None else lens_angle_error(value)
        if error:
            raise ValueError(error)
        return value


_PIVOT_RAD = LIVE_SCOPE.max_pivot_rad
_INSERTION_M = LIVE_SCOPE.insertion_range_m
_ROLL_RAD = LIVE_SCOPE.max_roll_rad
_PIVOT = f"within +-{math.degrees(_PIVOT_RAD):.0f} degrees"


class CameraJointsPatch(Incoming):
    """A joint target for the camera arm; omitted joints keep their target."""

    pan_rad: float | None = Field(
        None, ge=-_PIVOT_RAD, le=_PIVOT_RAD, description=f"Pivot about the trocar's y axis, {_PIVOT}."
    )
    tilt_rad: float | None = Field(
        None, ge=-_PIVOT_RAD, le=_PIVOT_RAD, description=f"Pivot about the trocar's x axis, {_PIVOT}."
    )
    insertion_m: float | None = Field(
        None, ge=_INSERTION_M[0], le=_INSERTION_M[1],
        description=f"Lens past the scope's trocar, in [{_INSERTION_M[0]:g}, {_INSERTION_M[1]:g}] m.",
    )  # fmt: skip
    roll_rad: float | None = Field(None, ge=-_ROLL_RAD, le=_ROLL_RAD, description="Roll about the scope.")

    def to_patch(self) -> dict[str, Any]:
        return self.model_dump(exclude_none=True)


class CameraPatch(CameraConfigPatch):
    """``PATCH /api/camera``: the camera's config fields and the arm's joint target, all or nothing. The arm
    moves to the target at its top joint speeds; a target is refused (409) while the e-stop is latched."""

    joints: CameraJointsPatch | None = None
    pedal: bool | None = Field(
        None, description="The camera pedal (clutch mode): true while held, the master then drives the scope "
        "and the instrument holds; false lets go.",
    )  # fmt: skip

    def to_patch(self) -> dict[str, Any]:
        return self.model_dump(exclude_none=True)


class ConfigPatch(Incoming):
    """A partial update of the live config: omitted (or null) fields keep their value.

    A new ``controller`` starts from its default gains, overridden by ``gains`` in the same patch. With
    ``delay_linked`` true, setting one direction of ``delay_ms`` sets both.
    """

    controller: Name | None = Field(None, description="Controller name, one of GET /api/controllers.")
    mode: Literal["direct", "shared", "supervisory"] | None = Field(
        None, description="direct, shared (move-and-wait assistance) or supervisory (POST /api/plans)."
    )
    predictive_display: bool | None = Field(None, description="Show the predicted slave to the operator.")
    gains: Gains | None = Field(
        None, description="Gains of the (new) controller, each within its schema (GET /api/controllers)."
    )
    tdpa: bool | None = Field(None, description="Time-domain passivity controller on the channel.")
    delay_ms: DelayPatch | None = None
    delay_linked: bool | None = Field(None, description="One delay for both directions.")
    jitter_ms: float | None = ranged("jitter_ms", "Delay jitter")
    loss: float | None = ranged("loss", "Packet loss")
    scale: float | None = ranged("scale", "Motion scale")
    safety: SafetyPatch | None = None
    tissue: TissuePatch | None = None
    camera: CameraConfigPatch | None = None
    running: bool | None = Field(None, description="Pause (false) or run the simulation.")
    recording: bool | None = Field(None, description="Record 1 kHz samples.")
    operators_may_tune: bool | None = Field(
        None, description="Operators (not only instructors) may change the controller and its gains."
    )

    def to_patch(self) -> dict[str, Any]:
        return self.model_dump(exclude_none=True)


# -- controllers ---------------------------------------------------------------------------------------
class GainSpecPublic(Outgoing):
    name: str
    unit: str
    min: float
    max: float
    default: float
    help: str = ""


class ControllerPublic(Outgoing):
    name: str
    description: str = ""
    gains: list[GainSpecPublic]


class ControllersPublic(Outgoing):
    data: list[ControllerPublic]
    count: int
    default: str = Field(DEFAULT_CONTROLLER, description="Controller the console starts with.")


class RecorderBrief(Outgoing):
    backlog_s: float = Field(description="Session time handed to the recorder and not yet written (s).")
    dropped_rows: int = Field(description="Rows not recorded (after a failure of the recording).")
    error: bool = Field(description="The recording stopped on an error (GET /api/recordings says which).")


class OverlayBrief(Outgoing):
    name: str = Field(description="Its scene name (overlay-<registration id>).")
    registration: str = Field(description="The /api/registrations id it comes from.")
    frame: str = Field(description="The frame its meshes are in (the reconstruction's: fulcrum).")
    targets: list[str] = Field(description="The internal structures drawn.")
    inlier_rmse_mm: float = Field(description="The registration's residual on the surface.")
    tre_mm: float | None = Field(None, description="Target registration error, when the truth is known.")
    text: str = Field(description="The residual as the scene shows it.")


class StatePublic(Snapshot):
    """The loop's latest snapshot (published at 100 Hz), with what the API adds: the recorder's backlog and
    the snapshot's age. The snapshot itself is declared once, in :mod:`console.sim.snapshot`."""

    recorder: RecorderBrief | None = Field(
        None, description="The session recorder, when one records: how far behind the loop it is."
    )
    age_ms: float | None = Field(
        None,
        description="How long ago the loop published this snapshot (ms; it publishes every 10 ms, paused or "
        "not): more than 500 ms means the loop is stalled, and GET /api/health fails.",
    )
    overlay: OverlayBrief | None = Field(
        None, description="The active overlay: a succeeded registration's targets drawn in the 3D scene."
    )


# -- plans ---------------------------------------------------------------------------------------------
class WaypointRequest(Incoming):
    """A tool-tip waypoint (fulcrum frame) of a supervisory plan."""

    position_m: Annotated[list[float], Field(min_length=3, max_length=3)] = Field(
        description="Tool tip (m, fulcrum frame); checked against the workspace, the trocar cone, the joint "
        "limits and the tissue (422 naming the waypoint)."
    )
    speed_m_s: float = Field(description="Peak approach speed (m/s); the move starts and stops smoothly.")
    press_n: float | None = Field(
        None, description="Press along the tissue normal to this force (N), below the force bound."
    )
    hold_s: float = Field(0.0, description="Hold there (pressing, if press_n) this long (s).")
    tolerance_m: float = Field(1e-3, description="Reached within this distance (m).")


class PlanRequest(Incoming):
    waypoints: Annotated[list[WaypointRequest], Field(min_length=1, max_length=64)]


# -- commands ------------------------------------------------------------------------------------------
class MasterTargetRequest(Incoming):
    """The intended master handle pose in the master base frame."""

    position_m: Annotated[list[Coordinate], Field(min_length=3, max_length=3)] = Field(
        description=f"Handle position (m), each coordinate within +-{MAX_POSITION_M:g} m and at most "
        f"{MASTER_REACH_M:g} m from the base (else 409)."
    )
    wxyz: Vec4 = Field([1.0, 0.0, 0.0, 0.0], description="Handle orientation, unit quaternion (w, x, y, z).")
    gripper: float | None = Field(None, ge=0.0, le=1.0, description="Gripper, 0 closed .. 1 open.")

    @model_validator(mode="after")
    def _check_pose(self) -> MasterTargetRequest:
        if any(abs(x) > MAX_POSITION_M for x in self.position_m):
            raise ValueError(f"position_m must be within +-{MAX_POSITION_M:g} m on each axis")
        norm = math.sqrt(sum(q * q for q in self.wxyz))
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            raise ValueError(f"wxyz must be a unit quaternion (norm 1), got norm {norm:.3g}")
        self.wxyz = [q / norm for q in self.wxyz]
        return self


class ClutchRequest(Incoming):
    engaged: bool = Field(description="false: clutch pressed (slave holds); true: released, re-engaged.")


class EStopRequest(Incoming):
    reason: str = Field("e-stop from the REST API", max_length=200)


class ResetRequest(Incoming):
    home: bool = Field(True, description="Return the robot to its home pose.")


class CommandAck(Outgoing):
    accepted: Literal[True] = True
    command: str
    mode: str = Field(
        description="Operating state after the command where the loop says (e-stop, reset), else in the "
        "latest snapshot (which may predate the command)."
    )
    time_s: float = Field(description="Loop time of that snapshot (s).")


# -- experiments ---------------------------------------------------------------------------------------
_DELAY_MIN_MS, _DELAY_MAX_MS, _ = RANGES["delay_ms"]


class ExperimentCamera(Incoming):
    """The scope in a scripted run: held fixed or following the tip, its video latency, the hand's frame."""

    mode: Literal["fixed", "follow"] = Field("fixed", description="fixed, or follow the instrument tip.")
    video_latency_ms: float | None = ranged("video_latency_ms", "Camera-to-display latency (follow tracks)")
    mapping_frame: Literal["lab", "scope"] | None = Field(None, description="Frame the hand is mapped in.")


class ExperimentCreate(Incoming):
    """A headless run: the same parameters as ``python -m console experiment``."""

    task: Name = Field(description="Task name, one of GET /api/experiments/tasks.")
    controller: Name | None = Field(
        None,
        description=(
            f"Controller name, one of GET /api/controllers. Omitted: {DEFAULT_CONTROLLER}, except that the"
            " approach and contact-sine tasks then run the report's 1-DOF force-bounding scenario."
        ),
    )
    delay_ms: float = Field(0.0, ge=_DELAY_MIN_MS, le=_DELAY_MAX_MS, description="One-way delay (ms).")
    gains: Gains = Field(default_factory=dict, description="Gains, within the controller's schema.")
    seed: int = Field(0, ge=0, le=2**32 - 1)
    duration_s: float | None = Field(None, gt=0.0, le=MAX_DURATION_S, description="Simulated duration (s).")
    camera: ExperimentCamera | None = Field(
        None, description="The robot-held scope during the run (python -m console experiment --camera ...)."
    )
    mode: Literal["direct", "supervisory"] | None = Field(
        None,
        description="press-points: a move-and-wait operator through the controller (direct, the default) or"
        " one supervisory plan the slave runs; the other tasks are direct.",
    )

    def runner_params(self) -> dict[str, Any]:
        """The runner's keyword arguments: the camera goes in as a patch of the live config's camera."""
        params = self.model_dump(exclude_none=True)
        camera = params.pop("camera", None)
        if camera:
            params["config_patch"] = {"camera": camera}
        return params


ExperimentStatus = Literal["queued", "running", "done", "failed", "cancelled"]


class ExperimentPublic(Outgoing):
    id: str
    status: ExperimentStatus
    progress: float = Field(ge=0.0, le=1.0)
    params: dict[str, Any]
    created_s: float = Field(description="Wall-clock time of submission (Unix s).")
    started_s: float | None = None
    finished_s: float | None = None
    metrics: dict[str, Any] | None = None
    error: str | None = None


class ExperimentsPublic(Outgoing):
    data: list[ExperimentPublic] = Field(description="Newest first.")
    count: int


class TasksPublic(Outgoing):
    data: list[str]
    count: int


# -- maps ----------------------------------------------------------------------------------------------
#: An axis: a list of numbers, or a range ``START:STOP:STEP`` (inclusive) / ``START:STOP:logN``.
Axis = Annotated[list[float], Field(min_length=1, max_length=2001)] | Annotated[str, Field(max_length=64)]


class MapCreate(Incoming):
    """A stability map's grid (``python -m console map``): every cell the 1-DOF approach-and-contact task. The
    grid of a map that did not finish resumes it (same id, the cells it has kept)."""

    controllers: Annotated[list[Name], Field(min_length=1, max_length=16)] = Field(
        description="Controller names (GET /api/controllers)."
    )
    delay_ms: Axis = Field(description="One-way delays (ms), both directions, within [0, 2000].")
    stiffness_n_per_m: Axis = Field(description="Tissue stiffnesses (N/m).")
    gains: Annotated[dict[Name, Axis], Field(max_length=8)] = Field(
        default_factory=dict, description="Gain axes: a gain name of some controller of the map, its values."
    )
    duration_s: float = Field(4.0, ge=0.5, le=120.0, description="Length of each cell's run (s).")
    force: bool = Field(False, description="Run a grid larger than the size limit (500,000 cells).")


MapStatus = Literal["queued", "running", "done", "failed", "cancelled", "stopped"]


class MapPublic(Outgoing):
    id: str
    status: MapStatus = Field(description="stopped: an earlier server's run that did not finish.")
    progress: float = Field(ge=0.0, le=1.0, description="Cells done over cells in the grid.")
    cells_done: int
    cells_total: int
    grid: dict[str, Any]
    force: bool = False
    created_s: float | None = None
    started_s: float | None = None
    finished_s: float | None = None
    error: str | None = None
    resumed: bool = Field(False, description="This run completes an earlier one of the same grid (same id).")
    summary: dict[str, Any] | None = Field(None, description="When done: time, cells/s, disagreements.")
    plot_url: str | None = None
    data_url: str | None = Field(None, description="The Zarr store, zipped (xarray.open_zarr opens it).")


class MapsPublic(Outgoing):
    data: list[MapPublic] = Field(description="Newest first.")
    count: int


# -- misc ----------------------------------------------------------------------------------------------
class HealthPublic(Outgoing):
    status: Literal["ok", "fault", "stale", "down"] = Field(
        "ok",
        description="ok; fault: a tick raised and the robot holds until a reset; stale: the loop has "
        "published no snapshot for over 500 ms (stalled or frozen); down: no loop process.",
    )
    version: str
    loop_alive: bool
    fault: str | None = Field(None, description="What raised, when status is fault.")
    snapshot_age_ms: float | None = Field(None, description="Age of the loop's latest snapshot (ms).")


class Message(Outgoing):
    detail: Any


# -- reconstructions -------------------------------------------------------------------------------------
Matrix3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]
Matrix4 = Annotated[list[Vec4], Field(min_length=4, max_length=4)]
ReconstructionMethod = Literal["sgbm", "report"]
CorrelationMeasure = Literal["report", "zncc"]
#: The scope holder's pivot limit (console.vision.ScopeHolder): beyond it the joints are refused.
MAX_PIVOT_RAD = math.radians(45.0)
#: Largest side of a synthetic scene (px): rendering is ~1 s per 80 k pixels on two cores.
SYNTHETIC_MAX_SIDE_PX = 640


class MotionIn(Incoming):
    """Camera motion ``X2 = R X1 + t`` (camera 1 to camera 2, metres), e.g. from the scope holder."""

    R: Matrix3 = Field(description="Rotation R_cam2_cam1, 3x3 (rows).")
    t_m: Vec3 = Field(description="Translation t_cam2_cam1 (m): camera 1's origin seen from camera 2.")


class IntrinsicsIn(Incoming):
    """A calibrated camera: ``{"K": 3x3, "width": W, "height": H}`` (pixels, no skew)."""

    K: Matrix3
    width: int = Field(ge=1)
    height: int = Field(ge=1)
    fov_radius_px: float | None = Field(None, gt=0.0, description="Radius of the circular field of view.")


class ScopeJointsIn(Incoming):
    """Joints of the 4-DOF scope holder (pivots about the fulcrum, insertion, roll)."""

    pan_rad: float = Field(0.0, ge=-MAX_PIVOT_RAD, le=MAX_PIVOT_RAD)
    tilt_rad: float = Field(0.0, ge=-MAX_PIVOT_RAD, le=MAX_PIVOT_RAD)
    insertion_m: float = Field(0.08, ge=0.0, le=0.30, description="Lens past the fulcrum (m).")
    roll_rad: float = Field(0.0, ge=-math.pi, le=math.pi)


class PoseIn(Incoming):
    """Camera 1's pose in the fulcrum frame, given directly or by the scope holder's joints."""

    T_fulcrum_cam: Matrix4 | None = Field(None, description="4x4 rigid pose (m), camera to fulcrum.")
    scope_joints: ScopeJointsIn | None = None
    lens_angle_deg: float = Field(0.0, ge=0.0, le=90.0, description="Scope angulation (with scope_joints).")

    @model_validator(mode="after")
    def _one_pose(self) -> PoseIn:
        if (self.T_fulcrum_cam is None) == (self.scope_joints is None):
            raise ValueError("give exactly one of T_fulcrum_cam (4x4) and scope_joints")
        return self


class SyntheticSceneIn(Incoming):
    seed: int = Field(0, ge=0, le=2**32 - 1, description="Scene seed (deterministic).")
    size: Annotated[list[int], Field(min_length=2, max_length=2)] = Field(
        [640, 480], description=f"Image [width, height] (px), each 64..{SYNTHETIC_MAX_SIDE_PX}."
    )
    baseline_m: float = Field(0.010, ge=0.002, le=0.030, description="How far the lens moves (m).")
    scene: Literal["tissue", "generated"] = Field(
        "tissue",
        description="tissue: the slave's current tissue, seen from the scope's default pose (the surface "
        "lands on it); generated: an organ drawn from the seed, 60-110 mm beyond a lens 120 mm in.",
    )

    @model_validator(mode="after")
    def _check_size(self) -> SyntheticSceneIn:
        if not all(64 <= s <= SYNTHETIC_MAX_SIDE_PX for s in self.size):
            raise ValueError(f"size must be [width, height] with each side in 64..{SYNTHETIC_MAX_SIDE_PX} px")
        return self


class ReconstructionCreate(Incoming):
    """A synthetic scene seen by the robot-held scope (the JSON form of ``POST /api/reconstructions``)."""

    synthetic: SyntheticSceneIn
    method: ReconstructionMethod = Field("sgbm", description="sgbm (dense, calibrated) or report (ch. 7).")
    measure: CorrelationMeasure = Field("report", description="Correlation of the report method.")
    use_as_tissue: bool = Field(False, description="Make the surface the tissue the slave touches.")


#: Largest joint step of a reconstruction from the live scope: a few degrees or millimetres, as a scope
#: holder nudges the view (the pair must still overlap).
MAX_SCOPE_STEP_RAD = math.radians(10.0)
MAX_SCOPE_STEP_M = 0.010
#: The lens moves at least and at most this far between the two views (m), as a synthetic scene's.
SCOPE_BASELINE_RANGE_M = (0.002, 0.030)


class ScopeStepIn(Incoming):
    """How the camera arm's joints differ between the second view and the first (the arm's joints now)."""

    pan_rad: float = Field(
        math.radians(5.0), ge=-MAX_SCOPE_STEP_RAD, le=MAX_SCOPE_STEP_RAD,
        description="Pan step, within +-10 degrees (default 5 degrees: the lens moves ~5 mm).",
    )  # fmt: skip
    tilt_rad: float = Field(0.0, ge=-MAX_SCOPE_STEP_RAD, le=MAX_SCOPE_STEP_RAD, description="Tilt step.")
    insertion_m: float = Field(0.0, ge=-MAX_SCOPE_STEP_M, le=MAX_SCOPE_STEP_M, description="Insertion step.")
    roll_rad: float = Field(0.0, ge=-MAX_SCOPE_STEP_RAD, le=MAX_SCOPE_STEP_RAD, description="Roll step.")


class ScopeReconstructionCreate(Incoming):
    """``POST /api/camera/reconstruct``: two views of the live tissue by the camera arm's scope, the second
    after a small known joint step; every field optional."""

    step: ScopeStepIn = Field(default_factory=ScopeStepIn)
    size: Annotated[list[int], Field(min_length=2, max_length=2)] = Field(
        [320, 256], description=f"Image [width, height] (px), each 64..{SYNTHETIC_MAX_SIDE_PX}."
    )
    seed: int = Field(0, ge=0, le=2**32 - 1, description="Sensor noise seed (deterministic).")
    method: ReconstructionMethod = Field("sgbm", description="sgbm (dense, calibrated) or report (ch. 7).")
    measure: CorrelationMeasure = Field("report", description="Correlation of the report method.")
    use_as_tissue: bool = Field(False, description="Make the surface the tissue the slave touches.")
    move_arm: bool = Field(
        True, description="The arm steps to the second view and back, the second view taken at the joints "
        "it reached (the fixed and clutch modes; an operator's under the lease). False: the arm stays, the "
        "second view rendered at the pose the step would give.",
    )  # fmt: skip

    @model_validator(mode="after")
    def _check_size(self) -> ScopeReconstructionCreate:
        if not all(64 <= s <= SYNTHETIC_MAX_SIDE_PX for s in self.size):
            raise ValueError(f"size must be [width, height] with each side in 64..{SYNTHETIC_MAX_SIDE_PX} px")
        return self


ReconstructionStatus = Literal["queued", "running", "done", "failed"]


class ReconstructionPublic(Outgoing):
    id: str
    status: ReconstructionStatus
    progress: float = Field(ge=0.0, le=1.0)
    stage: str | None = Field(None, description="What the worker is doing (or did last).")
    source: Literal["upload", "synthetic", "scope"]
    params: dict[str, Any] = Field(description="The request, without the image bytes.")
    created_s: float = Field(description="Wall-clock time of submission (Unix s).")
    started_s: float | None = None
    finished_s: float | None = None
    stats: dict[str, Any] | None = Field(
        None, description="Method, scale source, density, timing_s, depth statistics (when done)."
    )
    mesh: dict[str, Any] | None = Field(None, description="vertices, triangles, frame, url (when done).")
    depth: dict[str, Any] | None = Field(None, description="shape, url of the depth map (when done).")
    pose: dict[str, Any] | None = Field(None, description="Camera 1 in the fulcrum frame and its source.")
    scene: dict[str, Any] | None = Field(None, description="Shown in the 3D scene? (when done).")
    tissue: dict[str, Any] | None = Field(None, description="Made the slave's tissue? (when asked).")
    error: str | None = None


class ReconstructionsPublic(Outgoing):
    data: list[ReconstructionPublic] = Field(description="Newest first.")
    count: int


# -- access --------------------------------------------------------------------------------------------
class WhoAmI(Outgoing):
    user: str
    role: str = Field(description="observer, operator or instructor.")
    via: str


class LeasePublicAnswer(Outgoing):
    held: bool
    holder: dict[str, Any] | None = Field(description="user, role, via, since_unix_s; null: nobody.")


class LeaseTake(Incoming):
    take_over: bool = Field(False, description="Take the lease from its holder (instructors).")
    to: str | None = Field(
        None, min_length=1, max_length=64,
        description="Give the lease to this user of the users file instead (instructors): an operator or "
        "an instructor; whoever holds it loses it and the robot holds until the new holder enables it.",
    )  # fmt: skip
    via: str = Field(
        "rest", pattern=r"^(rest|browser #[0-9]{1,9})$",
        description="The grantee's channel: rest (a script, which renews it by POST within 10 s), or one "
        "of their browsers as GET /api/lease and the events name it (browser #N).",
    )  # fmt: skip


class EventPublic(Outgoing):
    seq: int = Field(description="Sequence number: poll with since = the last one seen.")
    time_s: float
    kind: str
    message: str
    values: dict[str, Any] = Field(default_factory=dict)
    severity: str


class EventsPublic(Outgoing):
    events: list[EventPublic]
    total: int = Field(description="Events ever logged.")
    dropped: int = Field(description="Events pushed out of the kept 256.")


class SessionCreate(BaseModel):
    """A sign-in: a user and passphrase, or a token (the viewer's form adds ``next``)."""

    model_config = ConfigDict(extra="ignore")
    user: str | None = Field(None, max_length=64)
    passphrase: str | None = Field(None, max_length=1024)
    token: str | None = Field(None, max_length=256)
    next: str | None = Field(None, max_length=2048)
