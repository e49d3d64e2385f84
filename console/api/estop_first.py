"""The REST e-stop ahead of every queued request: the loop hears it when its bytes arrive.

Under 50 polling scripts the server's event loop always has a queue of requests to answer; an e-stop that
waits its turn in that queue waits for all of them (tens of milliseconds, more under heavier load). So the
HTTP protocol of the API server looks at each packet as it arrives, before any request is queued: a
``POST /api/estop`` whose headers carry a token of the console (its own, a user's or a session's: the
e-stop is every signed-in role's) and whose body (if any) is a valid e-stop request
is sent to the loop there and then, in the same event-loop callback that read it. The request then goes
through the framework as any other: the route sends the e-stop again (the loop acknowledges a second one
without logging it twice) and answers with the mode after it. A request whose body comes in a packet after
its headers (most clients write them so) is looked at again with that packet. Anything the check does not
take for a plain e-stop the route accepts (a wrong or second token, a bad body, another content type, a
query string, malformed or unusual headers) is left to the route, which answers as usual: a request that
gets an error never stopped the robot.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from pydantic import ValidationError

from console.api.deps import token_matches
from console.api.schemas import EStopRequest
from console.sim.commands import EStop, Signed

REQUEST_LINES = (b"POST /api/estop HTTP/1.1\r\n", b"POST /api/estop HTTP/1.0\r\n")
#: Larger requests are not looked at here (an e-stop request is a few hundred bytes).
MAX_PACKET_BYTES = 4096
#: A request whose headers (or body) have not all arrived yet: the next packet may complete it.
INCOMPLETE = object()
_HEADER_NAME = re.compile(rb"[!#$%&'*+.^_`|~0-9A-Za-z-]+")
_REFUSED_HEADERS = {b"transfer-encoding", b"upgrade", b"expect"}


def estop_in_packet(data: bytes, token: str | Callable[[str], object | None]):
    """The e-stop ``data`` asks for when it is one whole request the route would take as it is: the exact
    request line, well-formed headers with exactly one ``Authorization`` (the right token), at most one
    ``Content-Length``, JSON or no content type, and an empty or valid body. :data:`INCOMPLETE` while the
    headers or the body have not all arrived; None for anything else (the route answers it).

    ``token``: the console's token (the e-stop goes as the console's), or ``who(authorization)``, the actor
    a header stands for (None: nobody), whose e-stop goes signed with it (every signed-in role's)."""
    if len(data) > MAX_PACKET_BYTES or not data.startswith(REQUEST_LINES):
        return None
    head, sep, body = data.partition(b"\r\n\r\n")
    if not sep:
        return INCOMPLETE
    fields = _headers(head)
    if fields is None or _REFUSED_HEADERS & fields.keys():
        return None
    auth = fields.get(b"authorization", [])
    length = fields.get(b"content-length", [b"0"])
    kind = fields.get(b"content-type", [b"application/json"])
    if len(auth) != 1 or len(length) != 1 or len(kind) != 1 or not length[0].isdigit():
        return None
    if kind[0].split(b";")[0].strip().lower() != b"application/json":
        return None
    actor = _who(token)(auth[0].decode("latin-1"))
    if actor is None:
        return None
    if len(body) < int(length[0]):
        return INCOMPLETE
    if len(body) != int(length[0]):
        return None  # a pipelined request after it: the route takes both
    try:
        request = EStopRequest.model_validate_json(body) if body else EStopRequest.model_validate({})
    except ValidationError:
        return None
    return EStop(request.reason) if actor is _CONSOLE else Signed(actor, EStop(request.reason))


#: The console's own token, given as a string: its e-stop goes unsigned, as the console's.
_CONSOLE = object()


def _who(token: str | Callable[[str], object | None]) -> Callable[[str], object | None]:
    if isinstance(token, str):
        return lambda header: _CONSOLE if token_matches(header, token) else None
    return token


def _headers(head: bytes) -> dict[bytes, list[bytes]] | None:
    """The header fields (lower-case names, every value of each), or None for a malformed line."""
    fields: dict[bytes, list[bytes]] = {}
    for line in head.split(b"\r\n")[1:]:
        name, colon, value = line.partition(b":")
        bad = any((c < 0x20 and c != 0x09) or c == 0x7F for c in value)
        if not colon or bad or not _HEADER_NAME.fullmatch(name):
            return None
        fields.setdefault(name.lower(), []).append(value.strip())
    return fields


def protocol_class(base: type, send: Callable[[object], None], token) -> type:
    """``base`` (uvicorn's HTTP protocol) with the e-stop check in front of its ``data_received``; a request
    whose headers and body come in separate packets (as most HTTP clients write them) is looked at again
    with the next packet."""

    class EStopFirst(base):  # type: ignore[misc, valid-type]
        _estop_head = b""

        def data_received(self, data: bytes) -> None:
            seen = self._estop_head + data if self._estop_head else data
            command = estop_in_packet(seen, token)
            self._estop_head = seen if command is INCOMPLETE else b""
            if isinstance(command, EStop | Signed):
                try:
                    send(command)
                except Exception:  # the route still sends it, and reports what fails
                    pass
            super().data_received(data)

    return EStopFirst


def for_app(app) -> type | None:
    """The protocol class for a console app (its loop and token in ``app.state``), or None for another
    app or without uvicorn's C parser (uvicorn then picks its own)."""
    state = getattr(app, "state", None)
    loop, token = getattr(state, "loop", None), getattr(state, "token", None)
    if loop is None or not token:
        return None
    try:
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    except ImportError:
        return None
    auth = getattr(state, "auth", None)
    if auth is None:
        return protocol_class(HttpToolsProtocol, loop.send, token)
    return protocol_class(HttpToolsProtocol, loop.send, lambda header: _actor(auth, header))


def _actor(auth, header: str):
    """The actor of a ``Bearer`` header (a user's token or a session's; the console's own token: the
    console, unsigned, as the route sends it), or None."""
    from console.auth.signin import TOKEN_USER

    scheme, _, given = header.partition(" ")
    actor = auth.by_token(given.strip()) if scheme.lower() == "bearer" else None
    return _CONSOLE if actor is not None and actor.user == TOKEN_USER else actor
