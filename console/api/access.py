"""Who is calling, and what their role lets them call: the REST side of roles and sign-in.

:class:`AccessMiddleware` answers at the ASGI edge, before a body is read: a request under ``/api/``
without a known bearer token (the console's ``CONSOLE_TOKEN``, a user's REST token, or a session's id from
``POST /api/session``) is 401; one whose role is below what the route needs (:func:`route_role`) is 403
with the role needed. The actor is kept on the request (``request.state.actor``), and the loop the
handlers talk to signs every command with it (:class:`SignedLoop`), so the loop checks the control lease
and records who did what (:mod:`console.sim.lease`).
"""

from __future__ import annotations

import json
import re
from typing import Any

from console.auth.roles import Actor, at_least
from console.auth.signin import Authenticator
from console.sim.commands import Signed

#: Routes anyone may call: the liveness probe and signing in.
PUBLIC = frozenset({("GET", "/api/health"), ("HEAD", "/api/health"), ("POST", "/api/session")})

#: ``(method, path pattern, role)``: the role a route needs, first match wins. Reading is the observer's,
#: the e-stop everyone's; routes that go to the loop are checked there again, with the lease.
ROUTES: tuple[tuple[str, str, str], ...] = (
    ("POST", r"/api/estop", "observer"),
    ("DELETE", r"/api/session", "observer"),
    ("DELETE", r"/api/lease", "observer"),  # the loop lets only the holder or an instructor release
    ("POST", r"/api/lease", "operator"),
    ("POST", r"/api/(master/target|clutch|reset|enable)", "operator"),
    ("POST", r"/api/plans", "operator"),  # the loop: under the control lease
    ("POST", r"/api/plans/[^/]+/abort", "operator"),
    ("PATCH", r"/api/camera", "operator"),  # the loop: the optics are the instructor's
    ("PATCH", r"/api/config", "operator"),  # the loop: tuning when allowed, else the instructor's
    ("POST", r"/api/camera/reconstruct", "operator"),
    ("POST", r"/api/experiments", "operator"),
    ("DELETE", r"/api/experiments/[^/]+", "operator"),
    ("POST", r"/api/reconstructions", "operator"),
    ("POST", r"/api/registrations", "operator"),
    ("DELETE", r"/api/registrations/[^/]+", "operator"),
    ("POST", r"/api/maps", "operator"),
    ("DELETE", r"/api/maps/[^/]+", "operator"),
    ("GET", r"/api/(tissue|tactile|tactile/map|tactile/map\.png)", "observer"),
    ("PATCH", r"/api/tissue", "instructor"),  # the palpation scene: the session's set-up
    ("GET", r".*", "observer"),
    ("HEAD", r".*", "observer"),
    # Anything else changes the session's set-up (the tissue, recordings): the instructor's.
    ("*", r".*", "instructor"),
)
_COMPILED = tuple((m, re.compile(f"^{p}$"), r) for m, p, r in ROUTES)


def route_role(method: str, path: str) -> str | None:
    """The role ``method path`` needs (None: public)."""
    if (method, path) in PUBLIC:
        return None
    for m, pattern, role in _COMPILED:
        if (m == "*" or m == method) and pattern.match(path):
            return role
    return "instructor"


def bearer(headers) -> str | None:
    """The token of the first ``Authorization: Bearer`` header among raw ASGI ``headers``."""
    for key, value in headers:
        if key == b"authorization":
            scheme, _, given = value.decode("latin-1").partition(" ")
            return given.strip() if scheme.lower() == "bearer" else None
    return None


class AccessMiddleware:
    """401 and 403 at the edge (see the module); the actor on ``scope["state"]["actor"]``."""

    def __init__(self, app, auth: Authenticator):
        self.app = app
        self.auth = auth

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["path"].startswith("/api/"):
            needed = route_role(scope["method"], scope["path"])
            actor = self.auth.by_token(bearer(scope["headers"]), "rest")
            if needed is not None:
                if actor is None:
                    await _send(send, 401, _UNAUTHORIZED, [(b"www-authenticate", b"Bearer")])
                    return
                if not at_least(actor.role, needed):
                    body = {"detail": f"this needs the {needed} role; {actor.user} is {actor.role}",
                            "role_needed": needed, "role": actor.role}  # fmt: skip
                    await _send(send, 403, json.dumps(body).encode())
                    return
            scope.setdefault("state", {})["actor"] = actor
        await self.app(scope, receive, send)


_UNAUTHORIZED = json.dumps(
    {"detail": "missing or wrong token: send 'Authorization: Bearer <token>' (printed by serve, or a user's "
     "from python -m console users, or a session's from POST /api/session)"}
).encode()  # fmt: skip


async def _send(send, status: int, body: bytes, headers: list | None = None) -> None:
    head = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": head + (headers or [])})
    await send({"type": "http.response.body", "body": body})


class SignedLoop:
    """The loop as one actor talks to it: every command goes as :class:`~console.sim.commands.Signed`."""

    def __init__(self, loop: Any, actor: Actor):
        self._loop = loop
        self.actor = actor

    def snapshot(self) -> dict:
        return self._loop.snapshot()

    def send(self, command: Any) -> None:
        self._loop.send(Signed(self.actor, command))

    def call(self, command: Any, timeout_s: float = 2.0) -> Any:
        return self._loop.call(Signed(self.actor, command), timeout_s=timeout_s)

    def __getattr__(self, name: str) -> Any:
        if name == "call_async":
            inner = self._loop.call_async

            async def call_async(command: Any, timeout_s: float = 2.0) -> Any:
                return await inner(Signed(self.actor, command), timeout_s=timeout_s)

            return call_async
        return getattr(self._loop, name)
