"""``create_app``: the REST API around one loop client.

Everything a handler needs is put on ``app.state`` here and reached through :mod:`console.api.deps`; the
app holds no loop state of its own, only the client that talks to the loop process.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from console import __version__
from console.api import errors
from console.api.access import AccessMiddleware
from console.api.bodylimit import BodyLimit
from console.api.deps import Authenticated, Loop
from console.api.experiments import ExperimentManager
from console.api.fastpath import ConsoleApi
from console.api.maps import MapManager
from console.api.reconstructions import ReconstructionManager, SurfaceCallback
from console.api.registrations import OverlayCallback, RegistrationManager
from console.api.routes import PROTECTED_RESPONSES
from console.api.routes import access as access_routes
from console.api.routes import camera as camera_routes
from console.api.routes import camera_scope as camera_scope_routes
from console.api.routes import commands as commands_routes
from console.api.routes import config as config_routes
from console.api.routes import controllers as controllers_routes
from console.api.routes import experiments as experiments_routes
from console.api.routes import health as health_routes
from console.api.routes import maps as maps_routes
from console.api.routes import pages as pages_routes
from console.api.routes import plans as plans_routes
from console.api.routes import reconstructions as reconstructions_routes
from console.api.routes import recordings as recordings_routes
from console.api.routes import registrations as registrations_routes
from console.api.routes import state as state_routes
from console.api.routes import tissue as tissue_routes
from console.api.scope_frames import ScopeFrames
from console.api.snapshots import SnapshotEncoder
from console.auth.signin import Authenticator

#: The static landing page and docs (top-level ``web/`` of the repository).
WEB_DIR = Path(__file__).resolve().parents[2] / "web"

#: Routers that need the token, mounted under ``/api``.
PROTECTED_ROUTERS = (
    access_routes.router,
    state_routes.router,
    config_routes.router,
    controllers_routes.router,
    commands_routes.router,
    plans_routes.router,
    camera_routes.router,
    camera_scope_routes.router,
    experiments_routes.router,
    reconstructions_routes.router,
    registrations_routes.router,
    recordings_routes.router,
    maps_routes.router,
    tissue_routes.router,
)

#: Routers whose routes check the token themselves (scripts call them at high rates, and FastAPI's
#: dependency resolution would be most of their cost): mounted without the ``Authenticated`` dependency.
SELF_CHECKING_ROUTERS = (state_routes.router, config_routes.router)

DESCRIPTION = """\
Script the teleoperation console: read the loop's state, change the controller, delay and safety bounds,
drive the master, run batches of headless experiments, see through the robot-held scope, and reconstruct
the tissue surface from two laparoscope images.

Every endpoint except `/api/health` and signing in (`POST /api/session`) needs `Authorization: Bearer
<token>`; `python -m console serve` prints the token (set `CONSOLE_TOKEN` to choose it). Units are SI with
suffixes (`_m`, `_n`, `_s`), except delays in `_ms`. Out-of-range input is answered 422 with the field and
its allowed range, and changes nothing.

