"""What handlers may depend on: the loop client, the experiment jobs, the controller registry, the token.

Everything lives on ``app.state`` (set by :func:`console.api.app.create_app`), never in module globals, so
two apps in one process (tests) never share anything. Handlers declare what they need with the
``Annotated`` aliases below.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Mapping
from typing import Annotated, Any, Protocol

from fastapi import Depends, HTTPException, Request, Security, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from console.api.access import SignedLoop
from console.api.experiments import ExperimentManager
from console.api.snapshots import SnapshotEncoder

#: Paths under ``/api/`` anyone may read: liveness probes must not need a secret.
PUBLIC_API_PATHS = frozenset({"/api/health"})

TOKEN_ENV = "CONSOLE_TOKEN"


class Loop(Protocol):
    """What the API needs of the loop: :class:`console.sim.client.LoopClient` or a test double."""

    def snapshot(self) -> dict: ...

    def send(self, command: Any) -> None: ...

    def call(self, command: Any, timeout_s: float = 2.0) -> Any: ...


def resolve_token(environ: Mapping[str, str] | None = None) -> str:
    """The API token: ``CONSOLE_TOKEN`` when set (so scripts can be configured ahead), else a fresh one.

    A generated token is 32 random bytes, URL-safe; the caller prints it beside the URLs.
    """
    env = os.environ if environ is None else environ
    token = env.get(TOKEN_ENV, "").strip()
    return token or secrets.token_urlsafe(32)


def token_matches(header: str | None, token: str) -> bool:
    """Does an ``Authorization`` header carry ``Bearer <token>``? Constant-time in the token."""
    if not header:
        return False
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer":
        return False
    return secrets.compare_digest(given.strip().encode(), token.encode())


def authorization(headers) -> str | None:
    """The first ``Authorization`` value among raw ASGI ``headers`` (as Starlette's ``headers.get`` reads)."""
    for key, value in headers:
        if key == b"authorization":
            return value.decode("latin-1")
    return None


# Dependencies are ``async def`` although they never await: FastAPI runs a plain ``def`` dependency in a
# worker thread, and a dozen thread hops per request cost more than the request itself.

# The bearer scheme is declared for the OpenAPI document (the docs' "Authorize" button); the same check
# runs again here so a router mounted without the middleware is still protected.
_bearer = HTTPBearer(auto_error=False, description="The token printed by `python -m console serve`.")


async def require_token(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)]
) -> None:
    given = None if credentials is None else f"{credentials.scheme} {credentials.credentials}"
    check_token(request, given)


def check_token(request: Request, header: str | None) -> None:
    """401 unless ``header`` (an ``Authorization`` value) carries a token the app knows (the console's, a
    user's or a session's); the actor it stands for is kept on the request."""
    scheme, _, given = (header or "").partition(" ")
    auth = getattr(request.app.state, "auth", None)
    if auth is None:  # a bare app in tests: the console's token alone
        from console.auth.signin import Authenticator

        auth = request.app.state.auth = Authenticator(request.app.state.token)
    actor = auth.by_token(given.strip() if scheme.lower() == "bearer" else None, "rest")
    if actor is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="missing or wrong token",
            headers={"WWW-Authenticate": "Bearer"},
        )
    request.state.actor = actor


def signed_loop(request: Request) -> Loop:
    """The loop as the request's actor talks to it (every command signed), or the bare loop when the
    request carries no actor (a router mounted without the access check, in tests)."""
    actor = getattr(request.state, "actor", None)
    loop = request.app.state.loop
    return loop if actor is None else SignedLoop(loop, actor)


#: The OpenAPI security requirement :data:`Authenticated` declares, for a route that checks the token
#: itself (see ``routes/state.py``).
BEARER_SECURITY: list[dict[str, list[str]]] = [{_bearer.scheme_name: []}]


async def get_loop(request: Request) -> Loop:
    return signed_loop(request)


async def get_experiments(request: Request) -> ExperimentManager:
    return request.app.state.experiments


async def get_controllers(request: Request) -> Mapping[str, Any]:
    """The controller registry (name -> object with ``gains_schema``), loaded on first use."""
    registry = request.app.state.controllers
    if registry is None:
        try:
            from console.sim.liveconfig import controller_specs

            registry = controller_specs()
        except ImportError as exc:
            raise HTTPException(
                status.HTTP_503_SERVICE_UNAVAILABLE, detail=f"controller registry unavailable: {exc}"
            ) from exc
        request.app.state.controllers = registry
    return registry


Authenticated = Depends(require_token)
LoopDep = Annotated[Loop, Depends(get_loop)]
ExperimentsDep = Annotated[ExperimentManager, Depends(get_experiments)]
ControllersDep = Annotated[Mapping[str, Any], Depends(get_controllers)]


async def get_encoder(request: Request) -> SnapshotEncoder:
    return request.app.state.encoder


EncoderDep = Annotated[SnapshotEncoder, Depends(get_encoder)]
