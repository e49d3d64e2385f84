"""Commands to the loop: the only way anything outside the loop process changes its state.

GUI callbacks and REST handlers build one of these and hand it to :class:`console.sim.client.LoopClient`.
They are small frozen dataclasses so they pickle cheaply across the process boundary.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class PatchConfig:
    """Partial update of the live config (same shape as ``LiveConfig.to_json()``)."""

    patch: dict[str, Any]


@dataclass(frozen=True)
class SetMasterTarget:
    """The operator's intended master handle pose, in the master base frame (metres, wxyz)."""

    position_m: tuple[float, float, float]
    wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    gripper: float | None = None  # 0 closed .. 1 open
    #: Refused (an error to the sender) while the e-stop is latched: a script is told that nothing moves.
    #: The viewer's drags are not: the hand on the master moves whatever the slave does.
    refuse_in_estop: bool = False


@dataclass(frozen=True)
class SubmitPlan:
    """A supervisory plan (``POST /api/plans``): waypoints as JSON objects (``position_m`` in the fulcrum
    frame, ``speed_m_s``, optional ``press_n``, ``hold_s``, ``tolerance_m``); checked whole before it is
    queued, refused with the offending waypoint's index."""

    waypoints: Any


@dataclass(frozen=True)
class AbortPlan:
    """Abort a plan: it acts on the slave after the forward delay (a press releases first)."""

    plan_id: int


@dataclass(frozen=True)
class ReadPlan:
    """A plan's state (``GET /api/plans/{id}``); None: the latest."""

    plan_id: int | None = None


@dataclass(frozen=True)
class SetCamera:
    """A partial update of the camera (``PATCH /api/camera``): the live config's ``camera`` fields (``mode``,
    ``lens_angle_deg``, ``fov_deg``, ``video_latency_ms``, ``look_at_m``, ``mapping_frame``,
    ``follow_dead_zone_deg``), a ``joints`` target for the camera arm and the camera ``pedal``; applied
    whole or not at all. An empty patch reads the camera. A joint target, a look-at and the pedal are
    refused while the e-stop is latched."""

    patch: dict[str, Any]


@dataclass(frozen=True)
class LookAtRay:
    """Look at where a ray (fulcrum frame: an origin in m and a direction) first meets the tissue: the
    camera goes to the look_at mode with that point (a click on the tissue in a browser)."""

    origin_m: tuple[float, float, float]
    direction: tuple[float, float, float]


@dataclass(frozen=True)
class TissueHit:
    """Where a ray (fulcrum frame: an origin in m and a direction) first meets the loop's own tissue, and the
    surface's outward unit normal there: ``{"point_m", "normal"}``; changes nothing (a browser picking a
    waypoint on a tissue it cannot intersect itself, e.g. a reconstructed mesh)."""

    origin_m: tuple[float, float, float]
    direction: tuple[float, float, float]


@dataclass(frozen=True)
class Clutch:
    """Press (``engaged=False``: slave holds, master moves freely) or release (re-engage without a jump)."""

    engaged: bool


@dataclass(frozen=True)
class EStop:
    reason: str = "e-stop pressed"


@dataclass(frozen=True)
class Reset:
    """Clear a latched e-stop (when its cause is gone) and return the robot to its home pose."""

    home: bool = True


@dataclass(frozen=True)
class Enable:
    """Re-enable motion after a link loss or a hold (re-aligning the master-slave offset)."""


@dataclass(frozen=True)
class SetTissueMesh:
    """Replace the tissue surface by a triangle mesh in the fulcrum frame (e.g. a reconstruction)."""

    vertices_m: Any
    faces: Any
    name: str = "mesh"


@dataclass(frozen=True)
class RestoreDefaultTissue:
    """Make the world's default tissue (``console.sim.world.default_surface``) the tissue again.

    A reset does not: it homes the robot and clears an e-stop, and leaves the environment as it was set
    (a reconstructed tissue stays until this command, or until another tissue replaces it)."""


@dataclass(frozen=True)
class Request:
    """A command that wants a reply: the loop answers ``(request_id, ok, payload)``."""

    request_id: int
    command: Any = field(default=None)


@dataclass(frozen=True)
class Signed:
    """``command`` from ``actor`` (a :class:`console.auth.roles.Actor`): the loop checks the actor's role
    and the control lease before it applies it (:mod:`console.sim.lease`), and records who did it."""

    actor: Any
    command: Any


@dataclass(frozen=True)
class TakeLease:
    """Take (or renew) the control lease for the signing actor; ``take_over`` (instructors) takes it from
    whoever holds it."""

    take_over: bool = False


@dataclass(frozen=True)
class GrantLease:
    """Give the control lease to someone (instructors): ``user`` with ``role`` (an operator or above)
    through ``via`` (``rest``, or a browser as ``browser #N``, ``client`` N). Its holder, if any, loses it
    and the robot holds until the new holder enables it; the new holder renews it as a taker does."""

    user: str
    role: str
    via: str = "rest"
    client: int | None = None


@dataclass(frozen=True)
class ReleaseLease:
    """Give the control lease back (its holder, or an instructor; ``reason`` for the record)."""

    reason: str = "released"


@dataclass(frozen=True)
class Note:
    """Record something the loop did not see happen (a sign-in) in its events, with who did it."""

    message: str


@dataclass(frozen=True)
class ReadEvents:
    """The events after sequence number ``since`` (``GET /api/events``)."""

    since: int = -1


@dataclass(frozen=True)
class SetTissueScene:
    """A partial update of the tissue (``PATCH /api/tissue``): a palpation ``scene`` (with ``seed`` for
    ``random``) or custom ``inclusions``, the layer's ``stiffness_n_per_m``, and ``reveal`` to show a hidden
    scene's inclusions; applied whole or not at all. An empty patch reads the tissue."""

    patch: dict[str, Any]


@dataclass(frozen=True)
class ReadTactileMap:
    """The stiffness map the palpation built so far (``GET /api/tactile/map``)."""
