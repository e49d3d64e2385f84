"""How the loop's answers become HTTP errors.

A :class:`~console.sim.client.LoopError` whose ``field`` is set is a rejected patch (the loop's
``ConfigError``): 422 in FastAPI's own validation shape, so clients parse one format, with the allowed range
in ``ctx``. A loop that does not answer is 503. Any other rejection (a command the loop refused in its
current state) is 409.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from console.kinematics.scope import LENS_ANGLES_DEG
from console.sim.client import LoopError
from console.sim.liveconfig import CAMERA_MODES, CONTROL_MODES, RANGES


def config_error_detail(field: str, message: str, controllers: Mapping[str, Any] | None) -> dict[str, Any]:
    """One validation-error entry for a rejected config field (dotted ``field`` path)."""
    parts = field.split(".")
    loc: list[str | int] = [int(p) if p.isdigit() else p for p in parts]  # a list's index (waypoints.3)
    entry: dict[str, Any] = {"type": "config_error", "loc": ["body", *loc], "msg": message}
    ctx = _allowed(parts, controllers)
    if ctx:
        entry["ctx"] = ctx
    return entry


def _allowed(parts: list[str], controllers: Mapping[str, Any] | None) -> dict[str, Any] | None:
    key = parts[-1]
    if key in ("forward", "backward"):
        key = "delay_ms"
    if key in RANGES:
        lo, hi, unit = RANGES[key]
        return {"min": lo, "max": hi, "unit": unit}
    if parts[0] == "controller" and controllers is not None:
        return {"allowed": sorted(controllers)}
    if key == "lens_angle_deg":
        return {"allowed": list(LENS_ANGLES_DEG), "unit": "degrees"}
    if key == "mode" and parts == ["mode"]:
        return {"allowed": list(CONTROL_MODES)}
    if key == "mode" and parts[0] == "camera":
        return {"allowed": list(CAMERA_MODES)}
    return None


def loop_error_response(exc: LoopError, controllers: Mapping[str, Any] | None = None) -> JSONResponse:
    if exc.field:
        detail = [config_error_detail(exc.field, str(exc), controllers)]
        return JSONResponse({"detail": detail}, status_code=422)
    if exc.type == "Timeout":
        return JSONResponse(
            {"detail": f"the loop is not answering: {exc}; the command may still take effect"},
            status_code=503,
        )
    if exc.type == "Stopped":
        return JSONResponse({"detail": str(exc)}, status_code=503)
    extra = exc.payload.get("extra") or {}
    if exc.type == "AccessDenied":  # the actor's role may not (console.sim.lease)
        return JSONResponse({"detail": str(exc), **extra}, status_code=403)
    if exc.type == "LeaseRequired":  # somebody else holds the control lease, or nobody does
        return JSONResponse({"detail": str(exc), "type": exc.type, **extra}, status_code=409)
    return JSONResponse({"detail": str(exc), "type": exc.type}, status_code=409)


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """Methods the OpenAPI document lists for ``path`` (templates like ``{id}`` match one segment)."""
    table = getattr(app.state, "allowed_methods", None)
    if table is None:
        table = [
            (
                re.compile("^" + re.sub(r"\\{[^/]+?\\}", "[^/]+", re.escape(template)) + "$"),
                sorted(m.upper() for m in ops),
            )
            for template, ops in app.openapi().get("paths", {}).items()
        ]
        app.state.allowed_methods = table
    return next((methods for pattern, methods in table if pattern.match(path)), [])


#: An offending input longer than this (as JSON text) is not echoed back in a 422, only described.
MAX_ECHO_CHARS = 200


def short_input(value: Any) -> Any:
    """``value`` as a 422 may echo it: itself when short, else what it was (a 30 MB string sent back whole
    would cost the server and the client as much again)."""
    try:
        text = json.dumps(value, default=str)
    except (TypeError, ValueError):
        text = repr(value)
    if len(text) <= MAX_ECHO_CHARS:
        return value
    kind = type(value).__name__
    size = f"{len(value)} items" if isinstance(value, dict | list | tuple) else f"{len(text)} characters"
    return f"<{kind} of {size}, not echoed>"


def _encodable(text: str) -> str:
    """``text`` as UTF-8 can carry it: a lone surrogate (valid in JSON's escapes, not in UTF-8) is shown as
    its escape instead of failing the answer."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return text.encode("utf-8", "backslashreplace").decode("utf-8")
    return text


def finite_json(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by its name and every lone surrogate by its escape:
    JSON cannot carry the first, UTF-8 not the second, and a 422 that echoes the offending input must not
    itself fail to encode."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # 'nan', 'inf', '-inf'
    if isinstance(value, str):
        return _encodable(value)
    if isinstance(value, dict):
        return {_encodable(k) if isinstance(k, str) else k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


def install(app: FastAPI) -> None:
    async def on_loop_error(request: Request, exc: LoopError) -> JSONResponse:
        return loop_error_response(exc, request.app.state.controllers)

    async def on_http_error(request: Request, exc: StarletteHTTPException):
        if exc.status_code == 405:
            # Starlette names only the methods of the first route that matched the path (GET and PATCH
            # /api/config are two routes), so answer with every method the OpenAPI document lists for it.
            methods = allowed_methods(request.app, request.url.path)
            if methods:
                exc.headers = {**(exc.headers or {}), "Allow": ", ".join(methods)}
        elif exc.status_code == 400 and request.method in ("POST", "PUT", "PATCH"):
            # A body that is not even text (bad encoding): the same 422 as malformed JSON, so a client
            # handles every unusable body one way.
            detail = [{"type": "json_invalid", "loc": ["body"], "msg": f"unreadable body: {exc.detail}"}]
            return JSONResponse({"detail": detail}, status_code=422)
        return await http_exception_handler(request, exc)

    async def on_validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {**e, "loc": [short_input(part) for part in e.get("loc", ())]}
            | ({"input": short_input(e["input"])} if "input" in e else {})
            for e in finite_json(jsonable_encoder(exc.errors()))
        ]
        return JSONResponse({"detail": errors}, status_code=422)

    app.add_exception_handler(LoopError, on_loop_error)
    app.add_exception_handler(RequestValidationError, on_validation_error)
    app.add_exception_handler(StarletteHTTPException, on_http_error)
