"""The REST API: FastAPI app, routes, schemas, auth and the uvicorn server thread.

Scripts talk to the console here; the API only ever reaches the loop through a
:class:`console.sim.client.LoopClient` (commands in, snapshots out).
"""

from console.api.app import create_app
from console.api.deps import resolve_token
from console.api.experiments import ExperimentManager
from console.api.server import ApiServer, PortInUseError

__all__ = ["ApiServer", "ExperimentManager", "PortInUseError", "create_app", "resolve_token"]
