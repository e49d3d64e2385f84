"""The REST API: FastAPI app, routes, schemas, auth and the uvicorn server thread.

Scripts talk to the console here; the API only ever reaches the loop through a
:class:`console.sim.client.LoopClient` (commands in, snapshots out).

The names below are imported when first used, not with the package: the job workers (reconstructions,
experiments) are spawned processes that import one module of this package, and importing the app with it
(FastAPI, every route) would add half a second to each job's start.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from console.api.app import create_app
    from console.api.deps import resolve_token
    from console.api.experiments import ExperimentManager
    from console.api.server import ApiServer, PortInUseError

__all__ = ["ApiServer", "ExperimentManager", "PortInUseError", "create_app", "resolve_token"]

_HOMES = {
    "create_app": "console.api.app",
    "resolve_token": "console.api.deps",
    "ExperimentManager": "console.api.experiments",
    "ApiServer": "console.api.server",
    "PortInUseError": "console.api.server",
}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'console.api' has no attribute {name!r}")
    return getattr(importlib.import_module(home), name)
