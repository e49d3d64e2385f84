"""Commands to the loop: master target, clutch, e-stop, reset, enable, the default tissue.

Each waits for the loop to take the command (so a refusal is an error, not silence) and answers with the
mode the loop gave in its answer (the mode after the command: e-stop, reset) or, where it gave none, the
mode of the latest snapshot, which may predate the command by up to one publish period.
"""

from typing import Annotated, Any

from fastapi import APIRouter, Body

from console.api.deps import LoopDep
from console.api.schemas import ClutchRequest, CommandAck, EStopRequest, MasterTargetRequest, ResetRequest
from console.api.snapshots import ask_async, latest_snapshot
from console.sim.commands import Clutch, Enable, EStop, Reset, RestoreDefaultTissue, SetMasterTarget

router = APIRouter(tags=["commands"])

_REFUSED: dict[int | str, dict[str, Any]] = {
    409: {
        "description": "The loop refused the command (e-stop latched, target out of the master's reach, ...)."
    }
}


async def _run(loop, command, name: str) -> CommandAck:
    answer = await ask_async(loop, command)
    snap = latest_snapshot(loop)
    mode = answer.get("mode") if isinstance(answer, dict) else None
    return CommandAck(command=name, mode=mode or snap["mode"], time_s=snap["time_s"])


@router.post("/master/target", response_model=CommandAck, responses=_REFUSED, summary="Move the master")
async def master_target(target: MasterTargetRequest, loop: LoopDep) -> CommandAck:
    """Set the intended master handle pose (master base frame); the slave follows through the controller."""
    p, q = target.position_m, target.wxyz  # three and four values: the request model checks the lengths
    command = SetMasterTarget(
        (p[0], p[1], p[2]), (q[0], q[1], q[2], q[3]), target.gripper, refuse_in_estop=True
    )
    return await _run(loop, command, "master_target")


@router.post("/clutch", response_model=CommandAck, responses=_REFUSED, summary="Press or release the clutch")
async def clutch(body: ClutchRequest, loop: LoopDep) -> CommandAck:
    return await _run(loop, Clutch(body.engaged), "clutch")


@router.post("/estop", response_model=CommandAck, responses=_REFUSED, summary="Emergency stop (latches)")
async def estop(loop: LoopDep, body: Annotated[EStopRequest | None, Body()] = None) -> CommandAck:
    return await _run(loop, EStop((body or EStopRequest()).reason), "estop")


@router.post("/reset", response_model=CommandAck, responses=_REFUSED, summary="Clear an e-stop, go home")
async def reset(loop: LoopDep, body: Annotated[ResetRequest | None, Body()] = None) -> CommandAck:
    return await _run(loop, Reset((body or ResetRequest()).home), "reset")


@router.post("/enable", response_model=CommandAck, responses=_REFUSED, summary="Re-enable after a hold")
async def enable(loop: LoopDep) -> CommandAck:
    """Resume motion after a link loss or a hold, re-aligning the master-slave offset."""
    return await _run(loop, Enable(), "enable")


@router.post(
    "/tissue/default", response_model=CommandAck, responses=_REFUSED, summary="Restore the default tissue"
)
async def restore_default_tissue(loop: LoopDep) -> CommandAck:
    """The world's default tissue replaces whatever tissue was set (a reconstruction made the tissue).
    ``POST /api/reset`` leaves the tissue as it is: it homes the robot, not the environment."""
    return await _run(loop, RestoreDefaultTissue(), "tissue_default")
