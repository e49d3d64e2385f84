"""The Palpation tab: the taxel frames the master receives, the stiffness map built so far, the scene.

While a palpation scene is set (``PATCH /api/tissue``, or this tab's dropdown) the tab shows the latest
taxel frame the master received as a heat map with its colour bar (kPa), the frame's age and its peak,
refreshed at :data:`PRESSURE_RATE_HZ` when a new frame came; and the accumulated stiffness map
(``ReadTactileMap``, as ``GET /api/tactile/map`` reads it) every :data:`MAP_PERIOD_S`, drawn in the tab and
painted on the tissue where the tool pressed (:mod:`console.ui.tactile_view`). The dropdown and the Reveal
button send ``SetTissueScene``: the instructor's command, refused (and the browser told) for others.
"""

from __future__ import annotations

import math
import secrets
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from console.sim.client import LoopError
from console.sim.commands import ReadTactileMap, SetTissueScene
from console.ui import tactile_view as tv
from console.ui.bindings import PENDING_S, ConfigBindings

#: The heat map's refresh rate (Hz): a new picture per frame would flood a browser for nothing.
PRESSURE_RATE_HZ = 10.0
#: The stiffness map's refresh period (s): it fills as the tool moves, not per frame.
MAP_PERIOD_S = 1.0
#: The colour bar's top is the round value above the highest peak of the frames shown this long (s): it
#: rises with a harder press at once and comes down a while after it, so one spike does not dim the rest.
BAR_WINDOW_S = 5.0
#: How long the publisher waits for the map (s) before trying again next period.
MAP_TIMEOUT_S = 0.5
SCENES = ("default", "uniform", "single-inclusion", "two-inclusions", "vessel", "random")
NO_SCENE_NOTE = "No palpation scene: PATCH /api/tissue (or the scene dropdown) sets one"
ABOUT = (
    "*Top: the pressure over the tool's face as the master receives it (8 x 8 taxels, one backward delay "
    "late). Bottom: the tissue's stiffness relative to the plain layer where the tool has pressed, "
    "dark 1 to bright stiffest, grey unpressed; also painted on the tissue.*"
)


