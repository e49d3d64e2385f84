"""The Maps tab of the browser console: the stability maps of the maps directory (run through ``POST
/api/maps``) with their progress, and the pictures of a finished one.

It reads the maps' folders (:mod:`console.sim.map_folders`) only: listing, progress and pictures come from
the files a run writes, so a map started by a script shows here too. A map in progress is polled every
:data:`POLL_S`.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np
import viser

from console.sim.map_folders import PLOTS, describe, map_folder, map_folders

#: How often the tab reads the chosen map's progress while it runs (s).
POLL_S = 2.0
NO_MAP = "(none yet)"
HELP = (
    "Stability maps over delay x stiffness x gains. Start one with `POST /api/maps` (see /docs) or run "
    "`python -m console map --help`; maps from the API appear here with their progress."
)


def _label(m: dict) -> str:
    controllers = ",".join(m["grid"]["controllers"])
    return f"{m['id']} · {controllers} · {m['cells_total']:,} cells · {m['status']}"


class MapsPanel:
    def __init__(self, server: viser.ViserServer, maps_dir: str | Path, *, container=None):
        self.server = server
        self.directory = Path(maps_dir)
        self._labels: dict[str, str] = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        gui = server.gui
        with container if container is not None else gui.add_folder("Maps"):
            gui.add_markdown(HELP)
            # Any: viser types the dropdown's value as read-only, though it sets it
            self.choice: Any = gui.add_dropdown("Map", (NO_MAP,))
            self.picture = gui.add_dropdown("Picture", PLOTS, initial_value="overview")
            self.refresh_button = gui.add_button("Refresh", hint="Read the maps directory again")
            self.status = gui.add_markdown("")
            self.image = gui.add_image(np.zeros((2, 2, 3), np.uint8), label="Map", visible=False)

        @self.refresh_button.on_click
        def _(_event) -> None:
            self.refresh()

        @self.choice.on_update
        def _(_event) -> None:
            self.show()

        @self.picture.on_update
        def _(_event) -> None:
            self.show()

        self.refresh()
        self._thread = threading.Thread(target=self._poll, name="maps-panel", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()

    def refresh(self) -> None:
        """List the maps again (newest first), keeping the chosen one when it is still there."""
        with self._lock:
            found = [describe(p.name, p) for p in map_folders(self.directory)]
            self._labels = {_label(m): m["id"] for m in found}
            keep = next((lbl for lbl, i in self._labels.items() if i == self._chosen_id()), None)
            options = tuple(self._labels) or (NO_MAP,)
            self.choice.options = options
            self.choice.value = keep or options[0]
        self.show()

    def _chosen_id(self) -> str | None:
        value = self.choice.value
        return self._labels.get(value) or (value.split(" · ")[0] if " · " in value else None)

    def show(self) -> None:
        """The chosen map's status and, when it finished, the chosen picture."""
        map_id = self._chosen_id()
        folder = map_folder(self.directory, map_id) if map_id else None
        if folder is None or map_id is None:
            self.status.content = f"*No maps in `{self.directory}` yet.*"
            self.image.visible = False
            return
        m = describe(map_id, folder)
        line = f"**{m['status']}**: {m['cells_done']:,} of {m['cells_total']:,} cells ({m['progress']:.0%})"
        summary = m.get("summary")
        if summary:
            rate = summary.get("cells_per_s")
            line += f"; {summary.get('seconds', 0.0):.1f} s" + (f", {rate:,.0f} cells/s" if rate else "")
            line += f"; simulation and two-port disagree on {summary.get('disagreements', 0)} cells"
            if summary.get("undetermined"):
                line += f"; {summary['undetermined']} cells too short to judge (longer duration_s)"
        elif m["status"] == "stopped":
            line += "; not finished: submitting the same grid (POST /api/maps) finishes it"
        self.status.content = line
        path = folder / "plots" / f"{self.picture.value}.png"
        if path.is_file():
            from PIL import Image

            with Image.open(path) as im:
                self.image.image = np.asarray(im.convert("RGB"))
            self.image.visible = True
        else:
            self.image.visible = False

    def _poll(self) -> None:
        known = len(self._labels)
        while not self._stop.wait(POLL_S):
            map_id = self._chosen_id()
            folder = map_folder(self.directory, map_id) if map_id else None
            try:
                count = len(map_folders(self.directory))
                active = folder is not None and describe(folder.name, folder)["status"] in (
                    "queued",
                    "running",
                )
                if count != known or active:
                    self.refresh()  # a new map, or the chosen one's progress
                known = count
            except Exception:  # a folder being written right now: read again next time
                continue
