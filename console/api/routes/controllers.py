"""``GET /api/controllers``: the teleoperation controllers and their gains schemas."""

from fastapi import APIRouter

from console.api.deps import ControllersDep
from console.api.schemas import ControllerPublic, ControllersPublic, GainSpecPublic

router = APIRouter(tags=["controllers"])


def describe(name: str, controller) -> ControllerPublic:
    # The registry's controllers carry a one-line ``summary``; a class docstring would describe the
    # controller type, not this law.
    doc = getattr(controller, "summary", None) or getattr(controller, "description", None) or ""
    gains = [
        GainSpecPublic(
            name=g.name, unit=g.unit, min=g.min, max=g.max, default=g.default, help=getattr(g, "help", "")
        )
        for g in controller.gains_schema
    ]
    return ControllerPublic(name=name, description=str(doc).strip(), gains=gains)


@router.get("/controllers", response_model=ControllersPublic, summary="Controllers and their gains")
def list_controllers(controllers: ControllersDep) -> ControllersPublic:
    data = [describe(name, controllers[name]) for name in sorted(controllers)]
    return ControllersPublic(data=data, count=len(data))
