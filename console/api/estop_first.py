"""The REST e-stop ahead of every queued request: the loop hears it when its bytes arrive.

Under 50 polling scripts the server's event loop always has a queue of requests to answer; an e-stop that
waits its turn in that queue waits for all of them (tens of milliseconds, more under heavier load). So the
HTTP protocol of the API server looks at each packet as it arrives, before any request is queued: a
``POST /api/estop`` whose headers carry the right token and whose body (if any) is a valid e-stop request
is sent to the loop there and then, in the same event-loop callback that read it. The request then goes
through the framework as any other: the route sends the e-stop again (the loop acknowledges a second one
without logging it twice) and answers with the mode after it. Anything the check does not recognise (a
request split over packets, a wrong token, a bad body) is left to the route, which answers as usual, so a
request that gets an error never stopped the robot.
"""

from __future__ import annotations

from collections.abc import Callable

from pydantic import ValidationError

from console.api.deps import token_matches
from console.api.schemas import EStopRequest
from console.sim.commands import EStop

REQUEST_LINE = b"POST /api/estop "
#: Larger packets are not looked at here (an e-stop request is a few hundred bytes).
MAX_PACKET_BYTES = 4096


def estop_in_packet(data: bytes, token: str) -> EStop | None:
    """The e-stop a packet asks for, when it holds one whole authorised e-stop request; else None."""
    if not data.startswith(REQUEST_LINE) or len(data) > MAX_PACKET_BYTES:
        return None
    head, sep, body = data.partition(b"\r\n\r\n")
    if not sep:
        return None
    auth, length = None, 0
    for line in head.split(b"\r\n")[1:]:
        name, _, value = line.partition(b":")
        name = name.strip().lower()
        if name == b"authorization":
            auth = value.strip().decode("latin-1")
        elif name == b"content-length":
            if not value.strip().isdigit():
                return None
            length = int(value)
        elif name == b"transfer-encoding":
            return None
    if not token_matches(auth, token) or len(body) != length:
        return None
    try:
        request = EStopRequest.model_validate_json(body if body.strip() else b"{}")
    except ValidationError:
        return None
    return EStop(request.reason)


def protocol_class(base: type, send: Callable[[EStop], None], token: str) -> type:
    """``base`` (uvicorn's HTTP protocol) with the e-stop check in front of its ``data_received``."""

    class EStopFirst(base):  # type: ignore[misc, valid-type]
        def data_received(self, data: bytes) -> None:
            command = estop_in_packet(data, token)
            if command is not None:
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
    return protocol_class(HttpToolsProtocol, loop.send, token)
