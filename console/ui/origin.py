"""The viewer's websocket handshake gate: a web page from another origin cannot drive the robot.

viser serves its page and its websocket on one port and offers no hook to refuse a connection. Every
browser sends an ``Origin`` header with a websocket handshake, and the viewer's own page has the viewer's
origin, so a handshake whose ``Origin`` is neither the viewer's own (a loopback name, or the address it is
bound to, on the port it listens on) nor in the allow-list is answered 403 before viser sees it: a page on
``http://evil.example`` open in the operator's browser gets no connection. A client that sends no
``Origin`` at all is not a browser; it could send any ``Origin`` it liked, so the gate does not stand in
the way of such tools (sign-in is the page's defence against them).

The gate wraps the ``process_request`` hook that viser hands to ``websockets.asyncio.server.serve``, for
the duration of one :func:`gated_viser_server` call (viser's constructor returns once its socket is bound),
under a lock, so no other server in the process is affected.
"""

from __future__ import annotations

import http
import ipaddress
import sys
import threading
from collections.abc import Callable, Iterable
from urllib.parse import urlsplit

#: Names under which a browser on this machine reaches a loopback-bound viewer.
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
#: Bound addresses that mean "every interface": the origin's host name then has to be a loopback name or
#: in the allow-list.
WILDCARD_HOSTS = frozenset({"0.0.0.0", "::", ""})

_patch_lock = threading.Lock()


def normalize_origin(origin: str) -> str:
    """``scheme://host[:port]`` in lower case, default ports dropped; ValueError for anything else."""
    text = origin.strip()
    parts = urlsplit(text)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise ValueError(f"origin {origin!r} is not of the form http(s)://HOST[:PORT]")
    if parts.path not in ("", "/") or parts.query or parts.fragment or parts.username:
        raise ValueError(f"origin {origin!r} has more than a scheme, host and port")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"origin {origin!r} has a bad port") from None
    host = parts.hostname.lower()
    if ":" in host:
        host = f"[{host}]"
    default = 80 if parts.scheme == "http" else 443
    return f"{parts.scheme}://{host}" + ("" if port in (None, default) else f":{port}")


def is_loopback(host: str) -> bool:
    """True for loopback names and addresses (127.0.0.0/8, ::1, localhost)."""
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class OriginPolicy:
    """Which ``Origin`` values may open the viewer's websocket (see the module docstring)."""

    def __init__(self, bound_host: str, allowed: Iterable[str] = ()):
        self.allowed = frozenset(normalize_origin(o) for o in allowed)
        names = set(LOOPBACK_NAMES)
        if bound_host not in WILDCARD_HOSTS:
            names.add(bound_host.lower())
        self.own_hosts = frozenset(names)
        self.refused = 0

    def permits(self, origin: str | None, local_port: int) -> bool:
        if origin is None:
            return True  # not a browser (see the module docstring)
        try:
            norm = normalize_origin(origin)
        except ValueError:
            return False
        if norm in self.allowed:
            return True
        parts = urlsplit(norm)
        port = parts.port or (80 if parts.scheme == "http" else 443)
        host = (parts.hostname or "").lower()
        return port == local_port and host in self.own_hosts


def _gate(policy: OriginPolicy, inner: Callable | None) -> Callable:
    def process_request(connection, request):
        if request.headers.get("Upgrade", "").lower() == "websocket":
            origin = request.headers.get("Origin")
            local_port = connection.local_address[1]
            if not policy.permits(origin, local_port):
                policy.refused += 1
                print(f"viewer: refused a websocket from origin {origin[:200]!r}", file=sys.stderr)
                return connection.respond(
                    http.HTTPStatus.FORBIDDEN,
                    "origin not allowed: open the console from its own address, or start it with "
                    "--allow-origin\n",
                )
        return inner(connection, request) if inner is not None else None

    return process_request


def _then(first: Callable, inner: Callable | None) -> Callable:
    """A ``process_request`` hook: ``first``'s answer, or ``inner``'s when ``first`` lets the request by."""

    def process_request(connection, request):
        answer = first(connection, request)
        if answer is not None:
            return answer
        return inner(connection, request) if inner is not None else None

    return process_request


def _with_actor(signin, handler: Callable) -> Callable:
    """viser's connection handler with the connection's signed-in actor in ``CURRENT_ACTOR``."""
    from console.ui.signin_gate import CURRENT_ACTOR

    async def handle(connection):
        token = CURRENT_ACTOR.set(signin.actor_of(connection))
        try:
            await handler(connection)
        finally:
            CURRENT_ACTOR.reset(token)

    return handle


def gated_viser_server(policy: OriginPolicy, signin=None, **kwargs):
    """``viser.ViserServer(**kwargs)`` whose websocket handshakes pass :class:`OriginPolicy` first, then
    ``signin`` (a :class:`console.ui.signin_gate.SignInGate`: the page and the websocket need a session),
    whose actor is :data:`console.ui.signin_gate.CURRENT_ACTOR` while viser handles that connection."""
    import viser
    import websockets.asyncio.server as ws_server

    with _patch_lock:
        original = ws_server.serve

        def serve(handler, *args, **kw):
            inner = kw.get("process_request")
            if signin is not None:
                inner = _then(signin.process_request, inner)
                handler = _with_actor(signin, handler)
            kw["process_request"] = _gate(policy, inner)
            return original(handler, *args, **kw)

        ws_server.serve = serve
        try:
            server = viser.ViserServer(**kwargs)
        finally:
            ws_server.serve = original
    server.console_signin = signin  # the console UI signs its browsers' commands when this is set
    return server
