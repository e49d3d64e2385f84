"""The Camera tab's "Reconstruct from the scope": it starts a reconstruction from the live scope through the
desk, follows its progress to the result, says why when refused, and sits in the Camera tab only."""

import time

import pytest

from console.api.reconstruction_desk import ReconstructionDesk
from console.api.reconstructions import ReconstructionManager
from console.sim.world import World
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI
from console.ui.scope_take import ScopeTake
from tests.ticking import ticking
from tests.ui.fakes import InlineLoop, registry


class _Desk:
    """Jobs the test moves along by hand."""

    def __init__(self, refuse: str | None = None):
        self.refuse = refuse
        self.record = {"id": "abc", "status": "queued", "progress": 0.0, "stage": "queued", "source": "scope"}

    def take_from_scope(self, sign=None) -> dict:
        if self.refuse:
            raise ValueError(self.refuse)
        return dict(self.record)

    def job(self, job_id: str) -> dict | None:
        return dict(self.record) if job_id == self.record["id"] else None


def test_the_button_starts_a_job_and_shows_its_progress_and_result(server):
    desk = _Desk()
    take = ScopeTake(server, desk)
    take.close()  # the test reads the job itself
    take.start()
    assert take.job_id == "abc" and "queued" in take.status.content
    desk.record.update(status="running", progress=0.5, stage="rendering the scope's two views")
    take.refresh()
    assert take.progress.value == 50.0 and "rendering the scope's two views (50%)" in take.status.content
    desk.record.update(status="done", progress=1.0, stats={"timing_s": {"total_s": 1.2}},
                       mesh={"vertices": 12345}, scene={"shown": True})  # fmt: skip
    take.refresh()
    assert take.progress.value == 100.0 and "**abc** done in 1.2 s: 12,345 vertices" in take.status.content
    assert "Reconstruction tab" in take.status.content


def test_a_refusal_is_said_and_nothing_is_followed(server):
    take = ScopeTake(server, _Desk(refuse="step.pan_rad: beyond the arm's limits"))
    take.start()
    take.close()
    assert take.job_id is None and take.status.content == "Refused: step.pan_rad: beyond the arm's limits"


def test_it_sits_in_the_camera_tab_of_a_loop_with_a_camera_arm_only(server):
    ui = ConsoleUI(server, InlineLoop(), controllers=registry()).add_reconstructions(_Desk())
    try:
        assert ui.camera is None and ui.scope_take is None
    finally:
        ui.stop()


@pytest.mark.slow
def test_over_the_real_desk_the_job_runs_to_a_surface(server):
    loop = InlineLoop(World())
    manager = ReconstructionManager(loop)
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS).add_reconstructions(ReconstructionDesk(manager))
    try:
        take = ui.scope_take
        assert take is not None
        with ticking(loop):  # the arm steps to the second view and back while the world runs
            take.start()
        deadline = time.monotonic() + 120
        while "done" not in take.status.content and time.monotonic() < deadline:
            assert "failed" not in take.status.content, take.status.content
            time.sleep(0.1)
        assert take.progress.value == 100.0 and "vertices" in take.status.content, take.status.content
        job = manager.get(take.job_id)
        assert job["source"] == "scope" and job["stats"]["truth"]["depth_mae_m"] < 0.002
    finally:
        ui.stop()
        manager.close()