class PalpationPanel:
    """The tab's widgets and the painted map; :meth:`sync` is the publisher's per frame."""

    def __init__(
        self,
        server: viser.ViserServer,
        bindings: ConfigBindings,
        loop,
        *,
        container=None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.bindings = bindings
        self.loop = loop
        self.clock = clock
        self.painted = tv.PaintedMap(server)
        self._frame_time: float | None = None  # the shown frame's time stamp
        self._frame_at = -math.inf  # when the heat map last changed (clock)
        self._map_at = -math.inf
        self._map_rows: list | None = None
        self._fetched: dict | None = None  # a map read ahead of the next sync
        self._scene_key: tuple | None = None
        self._touched = -math.inf  # when a browser last chose a scene (clock)
        self.top_kpa = tv.MIN_TOP_KPA
        self.peak_kpa = 0.0
        self._peaks: deque[tuple[float, float]] = deque()  # (clock, peak) of the frames shown lately
        self.frames_drawn = 0  # heat maps sent (tests)
        gui = server.gui
        with container if container is not None else gui.add_folder("Palpation"):
            # Any: viser's stubs declare an input's value read-only, though it is set to show a change.
            self.scene: Any = gui.add_dropdown(
                "Scene", SCENES, initial_value="default",
                hint="A tissue patch with buried stiff inclusions (random: hidden until revealed); "
                "default: the console's own tissue",
            )  # fmt: skip
            self.reveal = gui.add_button("Reveal", hint="Show the random scene's inclusions", visible=False)
            self.note = gui.add_markdown(NO_SCENE_NOTE)
            self.about = gui.add_markdown(ABOUT, visible=False)
            self.readout = gui.add_markdown("", visible=False)
            self.pressure = gui.add_image(tv.blank(), label="Pressure (kPa)", format="png", visible=False)
            self.bar = gui.add_image(tv.color_bar(), label="Colour bar", format="png", visible=False)
            self.bar_text = gui.add_markdown(self._bar_text(), visible=False)
            self.map_image = gui.add_image(tv.blank(), label="Stiffness map", format="png", visible=False)
            self.map_text = gui.add_markdown("", visible=False)
        self._shown = (self.about, self.readout, self.pressure, self.bar, self.bar_text, self.map_image,
                       self.map_text)  # fmt: skip
        self._visible = False

        @self.scene.on_update
        def _(event) -> None:
            if not self.bindings.syncing:
                self.choose(str(self.scene.value), event.client)

        @self.reveal.on_click
        def _(event) -> None:
            self.bindings.call(SetTissueScene({"reveal": True}), event.client)

    # commands ---------------------------------------------------------------------------------------
    def choose(self, scene: str, client=None) -> bool:
        """Set ``scene`` (a random one with a fresh seed); False when the loop refused it."""
        self._touched = self.clock()
        patch: dict[str, Any] = {"scene": scene}
        if scene == "random":
            patch["seed"] = secrets.randbelow(2**32)
        return self.bindings.call(SetTissueScene(patch), client)

    # per frame --------------------------------------------------------------------------------------
    def sync(self, snap: dict) -> None:
        palpation = (snap.get("tissue") or {}).get("palpation")
        tactile = snap.get("tactile")
        self._sync_scene(palpation)
        if tactile is None or palpation is None:
            self._show(False)
            return
        self._show(True)
        key = (snap["tissue"].get("revision"), palpation["scene"])
        if key != self._scene_key:  # a new scene: a new map, a new colour bar
            self._scene_key = key
            self.top_kpa, self.peak_kpa = tv.MIN_TOP_KPA, 0.0
            self._peaks.clear()
            self._frame_time, self._map_rows, self._map_at, self._fetched = None, None, -math.inf, None
            self.bar_text.content = self._bar_text()
        now = self.clock()
        if now - self._frame_at >= 1.0 / PRESSURE_RATE_HZ:
            self._show_frame(tactile, now)
        m, self._fetched = (self._fetched or self.read_map(snap)), None
        if m is not None:
            self._show_map(m, palpation)

    def read_map(self, snap: dict) -> dict | None:
        """The stiffness map from the loop when one is due (a scene set, :data:`MAP_PERIOD_S` since the last
        read), kept for the next :meth:`sync`; the publisher calls this before its atomic frame, so that the
        wait for the loop's answer holds up no other sender."""
        now = self.clock()
        if snap.get("tactile") is None or now - self._map_at < MAP_PERIOD_S:
            return None
        self._map_at = now
        try:
            self._fetched = self.loop.call(ReadTactileMap(), timeout_s=MAP_TIMEOUT_S)
        except LoopError:
            self._fetched = None  # the scene went meanwhile, or the loop is busy: the next period asks again
        return self._fetched

    def _sync_scene(self, palpation: dict | None) -> None:
        scene = "default" if palpation is None else palpation["scene"]
        hidden = palpation is not None and not palpation.get("revealed", True)
        self.reveal.visible = hidden
        if scene in SCENES and scene != self.scene.value and self.clock() - self._touched > PENDING_S:
            with self.bindings.quiet():
                self.scene.value = scene

    def _show(self, on: bool) -> None:
        if on == self._visible:
            return
        self._visible = on
        self.note.visible = not on
        for handle in self._shown:
            handle.visible = on
        if not on:
            self.painted.clear()
            self._scene_key = None

    def _show_frame(self, tactile: dict, now: float) -> None:
        rows = tactile.get("pressure_kpa")
        if rows is None:
            self.readout.content = "No frame has reached the master yet."
            return
        if tactile.get("time_s") == self._frame_time:
            return  # the same frame: the picture stands (its age is said with the next one)
        self._frame_time = tactile.get("time_s")
        self._frame_at = now
        p = np.asarray(rows, dtype=float)
        self.peak_kpa = float(np.nanmax(p)) if p.size else 0.0
        peaks = self._peaks
        peaks.append((now, self.peak_kpa))
        while peaks[0][0] < now - BAR_WINDOW_S:
            peaks.popleft()
        top = tv.nice_top_kpa(max(peak for _t, peak in peaks))
        if top != self.top_kpa:
            self.top_kpa = top
            self.bar_text.content = self._bar_text()
        self.pressure.image = tv.heat_map(p, self.top_kpa)
        self.frames_drawn += 1
        age = tactile.get("age_ms")
        age_text = f"{age:.0f} ms old" if age is not None else "age unknown"
        self.readout.content = f"Frame {age_text}; peak **{self.peak_kpa:.1f} kPa**."

    def _show_map(self, m: dict, palpation: dict) -> None:
        rows = m["stiffness_ratio"]
        if rows == self._map_rows:
            return
        self._map_rows = rows
        picture = tv.stiffness_picture(rows)
        self.map_image.image = picture
        ratio = tv.ratio_grid(rows)
        seen = np.isfinite(ratio)
        if seen.any():
            self.map_text.content = (
                f"{int(seen.sum())} cells of {m['spacing_m'] * 1e3:g} mm pressed; stiffest "
                f"{float(ratio[seen].max()):.1f} times the layer."
            )
        else:
            self.map_text.content = "Press the tissue to build the map."
        self.painted.show(m, picture, palpation["patch"]["origin_m"])

    def _bar_text(self) -> str:
        return f"0 kPa (dark) to {self.top_kpa:g} kPa (bright)"
