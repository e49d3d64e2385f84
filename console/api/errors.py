"""How the loop's answers become HTTP errors.

A :class:`~console.sim.client.LoopError` whose ``field`` is set is a rejected patch (the loop's
``ConfigError``): 422 in FastAPI's own validation shape, so clients parse one format, with the allowed range
in ``ctx``. A loop that does not answer is 503. Any other rejection (a command the loop refused in its
current state) is 409.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from console.sim.client import LoopError
from console.sim.liveconfig import RANGES


def config_error_detail(field: str, message: str, controllers: Mapping[str, Any] | None) -> dict[str, Any]:
    """One validation-error entry for a rejected config field (dotted ``field`` path)."""
    parts = field.split(".")
    entry: dict[str, Any] = {"type": "config_error", "loc": ["body", *parts], "msg": message}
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
    return JSONResponse({"detail": str(exc), "type": exc.type}, status_code=409)


def install(app: FastAPI) -> None:
    async def on_loop_error(request: Request, exc: LoopError) -> JSONResponse:
        return loop_error_response(exc, request.app.state.controllers)

    app.add_exception_handler(LoopError, on_loop_error)
