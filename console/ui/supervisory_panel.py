"""The Supervisory tab: the control mode, the predictive display, and plans picked on the tissue.

The mode (direct, shared, supervisory) and the predictive display are fields of the live config, bound like
every config widget (:class:`~console.ui.bindings.ConfigBindings`). In the supervisory mode the operator picks
waypoints with plain clicks on the drawn tissue while "Pick waypoints" is on (:mod:`console.ui.picking`: the
ray onto the tissue patch, lifted a little off it; on a reconstructed mesh used as the tissue, which the scene
draws as a surface and not as a patch, the loop's own surface answers, ``TissueHit``); every waypoint gets the
plan's settings (speed, press force, hold, tolerance). Run submits them (``SubmitPlan``, as ``POST
/api/plans`` does), Abort aborts the plan (``AbortPlan``), Clear forgets the picked points. Progress comes
from the snapshot's ``plan``, as the master knows it (the slave's reports come one backward delay late): a
line of text, and the markers (under :data:`~console.ui.scene.WAYPOINTS`, seen in the lab's and the operator's
views) coloured by each waypoint's state. A refused plan shows why, with the index of the refused waypoint,
and that marker red.

In the shared mode a line says whether the slave has confirmed the master's last command, and how long ago.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from console.sim.commands import AbortPlan, SubmitPlan, TissueHit
from console.sim.liveconfig import CONTROL_MODES
from console.ui import layout, picking
from console.ui.bindings import ConfigBindings
from console.ui.frames import wxyz_position
from console.ui.phantom import PHANTOM_NOTE
from console.ui.scene import WAYPOINTS
from console.ui.tissue import Patch

#: A waypoint marker's radius (m).
MARKER_RADIUS_M = 0.002
#: Marker colours by waypoint state (``draft``: picked, not submitted; ``refused``: the plan's refusal).
MARKER_COLORS = {
    "draft": (240, 240, 240),
    "pending": (160, 160, 170),
    "running": (250, 200, 60),
    "reached": (60, 200, 90),
    "failed": (235, 60, 40),
    "aborted": (110, 110, 120),
    "refused": (235, 60, 40),
}
#: Operating states in which the slave holds still until an Enable: a plan sent then fails at once.
HELD_MODES = ("holding",)
#: Plan states in which the slave may still move.
ACTIVE_STATES = ("queued", "sent", "running")
#: The plan settings: (key, label, unit to SI, min, max, step, initial, hint), in the GUI's units.
SETTINGS = (
    ("speed_m_s", "Speed (mm/s)", 1e-3, 0.1, 50.0, 0.1, 10.0, "Top speed of each move"),
    ("press_n", "Press force (N)", 1.0, 0.0, 5.0, 0.05, 0.0, "At each waypoint press the tissue this hard "
     "(0: no press); below the force bound"),
    ("hold_s", "Hold (s)", 1.0, 0.0, 10.0, 0.1, 0.5, "Stay at each waypoint (pressing) this long"),
    ("tolerance_m", "Tolerance (mm)", 1e-3, 0.1, 10.0, 0.1, 1.0, "A waypoint is reached within this"),
    ("lift_m", "Pick above the tissue (mm)", 1e-3, 0.0, 10.0, 0.1, 1.0, "A picked point sits this far off "
     "the drawn surface, along its normal"),
)  # fmt: skip
_REFUSED_INDEX = re.compile(r"waypoints\.(\d+)")


class SupervisoryPanel:
    """The tab's widgets and markers. ``tissue_patch()`` is the drawn tissue (the scene's), picks land on."""

    def __init__(
        self,
        server: viser.ViserServer,
        bindings: ConfigBindings,
        config: dict,
        tissue_patch: Callable[[], Patch | None],
        *,
        container=None,
    ):
        self.server = server
        self.bindings = bindings
        self._tissue_patch = tissue_patch
        self._lock = threading.Lock()  # the picked points and the plan's outcome
        self._draw_lock = threading.Lock()  # the markers: the publisher and a browser's callback both draw
        #: Picked waypoints (fulcrum frame, m), in order.
        self.points: list[np.ndarray] = []
        self.submitted_id: int | None = None  # the plan this panel submitted last
        self.refusal: tuple[int | None, str] | None = None  # (waypoint index, why) of the last refusal
        self._plan: dict | None = None
        self._robot_mode = "following"  # the snapshot's operating state
        self._markers: list[Any] = []
        self._marker_key: tuple | None = None
        #: Signed-in browsers (console.ui.control_lease.Signer): an observer's click picks nothing (the
        #: picked points are one list for every browser, as the panel is).
        self.signer: Any = None
        gui = server.gui
        wxyz, position = wxyz_position(layout.T_WORLD_FULCRUM)
        self.root = server.scene.add_frame(WAYPOINTS, show_axes=False, wxyz=wxyz, position=position)
        with container if container is not None else gui.add_folder("Supervisory"):
            self.mode = gui.add_dropdown(
                "Control mode", CONTROL_MODES, initial_value=str(config.get("mode", "direct")),
                hint="direct: teleoperation; shared: direct, with the slave's confirmation of each command; "
                "supervisory: the slave runs plans of waypoints",
            )  # fmt: skip
            bindings.bind(self.mode, ("mode",))
            self.predictive: Any = gui.add_checkbox(
                "Predictive display", bool(config.get("predictive_display", False)),
                hint="A phantom of the slave where the master commands it now, before the delay",
            )  # fmt: skip
            bindings.bind(self.predictive, ("predictive_display",))
            self.note = gui.add_markdown(f"*{PHANTOM_NOTE}*")
            self.assist = gui.add_markdown("", visible=False)
            with gui.add_folder("Plan") as self.plan_folder:
                self.pick: Any = gui.add_checkbox(
                    "Pick waypoints", False, hint="While on, a click on the tissue adds a waypoint there"
                )
                self.settings: dict[str, Any] = {}
                for key, label, _unit, lo, hi, step, initial, hint in SETTINGS:
                    self.settings[key] = gui.add_number(label, initial, min=lo, max=hi, step=step, hint=hint)
                self.actions = gui.add_button_group("Plan", ("Run", "Abort", "Clear"))
                self.progress = gui.add_markdown(self._progress_text())
        self._click: Callable | None = None

        @self.pick.on_update
        def _(_event) -> None:
            self._listen(bool(self.pick.value))

        @self.actions.on_click
        def _(event) -> None:
            {"Run": self.run, "Abort": self.abort, "Clear": self.clear}[event.target.value](event.client)

    # picking ----------------------------------------------------------------------------------------
    def _listen(self, on: bool) -> None:
        """Plain clicks in the scene pick waypoints while ``on`` (shift+click stays the scope's look-at)."""
        scene = self.server.scene
        if on and self._click is None:

            def click(event) -> None:
                self.pick_ray(event.ray_origin, event.ray_direction, event.client)

            self._click = scene.on_click()(click)
        elif not on and self._click is not None:
            scene.remove_click_callback(self._click)
            self._click = None

    def pick_ray(self, origin_world, direction_world, client=None) -> np.ndarray | None:
        """A click's ray (viser's world frame): a waypoint where it meets the drawn tissue (None: a miss,
        and that browser told)."""
        from console.ui.camera_panel import fulcrum_ray

        if self.signer is not None and self.signer.refuses(client, "operator", "picking waypoints"):
            return None
        origin, direction = fulcrum_ray(origin_world, direction_world)
        point = self._hit(origin, direction, client)
        if point is None:
            self.bindings.notify(client, None, "the click missed the tissue: no waypoint added")
            return None
        self.add_point(point)
        return point

    def add_over(self, target_fulcrum_m, client=None) -> np.ndarray | None:
        """A waypoint above a point under the tissue (an overlay's target): where the line from the trocar
        (the fulcrum, through which the instrument reaches) to it meets the drawn tissue, lifted as a pick
        is (None: the line misses the tissue, and that browser told)."""
        target = np.asarray(target_fulcrum_m, dtype=float)
        distance = float(np.linalg.norm(target))
        point = None
        if distance > 0.0:
            point = self._hit(np.zeros(3), target / distance, client)
        if point is None:
            self.bindings.notify(client, None, "the line from the trocar to the target misses the tissue")
            return None
        self.add_point(point)
        return point

    def _hit(self, origin, direction, client) -> np.ndarray | None:
        """The lifted pick where a ray (fulcrum frame) meets the tissue: the drawn patch's triangles, or
        for a tissue the scene draws no patch of (a reconstructed mesh), the loop's surface (TissueHit)."""
        lift = self._si("lift_m")
        patch = self._tissue_patch()
        if patch is not None:
            return picking.pick(patch, origin, direction, lift)
        ray = TissueHit(tuple(float(x) for x in origin), tuple(float(x) for x in direction))  # type: ignore[arg-type]
        answer, error = self.bindings.ask(ray, client, quiet=True)
        if error is not None or not isinstance(answer, dict):
            return None
        return np.asarray(answer["point_m"], dtype=float) + lift * np.asarray(answer["normal"], dtype=float)

    def add_point(self, point_fulcrum_m) -> None:
        with self._lock:
            self.points.append(np.asarray(point_fulcrum_m, dtype=float).copy())
            self.refusal = None
        self._redraw()

    # actions ----------------------------------------------------------------------------------------
    def waypoints(self) -> list[dict]:
        """The picked points as a plan's waypoints, each with the plan's settings (SI units)."""
        press = self._si("press_n")
        common: dict[str, Any] = {
            "speed_m_s": self._si("speed_m_s"),
            "hold_s": self._si("hold_s"),
            "tolerance_m": self._si("tolerance_m"),
        }
        if press > 0:
            common["press_n"] = press
        with self._lock:
            return [{"position_m": [float(x) for x in p], **common} for p in self.points]

    def run(self, client=None) -> bool:
        """Submit the picked waypoints as a plan; a refusal is shown with the refused waypoint."""
        waypoints = self.waypoints()
        if not waypoints:
            self.bindings.notify(client, None, "pick waypoints on the tissue first")
            return False
        answer, error = self.bindings.ask(SubmitPlan(waypoints), client)
        with self._lock:
            if error is not None:
                found = _REFUSED_INDEX.match(str(error.field or ""))
                self.refusal = (int(found.group(1)) if found else None, str(error))
            else:
                self.refusal = None
                self.submitted_id = int(answer["id"])
                self._plan = answer
        self._redraw()
        return error is None

    def abort(self, client=None) -> bool:
        plan_id = self.submitted_id if self.submitted_id is not None else (self._plan or {}).get("id")
        if plan_id is None:
            self.bindings.notify(client, None, "no plan to abort")
            return False
        return self.bindings.call(AbortPlan(int(plan_id)), client)

    def clear(self, _client=None) -> None:
        with self._lock:
            self.points = []
            self.submitted_id = None
            self.refusal = None
        self._redraw()

    # per frame --------------------------------------------------------------------------------------
    def sync(self, snap: dict) -> None:
        """The progress line, the markers' colours and the shared mode's line from a snapshot."""
        mode = snap["config"].get("mode", "direct")
        self._plan = snap.get("plan")
        self._robot_mode = str(snap.get("mode", "following"))
        self.plan_folder.visible = mode == "supervisory"
        assist = snap.get("assist")
        self.assist.visible = mode == "shared" and assist is not None
        if mode == "shared" and assist is not None:
            _set(self.assist, assist_text(assist))
        self._redraw()

    def _redraw(self) -> None:
        with self._draw_lock:
            self._draw()

    def _draw(self) -> None:
        with self._lock:
            points, states = self._shown()
            text = self._progress_text()
        _set(self.progress, text)
        key = tuple(tuple(np.round(p, 6)) for p in points)
        if key != self._marker_key:
            for m in self._markers:
                m.remove()
            self._markers = [
                self.server.scene.add_icosphere(
                    f"{WAYPOINTS}/waypoint_{i}",
                    MARKER_RADIUS_M,
                    MARKER_COLORS["draft"],
                    position=tuple(p),
                    cast_shadow=False,
                    receive_shadow=False,
                )
                for i, p in enumerate(points)
            ]
            self._marker_key = key
        for marker, state in zip(self._markers, states, strict=True):
            color = MARKER_COLORS.get(state, MARKER_COLORS["draft"])
            if tuple(marker.color) != color:
                marker.color = color

    def _shown(self) -> tuple[list[np.ndarray], list[str]]:
        """The points the markers show and their states: the picked ones, coloured by the plan they were
        submitted as; with none picked, an active plan's (e.g. one from the REST API)."""
        plan = self._plan
        if self.points:
            states = ["draft"] * len(self.points)
            if plan is not None and plan.get("id") == self.submitted_id:
                states = [wp["state"] for wp in plan["waypoints"]][: len(self.points)]
                states += ["draft"] * (len(self.points) - len(states))
            if self.refusal is not None and self.refusal[0] is not None and self.refusal[0] < len(states):
                states[self.refusal[0]] = "refused"
            return list(self.points), states
        if plan is not None and plan["state"] in ACTIVE_STATES:
            return [np.asarray(wp["position_m"]) for wp in plan["waypoints"]], [
                wp["state"] for wp in plan["waypoints"]
            ]
        return [], []

    def _progress_text(self) -> str:
        if self.refusal is not None:
            return f"**Plan refused**: {self.refusal[1]}"
        lines = [f"{len(self.points)} waypoint(s) picked."]
        if self._plan is not None:
            lines.append(plan_text(self._plan))
        elif not self.points:
            lines = ["No plan yet: turn on *Pick waypoints*, click the tissue, then Run."]
        if self._robot_mode in HELD_MODES and not (self._plan and self._plan["state"] in ACTIVE_STATES):
            lines.append(f"The robot is **{self._robot_mode}**: a plan stops at once; Enable first.")
        return "\n\n".join(lines)

    def _si(self, key: str) -> float:
        unit = next(s[2] for s in SETTINGS if s[0] == key)
        return float(self.settings[key].value) * unit


def plan_text(plan: dict) -> str:
    """A plan's progress as the master knows it: its state, the current waypoint, force, per-waypoint."""
    n = len(plan["waypoints"])
    head = f"Plan {plan['id']}: **{plan['state']}**"
    if plan["state"] in ACTIVE_STATES:
        head += f", waypoint {plan['current_waypoint']} of 0..{n - 1} ({plan['phase']})"
    head += f", force {max(float(plan['normal_force_n']), 0.0):.2f} N"  # not -0.00
    if plan.get("failure"):
        head += f"; {plan['failure']}"
    each = " · ".join(
        f"{wp['index']} {wp['state']}" + (f" ({wp['peak_force_n']:.2f} N)" if wp["peak_force_n"] > 0 else "")
        for wp in plan["waypoints"]
    )
    return f"{head}\n\n{each}"


def assist_text(assist: dict) -> str:
    """The shared mode's line: has the slave confirmed the master's last command, and how long ago."""
    if not assist.get("confirmed"):
        return "Last command: **not yet confirmed** by the slave."
    age = assist.get("confirmation_age_s")
    trip = assist.get("round_trip_s")
    ago = f", {age:.1f} s ago" if age is not None else ""
    rt = f" (round trip {1e3 * trip:.0f} ms)" if trip is not None else ""
    return f"Last command: **confirmed** by the slave{ago}{rt}."


def _set(markdown, text: str) -> None:
    if markdown.content != text:
        markdown.content = text
