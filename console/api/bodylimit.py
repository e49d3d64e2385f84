"""Request bodies are bounded per route before the framework reads them.

Every body the API takes is a small JSON object (a config patch, a master target, a command), except the
image uploads of ``POST /api/reconstructions``. A body over its route's limit is answered 413 at once: a
declared ``Content-Length`` before any byte is read, a chunked body as soon as it crosses the limit (the app
then sees a disconnect and its own answer is dropped). Nothing of it reaches the loop, and the answer never
echoes it.
"""

from __future__ import annotations

import json
from collections.abc import Callable

#: Largest JSON body of a command or a patch (bytes): far above any real one (a full config is ~1 kB).
MAX_JSON_BODY_BYTES = 64 * 1024

#: A route's own limit: ``(method, path) -> (max_bytes, what to say)``; ``what`` gets the size seen.
RouteLimits = dict[tuple[str, str], tuple[int, Callable[[str], str]]]


def _default_message(max_bytes: int) -> Callable[[str], str]:
    return lambda size: f"the request body is {size}; at most {max_bytes // 1024} kB is accepted here"


class BodyLimit:
    """ASGI middleware bounding every request body (see the module docstring)."""

    def __init__(self, app, routes: RouteLimits | None = None, default_bytes: int = MAX_JSON_BODY_BYTES):
        self.app, self.routes, self.default_bytes = app, dict(routes or {}), default_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        key = (scope["method"], scope["path"].rstrip("/"))
        max_bytes, explain = self.routes.get(key, (self.default_bytes, _default_message(self.default_bytes)))
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > max_bytes:
            await _refuse(send, explain(_size(int(length))))
            return
        seen, refused = 0, False

        async def limited_receive():
            nonlocal seen, refused
            message = await receive()
            if message["type"] == "http.request" and not refused:
                seen += len(message.get("body", b""))
                if seen > max_bytes:
                    refused = True
                    await _refuse(send, explain(f"more than {_size(seen)}"))
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message):
            if not refused:
                await send(message)

        await self.app(scope, limited_receive, guarded_send)


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MB" if n >= 2**20 else f"{n / 1024:.0f} kB"


async def _refuse(send, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": 413, "headers": headers})
    await send({"type": "http.response.body", "body": body})
