"""The Camera tab's "Reconstruct from the scope": two views of the live tissue by the camera arm, the second
after the arm pans 5 degrees (taken at the joints it reached; then it goes back), and the job's progress and
result in the tab.

It works through the reconstruction desk (:class:`console.api.reconstruction_desk.ReconstructionDesk`), as
``POST /api/camera/reconstruct`` does: the job is one of the reconstructions, so its surface appears in the
scene and the Reconstruction tab, where it can become the tissue. Its own module, so that the Camera tab's
other widgets (:mod:`console.ui.camera_panel`) change without touching it.
"""

from __future__ import annotations

import threading
from typing import Any

import viser

from console.ui.reconstruction_panel import status_line

#: How often the tab reads the job while it runs (s).
POLL_S = 0.25
HINT = "Two views of the live tissue, the second after a 5-degree pan of the arm; reconstructed with it"


class ScopeTake:
    """The button, a progress bar and a status line; :meth:`start` is the button's click."""

    def __init__(self, server: viser.ViserServer, desk, *, container=None):
        self.desk = desk
        gui = server.gui
        with container if container is not None else gui.add_folder("Reconstruct from the scope"):
            self.button = gui.add_button("Reconstruct from the scope", hint=HINT)
            self.progress: Any = gui.add_progress_bar(0.0)  # Any: viser types the value read-only
            self.status = gui.add_markdown("")
        self.job_id: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

        #: Signed-in browsers (console.ui.control_lease.Signer): an observer's click starts nothing.
        self.signer: Any = None

        @self.button.on_click
        def _(event) -> None:
            if self.signer is not None and self.signer.refuses(event.client, "operator", "a reconstruction"):
                return
            self.start(event.client)

    def start(self, client=None) -> None:
        """Submit a reconstruction from the scope and follow it (a refusal is said, nothing starts); the
        arm's step is signed as browser ``client`` (the lease)."""
        signer = self.signer
        sign = None if signer is None else (lambda command: signer.sign(command, client))
        try:
            job = self.desk.take_from_scope(sign)
        except ValueError as exc:  # the desk's Refused
            self.status.content = f"Refused: {exc}"
            return
        self.job_id = job["id"]
        self._show(job)
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._follow, name="scope-take", daemon=True)
            self._thread.start()

    def refresh(self) -> dict[str, Any] | None:
        """The followed job's progress and status in the tab; the job (None: none, or forgotten)."""
        job = None if self.job_id is None else self.desk.job(self.job_id)
        if job is not None:
            self._show(job)
        return job

    def close(self) -> None:
        self._stop.set()

    def _show(self, job: dict[str, Any]) -> None:
        percent = round(100.0 * float(job["progress"]), 1)
        if self.progress.value != percent:
            self.progress.value = percent
        line = status_line(job)
        if job["status"] == "done":
            line += "; it is listed in the Reconstruction tab, where it can become the tissue"
        if self.status.content != line:
            self.status.content = line

    def _follow(self) -> None:
        while not self._stop.wait(POLL_S):
            try:
                job = self.refresh()
            except Exception:  # a job forgotten meanwhile: read again next time
                continue
            if job is None or job["status"] in ("done", "failed"):
                return