```
curl -H "Authorization: Bearer $CONSOLE_TOKEN" http://127.0.0.1:8000/api/state
curl -X PATCH -H "Authorization: Bearer $CONSOLE_TOKEN" -H 'Content-Type: application/json' \\
     -d '{"delay_ms": {"forward": 100}}' http://127.0.0.1:8000/api/config
```
"""


def create_app(
    loop: Loop,
    *,
    token: str,
    viewer_url: str,
    experiments: ExperimentManager | None = None,
    controllers: Mapping[str, Any] | None = None,
    web_dir: Path = WEB_DIR,
    reconstructions: ReconstructionManager | None = None,
    on_surface: SurfaceCallback | None = None,
    recordings_dir: str | Path | None = None,
    recorder: Any = None,
    maps: MapManager | None = None,
    maps_dir: str | Path = "maps",
    auth: Authenticator | None = None,
    on_overlay: OverlayCallback | None = None,
) -> FastAPI:
    """The API app. ``controllers`` defaults to the teleop registry (loaded on first use).

    An ``experiments`` or ``reconstructions`` manager made here is closed with the app; one passed in
    belongs to the caller. ``on_surface(name, mesh)`` shows a finished reconstruction in the 3D scene.
    ``recordings_dir`` and ``recorder`` (the running session's) serve ``/api/recordings``; ``maps`` (by
    default one over ``maps_dir``, closed with the app) runs ``/api/maps``. ``auth`` knows the users, their
    tokens and sessions (by default only ``token``, the instructor's). ``on_overlay(name, overlay)`` draws
    a succeeded registration's internal structures (``None``: removes them).
    """
    if not token:
        raise ValueError("token must be a non-empty string")
    owned = experiments is None
    manager = ExperimentManager() if experiments is None else experiments
    owned_maps = maps is None
    if maps is None:
        maps = MapManager(maps_dir)
    owned_rec = reconstructions is None
    if reconstructions is None:
        reconstructions = ReconstructionManager(loop, on_surface=on_surface)
    registrations = RegistrationManager(on_overlay=on_overlay)

    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        yield
        if owned:
            manager.close()
        if owned_rec:
            reconstructions.close()
        registrations.close()
        if owned_maps:
            maps.close()

    app = ConsoleApi(
        title="Telesurgery console API",
        version=__version__,
        description=DESCRIPTION,
        docs_url=None,  # the stock page loads Swagger UI from a CDN; ours works offline
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.loop = loop
    app.state.token = token
    app.state.auth = auth if auth is not None else Authenticator(token)
    if app.state.auth.on_event is None:  # sign-ins, refusals and sign-outs go to the loop's audit trail
        app.state.auth.on_event = functools.partial(_record_access, loop)
    app.state.viewer_url = viewer_url
    app.state.experiments = manager
    app.state.reconstructions = reconstructions
    app.state.registrations = registrations
    app.state.scope_frames = ScopeFrames(reconstructions.current_tissue)
    app.state.controllers = controllers
    app.state.encoder = SnapshotEncoder()
    app.state.web_dir = Path(web_dir)
    app.state.recordings_dir = None if recordings_dir is None else Path(recordings_dir)
    app.state.recorder = recorder
    app.state.maps = maps

    # Added first, so it runs inside the token check: a stranger's upload is answered 401, not 413.
    uploads = {("POST", routes.PATH): (routes.MAX_BODY_BYTES, routes.upload_message)
               for routes in (reconstructions_routes, registrations_routes)}  # fmt: skip
    app.add_middleware(BodyLimit, routes=uploads)
    app.add_middleware(AccessMiddleware, auth=app.state.auth)
    errors.install(app)
    app.include_router(health_routes.router, prefix="/api")
    app.include_router(access_routes.public_router, prefix="/api")
    for router in PROTECTED_ROUTERS:
        checks = [] if router in SELF_CHECKING_ROUTERS else [Authenticated]
        app.include_router(router, prefix="/api", dependencies=checks, responses=PROTECTED_RESPONSES)
    app.include_router(pages_routes.router)
    app.openapi = _with_catalogue(app, app.openapi)
    app.mount("/static", StaticFiles(directory=app.state.web_dir), name="static")
    return app


def _gain_names(models: dict, registry: dict) -> None:
    """Every gain name a controller declares (and the passivity layer's), as the ``gains`` objects' key
    enum: the server checks each name against the controller the patch is for."""
    from console.teleop.controllers.tdpa import ALPHA_MAX

    names = sorted({g.name for spec in registry.values() for g in spec.gains_schema} | {ALPHA_MAX.name})
    for model in ("ConfigPatch", "ExperimentCreate"):
        prop = models.get(model, {}).get("properties", {}).get("gains")
        for branch in (prop or {}).get("anyOf", [prop] if prop else []):
            if branch.get("type") == "object":
                branch["propertyNames"] = {"enum": names, "maxLength": 64}


def _body_limits(schema: dict[str, Any]) -> None:
    """Every operation that takes a body may answer 413 (:mod:`console.api.bodylimit`): say so."""
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            if isinstance(operation, dict) and "requestBody" in operation:
                operation.setdefault("responses", {}).setdefault(
                    "413",
                    {"description": "The body is over this route's size limit (answered before it is read)."},
                )


def _with_catalogue(app: FastAPI, base):
    """The OpenAPI document with the valid controller and task names as enums (docs, client generators).

    They come from the registry and the experiment runner, known only at run time; while either cannot be
    loaded the document goes without them and is not cached, so a later request picks them up.
    """

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = base()
        app.openapi_schema = None  # base() caches; keep the decision here
        _body_limits(schema)
        try:
            registry = app.state.controllers
            if registry is None:
                from console.sim.liveconfig import controller_specs

                registry = app.state.controllers = controller_specs()
            tasks = list(app.state.experiments.tasks())
        except (ImportError, AttributeError):
            return schema
        models = schema.get("components", {}).get("schemas", {})
        _gain_names(models, registry)
        for model, field, names in (
            ("ConfigPatch", "controller", sorted(registry)),
            ("ExperimentCreate", "controller", sorted(registry)),
            ("ExperimentCreate", "task", tasks),
        ):
            prop = models.get(model, {}).get("properties", {}).get(field)
            if prop is not None:
                for branch in prop.get("anyOf", [prop]):
                    if branch.get("type") == "string":
                        branch["enum"] = names
        app.openapi_schema = schema
        return schema

    return openapi


def _record_access(loop, actor, message: str) -> None:
    """A sign-in event into the loop's audit trail (``GET /api/events``, the session recording); a refused
    sign-in, which has no actor, as the sign-in form's."""
    from console.auth.roles import Actor
    from console.sim.commands import Note, Signed

    loop.send(Signed(actor or Actor("unknown", "observer", "sign-in"), Note(message)))
