"""The Reconstruction tab's list follows the jobs the manager keeps."""

import numpy as np

from console.ui.reconstruction_panel import NO_SURFACE, ReconstructionPanel
from console.ui.scene import SceneView


class _Desk:
    """The tab's view of the REST API's reconstructions: finished jobs with a small surface each."""

    def __init__(self):
        self.kept: list[dict] = []

    def jobs(self) -> list[dict]:
        return list(self.kept)  # newest first, like the manager

    def surface(self, job_id: str):
        return np.array([[0.0, 0.0, 0.12], [0.01, 0.0, 0.12], [0.0, 0.01, 0.12]]), np.array([[0, 1, 2]])


def _done(job_id: str, scene: SceneView) -> dict:
    vertices, faces = _Desk().surface(job_id)
    name = f"reconstruction-{job_id}"
    scene.show_surface(name, vertices, faces)
    return {"id": job_id, "status": "done", "progress": 1.0, "source": "synthetic", "mesh": {"vertices": 3},
            "scene": {"shown": True, "name": name}, "stats": {}}  # fmt: skip


def test_a_job_the_manager_forgets_leaves_the_list_and_the_scene(server):
    scene = SceneView(server, None)
    desk = _Desk()
    panel = ReconstructionPanel(server, desk, scene)
    panel.close()
    try:
        desk.kept = [_done("b", scene), _done("a", scene)]
        panel.refresh()
        assert len(panel.choice.options) == 2
        assert set(scene.surfaces) == {"reconstruction-a", "reconstruction-b"}
        desk.kept = desk.kept[:1]  # "a", the older, forgotten
        panel.refresh()
        assert len(panel.choice.options) == 1 and panel.choice.value.startswith("b ")
        assert set(scene.surfaces) == {"reconstruction-b"}
        desk.kept = []
        panel.refresh()
        assert panel.choice.options == (NO_SURFACE,) and not scene.surfaces
    finally:
        panel.close()
