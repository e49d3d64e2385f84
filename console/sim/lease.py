"""Who may command the world: each signed command's role, the control lease, and the audit trail.

A :class:`~console.sim.commands.Signed` command names its actor (user, role, through what). Before the world
applies it, :func:`authorize` checks two things:

- the role the command needs (:func:`needs`): ``observer`` for reading and the e-stop (allowed to everyone
  signed in, always), ``operator`` for moving the master and the camera, clutching, enabling and resetting,
  and for tuning the controller when the live config's ``operators_may_tune`` allows, ``instructor`` for
  everything else (configuration, safety bounds, the tissue, the camera's optics, taking the lease over);
- the control lease, for commands that move something: at most one actor drives at a time, the one that
  took the lease (a user through one browser, or through REST). Anyone else is refused with who holds it.
  While nobody holds it an instructor may move the robot without it (the console's own token is the
  instructor's, so a one-token script keeps working); an operator must take it first.

The lease is renewed by taking it again (the console does so each second for a browser that holds it); it
ends on release, when its browser leaves, or :data:`LEASE_TIMEOUT_S` after its last renewal. Then the robot
holds where it is (the mapping frozen, no drift, no jump) until the next holder enables it.

Every accepted command that changes or moves something is recorded as an ``audit`` event with who did it
(the events go to the session recording and ``GET /api/events``); a stream of master targets is one event
when it starts (:data:`STREAM_GAP_S`), not one per sample.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from console.auth.roles import Actor, at_least
from console.safety.events import Event
from console.sim import commands as cmd

#: A lease not renewed for this long ends (s of wall-clock time).
LEASE_TIMEOUT_S = 10.0
#: Master targets from one actor closer together than this are one stream, audited once.
STREAM_GAP_S = 2.0
#: Camera fields that move the scope (the operator's, under the lease) and those that set it up.
CAMERA_MOTION = frozenset({"joints", "pedal", "mode", "look_at_m", "mapping_frame", "follow_dead_zone_deg"})
#: Config fields an operator may change when ``operators_may_tune`` is on.
TUNING = frozenset({"controller", "gains", "tdpa"})
#: Config fields that choose how the operator drives (an operator's, under the lease).
OPERATING = frozenset({"mode", "predictive_display"})
#: Commands everyone signed in may send: reads, notes, the e-stop, leaving the lease.
_READS = (
    cmd.EStop, cmd.Note, cmd.ReadEvents, cmd.ReleaseLease, cmd.ReadPlan, cmd.ReadTactileMap, cmd.TissueHit,
)  # fmt: skip
_MOTION = (cmd.SetMasterTarget, cmd.Clutch, cmd.Enable, cmd.Reset, cmd.LookAtRay, cmd.SubmitPlan)


class AccessDenied(PermissionError):
    """The actor's role may not do this (HTTP 403): ``extra`` names the role needed."""

    def __init__(self, needed: str, message: str):
        super().__init__(message)
        self.extra = {"role_needed": needed}


class LeaseRequired(RuntimeError):
    """Someone else holds the control lease, or nobody does (HTTP 409): ``extra`` names the holder."""

    def __init__(self, holder: dict | None, message: str):
        super().__init__(message)
        self.extra = {"holder": holder}


@dataclass
class Lease:
    holder: Actor
    since_unix_s: float
    renewed_s: float  # time.monotonic()

    def to_json(self) -> dict:
        return {**self.holder.to_json(), "since_unix_s": self.since_unix_s}


