"""Who is calling and who drives: ``/api/whoami``, ``/api/lease``, ``/api/events`` and ``/api/session``.

``POST /api/session`` signs in (a user and passphrase, or a token) and answers a session token for
``Authorization: Bearer``; sent from the viewer's sign-in form it also sets the page's session cookie and
sends the browser back to the console (:mod:`console.ui.signin_gate`).
"""

from __future__ import annotations

from typing import Any
from urllib.parse import urlsplit

from fastapi import APIRouter, Query, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from console.api.deps import LoopDep
from console.api.schemas import EventsPublic, LeasePublicAnswer, LeaseTake, SessionCreate, WhoAmI
from console.api.snapshots import ask_async
from console.auth.signin import TOKEN_USER, SignInRefused
from console.sim.commands import GrantLease, ReadEvents, ReleaseLease, TakeLease

router = APIRouter(tags=["access"])
#: Signing in needs no token (it is how one gets a session's): mounted without the token check.
public_router = APIRouter(tags=["access"])

_LEASE: dict[int | str, dict[str, Any]] = {
    409: {"description": "Somebody else holds the control lease (the answer names them)."},
    403: {"description": "The role may not (taking it over is the instructor's)."},
}


@router.get("/whoami", response_model=WhoAmI, summary="Who this token stands for")
async def whoami(request: Request) -> dict:
    actor = request.state.actor
    return {"user": actor.user, "role": actor.role, "via": actor.via}


@router.get("/lease", response_model=LeasePublicAnswer, summary="Who holds the control lease")
async def read_lease(loop: LoopDep) -> dict:
    snap = loop.snapshot()
    holder = snap.get("lease")
    return {"held": holder is not None, "holder": holder}


@router.post("/lease", response_model=LeasePublicAnswer, responses=_LEASE, summary="Take or renew the lease")
async def take_lease(request: Request, loop: LoopDep, body: LeaseTake | None = None) -> dict:
    """Take the control lease (or renew it: a REST holder renews within 10 s, or the lease ends and the
    robot holds). ``take_over`` (instructors) takes it from whoever holds it; both are told (the lease
    event in ``GET /api/events``, the browser's panel). ``to`` (instructors) gives it to a user of the
    users file through ``via`` instead."""
    if body is not None and body.to is not None:
        return await ask_async(loop, _grant(request, body.to, body.via))
    return await ask_async(loop, TakeLease(take_over=bool(body and body.take_over)))


def _grant(request: Request, user: str, via: str) -> GrantLease:
    """The grant of the lease to ``user`` (their role from the users file), or a 422 naming ``to``."""
    auth = request.app.state.auth
    found = auth.users.get(user)
    role = "instructor" if user == TOKEN_USER else (found.role if found is not None else None)
    if role is None:
        raise RequestValidationError(
            [{"type": "value_error", "loc": ["body", "to"], "msg": f"no user {user!r} in the users file",
              "input": user}]
        )  # fmt: skip
    client = int(via.removeprefix("browser #")) if via.startswith("browser #") else None
    return GrantLease(user, role, via, client)


@router.delete("/lease", response_model=LeasePublicAnswer, responses=_LEASE, summary="Give the lease back")
async def release_lease(loop: LoopDep) -> dict:
    """Release the lease (its holder, or an instructor); the robot holds until the next holder enables."""
    return await ask_async(loop, ReleaseLease("released over REST"))


@router.get("/events", response_model=EventsPublic, summary="Safety and audit events since a sequence number")
async def events(
    request: Request, loop: LoopDep, since: int = Query(-1, ge=-1, description="Events after this seq")
) -> dict:
    """The loop's recent events (the last 256 are kept) with a sequence number each: the safety layer's,
    the lease's and the audit trail's (who changed or moved what). Poll with ``since`` = the last seq seen."""
    unknown = sorted(set(request.query_params) - {"since"})
    if unknown:
        raise RequestValidationError(
            [{"type": "extra_forbidden", "loc": ["query", unknown[0]], "msg": "unknown query parameter",
              "input": request.query_params[unknown[0]]}]
        )  # fmt: skip
    return await ask_async(loop, ReadEvents(since))


