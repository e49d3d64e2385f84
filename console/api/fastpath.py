"""``GET /api/state`` answered before the framework: :class:`ConsoleApi`, the console's FastAPI app.

Scripts poll the state at up to 100 Hz each, so this one request is most of an API's traffic. Through
FastAPI and Starlette it passes a telemetry check, five middleware layers, route matching and a Request
and a Response object: about 75 us of the server's event loop, ten times what reading and sending the
cached snapshot bytes costs, and under 50 polling clients every microsecond a request holds the event loop
is a queueing delay for all the others. So the app's own ``__call__`` sends the same bytes the route
would, with the same headers, for the one case that matters: a ``GET`` of exactly that path with the right
token while the loop is up. Anything else (a wrong token, a stopped loop, no snapshot yet, any other
request) goes through the framework, where the token middleware and the route give their usual answers.
The route stays the documented one (OpenAPI, response model, security).
"""

from __future__ import annotations

from fastapi import FastAPI

from console.api.access import bearer
from console.api.snapshots import latest_snapshot, with_age

STATE_PATH = "/api/state"
_JSON = b"application/json"


class ConsoleApi(FastAPI):
    """A FastAPI app whose ``GET /api/state`` skips the framework (see the module docstring)."""

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["path"] == STATE_PATH and scope["method"] == "GET":
            body = state_body(self.state, scope["headers"])
            if body is not None:
                await send(
                    {
                        "type": "http.response.start",
                        "status": 200,
                        "headers": [(b"content-length", str(len(body)).encode()), (b"content-type", _JSON)],
                    }
                )
                await send({"type": "http.response.body", "body": body})
                return
        await super().__call__(scope, receive, send)


def state_body(state, headers) -> bytes | None:
    """The encoded snapshot for a request with these ASGI ``headers``, or None where the app must answer
    (and explain) instead."""
    if state.auth.by_token(bearer(headers)) is None:
        return None
    try:
        return with_age(
            state.encoder.encode(latest_snapshot(state.loop)),
            state.loop,
            state.recorder,
            getattr(state, "registrations", None),
        )
    except Exception:  # 503 (loop stopped, no snapshot yet) or anything else: the route answers it
        return None