def needs(w, command) -> tuple[str, bool]:
    """``(role, lease)``: the role ``command`` needs, and whether it needs the control lease."""
    if isinstance(command, _READS):
        return "observer", False
    if isinstance(command, cmd.AbortPlan):
        return "operator", False  # stopping a plan needs no lease, as a stop never does
    if isinstance(command, cmd.TakeLease):
        return ("instructor" if command.take_over else "operator"), False
    if isinstance(command, _MOTION):
        return "operator", True
    if isinstance(command, cmd.SetCamera):
        fields = set(command.patch) if isinstance(command.patch, dict) else {"?"}
        if not fields:
            return "observer", False
        if fields <= CAMERA_MOTION:
            return "operator", True
        return "instructor", False
    if isinstance(command, cmd.SetTissueScene):  # the tissue is the instructor's
        fields = set(command.patch) if isinstance(command.patch, dict) else {"?"}
        return ("instructor", False) if fields else ("observer", False)
    if isinstance(command, cmd.PatchConfig):
        return _config_needs(w, command)
    return "instructor", False  # everything else: GrantLease, the tissue's mesh, ...


def _config_needs(w, command: cmd.PatchConfig) -> tuple[str, bool]:
    fields = set(command.patch) if isinstance(command.patch, dict) else {"?"}
    if not fields:
        return "observer", False  # a read
    tuning = TUNING if getattr(w.config, "operators_may_tune", False) else frozenset()
    if fields <= tuning | OPERATING:
        return "operator", True
    return "instructor", False


def authorize(w, actor: Actor, command) -> None:
    """Raise :class:`AccessDenied` or :class:`LeaseRequired` unless ``actor`` may send ``command`` now."""
    role, lease = needs(w, command)
    if not at_least(actor.role, role):
        what = type(command).__name__
        raise AccessDenied(role, f"{what} needs the {role} role; {actor.user} is {actor.role}")
    expire(w)
    if isinstance(command, cmd.PatchConfig) and at_least(actor.role, "instructor"):
        lease = False  # the instructor's configuration needs no lease
    if lease:
        held = w.lease
        if held is None:
            if at_least(actor.role, "instructor"):
                return  # the instructor supervises: a free lease does not stop them (one-token setups)
            raise LeaseRequired(None, "nobody holds the control lease: take it first (POST /api/lease)")
        if not actor.same_holder(held.holder):
            raise LeaseRequired(held.to_json(), f"the control lease is held by {held.holder}")


def handle(w, actor: Actor, command):
    """Apply a signed command: authorized, applied by the world, then recorded with who did it."""
    if isinstance(command, cmd.Signed):
        raise ValueError("a signed command inside a signed command")
    authorize(w, actor, command)
    if isinstance(command, cmd.TakeLease):
        return take(w, actor, command.take_over)
    if isinstance(command, cmd.GrantLease):
        return grant(w, actor, Actor(command.user, command.role, command.via, command.client))
    if isinstance(command, cmd.ReleaseLease):
        return release(w, actor, command.reason)
    if isinstance(command, cmd.Note):
        audit(w, actor, command.message[:200], {})
        return {"noted": True}
    if isinstance(command, cmd.ReadEvents):
        return events_since(w, command.since)
    out = w.handle(command)
    _audit_command(w, actor, command)
    return out


def take(w, actor: Actor, take_over: bool = False) -> dict:
    """Take or renew the lease; an instructor's ``take_over`` takes it from its holder."""
    held = w.lease
    if held is not None and not take_over and not actor.same_holder(held.holder):
        raise LeaseRequired(held.to_json(), f"the control lease is held by {held.holder}")
    return _hand_over(w, actor, actor, lambda previous: (
        f"took the control lease over from {previous}" if previous is not None else "took the control lease"
    ))  # fmt: skip


def grant(w, actor: Actor, to: Actor) -> dict:
    """An instructor gives the lease to ``to`` (an operator or above), from whoever holds it: the robot
    holds until the new holder enables it. ValueError for a grantee who may not drive."""
    if not at_least(to.role, "operator"):
        raise ValueError(f"{to.user} is {to.role}: the control lease is for an operator or an instructor")
    if not to.user.strip() or len(to.user) > 64 or len(to.via) > 64:
        raise ValueError("a grantee needs a user and a channel of at most 64 characters")
    return _hand_over(w, actor, to, lambda previous: (
        f"gave the control lease to {to}" + (f" (from {previous})" if previous is not None else "")
    ))  # fmt: skip