@public_router.post(
    "/session",
    summary="Sign in",
    responses={
        401: {"description": "Wrong user, passphrase or token."},
        422: {"description": "Not JSON (or a form) with user and passphrase, or a token."},
        429: {"description": "Too many failed sign-ins from this address for this user: wait Retry-After s."},
    },
)
async def sign_in(request: Request) -> Any:
    """JSON ``{"user", "passphrase"}`` or ``{"token"}``: a session token (``Authorization: Bearer``) for
    12 hours. The viewer's sign-in form posts the same fields form-encoded, with ``next`` (the console's
    page): the answer then sets the session cookie and sends the browser there. Failed sign-ins are
    counted per address and user and slowed down (429 with ``Retry-After``), and logged."""
    form = request.headers.get("content-type", "").startswith("application/x-www-form-urlencoded")
    raw = dict(await request.form()) if form else await _json(request)
    try:
        body = SessionCreate.model_validate({k: v for k, v in raw.items() if k in SessionCreate.model_fields})
    except ValidationError as exc:  # in FastAPI's shape, as every other 422: the location under "body"
        raise RequestValidationError(
            [{**e, "loc": ("body", *e["loc"])} for e in exc.errors(include_url=False)]
        ) from None
    if not form and not body.token and (not body.user or body.passphrase is None):
        # JSON that is no sign-in at all (the form's empty fields are a failed sign-in its page shows)
        raise RequestValidationError(
            [{"type": "missing", "loc": ["body"], "msg": "send a user and passphrase, or a token"}]
        )
    auth = request.app.state.auth
    address = request.client.host if request.client else "?"
    try:  # a passphrase's scrypt takes tens of ms: off the event loop, which serves the e-stop too
        session_id, actor = await run_in_threadpool(
            auth.sign_in, address, user=body.user, passphrase=body.passphrase, token=body.token
        )
    except SignInRefused as exc:
        code = status.HTTP_429_TOO_MANY_REQUESTS if exc.retry_after_s > 0 else status.HTTP_401_UNAUTHORIZED
        headers = (
            {"Retry-After": str(max(int(exc.retry_after_s + 0.999), 1))} if exc.retry_after_s > 0 else {}
        )
        if form and body.next:
            target = _with_error(_safe_next(body.next, request), exc.reason)
            return RedirectResponse(target, status.HTTP_303_SEE_OTHER, headers)
        return JSONResponse({"detail": exc.reason}, code, headers)
    answer = {"token": session_id, "user": actor.user, "role": actor.role}
    if form and body.next:
        response: Any = RedirectResponse(_safe_next(body.next, request), status.HTTP_303_SEE_OTHER)
    else:
        response = JSONResponse(answer)
    gate = getattr(request.app.state, "signin_gate", None)
    if gate is not None:
        response.set_cookie(**gate.cookie(session_id, secure=_https(request)))
    return response


@router.delete("/session", summary="Sign out")
async def sign_out(request: Request) -> dict:
    """End the session whose token this request carries (a REST user token or the console's stays valid)."""
    _scheme, _, token = request.headers.get("authorization", "").partition(" ")
    request.app.state.auth.sign_out(token.strip())
    return {"signed_out": True}


async def _json(request: Request) -> dict:
    try:
        data = await request.json()
    except ValueError:
        data = None
    if not isinstance(data, dict):
        raise RequestValidationError(
            [{"type": "model_attributes_type", "loc": ["body"], "msg": "the body must be a JSON object"}]
        )
    return data


def _safe_next(next_url: str, request: Request) -> str:
    """Where the form sends the browser: an http(s) URL on this host (the console's page; the cookie is the
    host's, whatever the port), never elsewhere."""
    parts = urlsplit(next_url)
    ok = parts.scheme in ("http", "https") and parts.hostname == request.url.hostname
    return next_url if ok else "/"


def _with_error(base: str, reason: str) -> str:
    from urllib.parse import quote

    return f"{base}{'&' if '?' in base else '?'}signin_error={quote(reason[:120])}"


def _https(request: Request) -> bool:
    return request.url.scheme == "https" or request.headers.get("x-forwarded-proto") == "https"
