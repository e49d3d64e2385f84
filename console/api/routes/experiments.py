"""``/api/experiments``: headless runs in background workers, never touching the live loop."""

from typing import Any

from fastapi import APIRouter, HTTPException, Response, status
from fastapi.exceptions import RequestValidationError

from console.api.deps import ControllersDep, ExperimentsDep
from console.api.experiments import NotCancellable
from console.api.jobs import QueueFull
from console.api.schemas import ExperimentCreate, ExperimentPublic, ExperimentsPublic, TasksPublic
from console.sim.liveconfig import DEFAULT_CONTROLLER

router = APIRouter(prefix="/experiments", tags=["experiments"])

_NOT_FOUND: dict[int | str, dict[str, Any]] = {
    404: {"description": "No such experiment (or forgotten: history is bounded)."}
}


def _tasks(experiments) -> tuple[str, ...]:
    try:
        return experiments.tasks()
    except (ImportError, AttributeError) as exc:
        raise HTTPException(
            status.HTTP_503_SERVICE_UNAVAILABLE, detail=f"headless experiments unavailable: {exc}"
        ) from exc


def check_experiment(body: ExperimentCreate, tasks, controllers) -> list[dict[str, Any]]:
    """What the schema cannot know: task and controller names and the controller's gain ranges."""
    errors: list[dict[str, Any]] = []

    def err(loc, msg, value, **ctx):
        errors.append({"type": "value_error", "loc": ["body", *loc], "msg": msg, "input": value, "ctx": ctx})

    if body.task not in tasks:
        valid = list(tasks)
        err(["task"], f"unknown task {body.task!r}; valid: {', '.join(valid)}", body.task, allowed=valid)
    controller = body.controller or DEFAULT_CONTROLLER
    if controller not in controllers:
        valid = sorted(controllers)
        err(["controller"], f"unknown controller {body.controller!r}; valid: {', '.join(valid)}",
            body.controller, allowed=valid)  # fmt: skip
        return errors
    schema = {g.name: g for g in controllers[controller].gains_schema}
    for name, value in body.gains.items():
        spec = schema.get(name)
        if spec is None:
            err(["gains", name], f"unknown gain for {controller}; allowed: {', '.join(sorted(schema))}",
                value, allowed=sorted(schema))  # fmt: skip
        elif not spec.min <= value <= spec.max:
            err(["gains", name], f"{value:g} is outside [{spec.min:g}, {spec.max:g}] {spec.unit}", value,
                min=spec.min, max=spec.max, unit=spec.unit)  # fmt: skip
    return errors


@router.get("/tasks", response_model=TasksPublic, summary="Tasks an experiment can run")
def list_tasks(experiments: ExperimentsDep) -> TasksPublic:
    tasks = list(_tasks(experiments))
    return TasksPublic(data=tasks, count=len(tasks))


@router.post(
    "",
    response_model=ExperimentPublic,
    status_code=status.HTTP_202_ACCEPTED,
    responses={429: {"description": "Too many experiments queued."}},
    summary="Start a headless experiment",
)
def create_experiment(
    body: ExperimentCreate, experiments: ExperimentsDep, controllers: ControllersDep, response: Response
) -> dict:
    """Queued and run in a background worker; poll ``GET /api/experiments/{id}`` for progress and metrics."""
    errors = check_experiment(body, _tasks(experiments), controllers)
    if errors:
        raise RequestValidationError(errors)
    try:
        job = experiments.submit(body.runner_params())
    except QueueFull as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc)) from exc
    response.headers["Location"] = f"/api/experiments/{job['id']}"
    return job


@router.get("", response_model=ExperimentsPublic, summary="Experiments, newest first")
def list_experiments(experiments: ExperimentsDep) -> ExperimentsPublic:
    jobs = experiments.list()
    return ExperimentsPublic(data=jobs, count=len(jobs))


@router.get(
    "/{experiment_id}",
    response_model=ExperimentPublic,
    responses=_NOT_FOUND,
    summary="Status, progress and metrics of one experiment",
)
def read_experiment(experiment_id: str, experiments: ExperimentsDep) -> dict:
    job = experiments.get(experiment_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no experiment {experiment_id!r}")
    return job


@router.delete(
    "/{experiment_id}",
    response_model=ExperimentPublic,
    responses={**_NOT_FOUND, 409: {"description": "Already running or finished."}},
    summary="Cancel a queued experiment",
)
def cancel_experiment(experiment_id: str, experiments: ExperimentsDep) -> dict:
    try:
        job = experiments.cancel(experiment_id)
    except NotCancellable as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from exc
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no experiment {experiment_id!r}")
    return job