def _hand_over(w, actor: Actor, to: Actor, describe) -> dict:
    """The lease to ``to`` (renewed if it is theirs already), ``actor`` doing it: a holder who loses it
    leaves the robot holding, and the lease event says ``describe(previous holder or None)``."""
    held = w.lease
    now = time.monotonic()
    if held is not None and to.same_holder(held.holder):
        held.renewed_s = now
        return lease_json(w)
    previous = held.holder if held is not None else None
    if previous is not None:
        _hold(w)
    w.lease = Lease(to, time.time(), now)
    _lease_event(w, actor, describe(previous), previous)
    return lease_json(w)


def release(w, actor: Actor | None, reason: str = "released") -> dict:
    """The lease given back (its holder, an instructor, or the console for ``actor`` None: a browser that
    left, a timeout); the robot holds until the next holder enables it."""
    held = w.lease
    if held is None:
        return lease_json(w)
    if actor is not None and not actor.same_holder(held.holder) and not at_least(actor.role, "instructor"):
        raise LeaseRequired(held.to_json(), f"the control lease is held by {held.holder}, not {actor}")
    w.lease = None
    _hold(w)
    message = f"control lease ended ({reason[:80]}): the robot holds"
    _lease_event(w, actor or held.holder, message, held.holder)
    return lease_json(w)


def release_client(w, client: int, reason: str) -> dict:
    """End the lease of one browser connection (it left), whoever it belongs to."""
    held = w.lease
    if held is not None and held.holder.client == client:
        return release(w, None, reason)
    return lease_json(w)


def expire(w) -> None:
    """End a lease not renewed for :data:`LEASE_TIMEOUT_S`."""
    held = w.lease
    if held is not None and time.monotonic() - held.renewed_s > LEASE_TIMEOUT_S:
        release(w, None, f"not renewed for {LEASE_TIMEOUT_S:g} s")


def lease_json(w) -> dict:
    held = w.lease
    return {"held": held is not None, "holder": None if held is None else held.to_json()}


def events_since(w, since: int) -> dict:
    log = w.events
    first = log.total - len(log.events)  # the sequence number of the oldest event kept
    out = [{"seq": first + i, **e.to_json()} for i, e in enumerate(log.events) if first + i > since]
    return {"events": out, "total": log.total, "dropped": log.dropped}


def audit(w, actor: Actor, message: str, values: dict) -> None:
    w.log(Event(w.t_s, "audit", f"{actor}: {message}", {**actor.to_json(), **values}, "info"))


def _lease_event(w, actor: Actor, message: str, previous: Actor | None) -> None:
    values = {**actor.to_json(), "previous": None if previous is None else previous.to_json()}
    w.log(Event(w.t_s, "lease", f"{actor}: {message}", values, "info"))


def _hold(w) -> None:
    """The robot holds where it is (as after a lost link): frozen mapping, Enable to resume."""
    if not w.holding:
        w.freeze()
        w.holding = True


def _audit_command(w, actor: Actor, command) -> None:
    if isinstance(command, cmd.SetMasterTarget):
        last = w.audit_streams.get(actor)
        now = time.monotonic()
        w.audit_streams[actor] = now
        if last is not None and now - last < STREAM_GAP_S:
            return
        audit(w, actor, "moves the master", {"command": "SetMasterTarget"})
        return
    if isinstance(command, cmd.SetCamera) and not command.patch:
        return  # a read
    name = type(command).__name__
    patch = getattr(command, "patch", None)
    values = {"command": name} | ({"patch": patch} if isinstance(patch, dict) else {})
    audit(w, actor, _describe(name, patch), values)


def _describe(name: str, patch) -> str:
    if isinstance(patch, dict):
        return f"{name} {', '.join(sorted(patch))}"[:160]
    return name
