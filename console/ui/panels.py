"""The control panel: run buttons, controller and gains, delays, scale, safety and tissue.

Every widget is bound to a field of the loop's live config (:mod:`console.ui.bindings`): a change sends a
patch to the running loop and the loop's answer is what every browser then shows. Units in the labels are
the GUI's (ms, %, N); the config keeps SI-suffixed fields.
"""

from __future__ import annotations

from typing import Any

import viser

from console.config import RELEASE_MARGIN_M
from console.sim.commands import Clutch, Enable, EStop, PatchConfig, Reset
from console.sim.liveconfig import RANGES
from console.ui.bindings import ConfigBindings
from console.ui.gains import GainSliders

#: The clutch button's label, by whether the master is clutched now; its hint.
CLUTCH_LABELS = {False: "Clutch: free the master", True: "Release clutch: re-engage"}
CLUTCH_HINT = "The slave holds while the master moves; release re-engages"


def drive_command(name: str, clutched: bool):
    """The command of a driving button: ``enable``, ``reset`` or ``clutch`` (pressed while clutched, the
    clutch re-engages: the loop re-aligns the offset, so the slave does not jump)."""
    if name == "enable":
        return Enable()
    if name == "reset":
        return Reset()
    assert name == "clutch", name
    return Clutch(engaged=clutched)


def _range(key: str) -> tuple[float, float]:
    lo, hi, _ = RANGES[key]
    return float(lo), float(hi)


class ControlPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        bindings: ConfigBindings,
        controllers: dict[str, Any],
        config: dict,
        drive_per_browser: bool = False,
    ):
        self._server = server
        self._bindings = bindings
        self._controllers = controllers
        # Signed-in browsers get Reset, Enable and the clutch in their own Control box
        # (console.ui.control_lease), where they are disabled for a browser that may not drive.
        self._drive_here = not drive_per_browser
        self.clutch: Any = None
        self._running = bool(config["running"])
        self._mode = "following"
        gui = server.gui
        self._add_run_buttons(gui)
        self.tabs = gui.add_tab_group()
        self.tab_teleop = self.tabs.add_tab("Teleoperation")
        self.tab_safety = self.tabs.add_tab("Safety")
        self.tab_plots = self.tabs.add_tab("Plots")
        with self.tab_teleop:
            self._add_teleop(gui, config)
        with self.tab_safety:
            self._add_safety(gui, config)

    # building ---------------------------------------------------------------------------------------
    def _add_run_buttons(self, gui) -> None:
        b = self._bindings
        self.run_group = gui.add_button_group("Run", self._run_options("Pause"))
        self.estop = gui.add_button("E-STOP", color="red", hint="Latch an emergency stop: the slave holds")
        if self._drive_here:
            self.clutch = gui.add_button(CLUTCH_LABELS[False], hint=CLUTCH_HINT)

            @self.clutch.on_click
            def _(event: viser.GuiEvent) -> None:
                b.call(drive_command("clutch", self._mode == "clutched"), event.client)

        @self.run_group.on_click
        def _(event: viser.GuiEvent) -> None:
            choice = event.target.value
            if choice in ("Pause", "Start"):
                b.call(PatchConfig({"running": choice == "Start"}), event.client)
            elif choice in ("Reset", "Enable"):
                b.call(drive_command(choice.lower(), self._mode == "clutched"), event.client)

        @self.estop.on_click
        def _(event: viser.GuiEvent) -> None:
            b.call(EStop("e-stop pressed in the browser"), event.client)

    def _run_options(self, first: str) -> tuple[str, ...]:
        return (first, "Reset", "Enable") if self._drive_here else (first,)

    def _add_teleop(self, gui, config: dict) -> None:
        b = self._bindings
        names = sorted(self._controllers)
        current = config["controller"] if config["controller"] in names else names[0]
        self.controller = gui.add_dropdown("Controller", names, initial_value=current)
        b.bind(self.controller, ("controller",))
        self.controller_help = gui.add_markdown(self._controller_text(current))
        self.gains = GainSliders(self._server, b, self._controllers)
        self.gains.rebuild(config["controller"], config.get("gains", {}))
        self.tdpa = gui.add_checkbox(
            "Passivity controller (TDPA)",
            bool(config["tdpa"]),
            hint="Time-domain passivity observer/controller",
        )
        b.bind(self.tdpa, ("tdpa",))
        lo, hi = _range("scale")
        self.scale = gui.add_number(
            "Motion scale (slave/master)", float(config["scale"]), min=lo, max=hi, step=0.01
        )
        b.bind(self.scale, ("scale",), to_cfg=float)
        with gui.add_folder("Communication"):
            self.delay_linked = gui.add_checkbox("Same delay both ways", bool(config["delay_linked"]))
            b.bind(self.delay_linked, ("delay_linked",))
            lo, hi = _range("delay_ms")
            delay = config["delay_ms"]
            self.delay_forward = gui.add_slider(
                "Delay master→slave (ms)", int(lo), int(hi), 1, int(delay["forward"])
            )
            b.bind(self.delay_forward, ("delay_ms", "forward"), to_gui=int, to_cfg=int)
            self.delay_backward = gui.add_slider(
                "Delay slave→master (ms)", int(lo), int(hi), 1, int(delay["backward"])
            )
            b.bind(self.delay_backward, ("delay_ms", "backward"), to_gui=int, to_cfg=int)
            lo, hi = _range("jitter_ms")
            self.jitter = gui.add_slider("Jitter (ms)", lo, hi, 0.5, float(config["jitter_ms"]))
            b.bind(self.jitter, ("jitter_ms",), to_cfg=float)
            lo, hi = _range("loss")
            self.loss = gui.add_slider(
                "Packet loss (%)", 100 * lo, 100 * hi, 0.5, 100 * float(config["loss"])
            )
            b.bind(self.loss, ("loss",), to_gui=lambda v: 100.0 * v, to_cfg=lambda v: float(v) / 100.0)

    def _add_safety(self, gui, config: dict) -> None:
        b = self._bindings
        s = config["safety"]
        self.safety_enabled = gui.add_checkbox(
            "Force-bounding safety layer", bool(s["enabled"]), hint="Report ch. 6: least restrictive bound"
        )
        b.bind(self.safety_enabled, ("safety", "enabled"))
        lo, hi = _range("f_min_n")
        release_mm = 1e3 * RELEASE_MARGIN_M
        self.f_min = gui.add_slider(
            "F_min: keep contact (N)", lo, hi, 0.1, float(s["f_min_n"]),
            hint=f"In contact the layer keeps at least this force on the tissue; it lets go once the handle "
            f"is {release_mm:g} mm (slave units) off the surface, or under the clutch; 0 keeps none",
        )  # fmt: skip
        b.bind(self.f_min, ("safety", "f_min_n"), to_cfg=float)
        lo, hi = _range("f_max_n")
        self.f_max = gui.add_slider("F_max: force bound (N)", lo, hi, 0.1, float(s["f_max_n"]))
        b.bind(self.f_max, ("safety", "f_max_n"), to_cfg=float)
        lo, hi = _range("stiffness_n_per_m")
        self.stiffness = gui.add_number(
            "Tissue stiffness (N/m)", float(config["tissue"]["stiffness_n_per_m"]), min=lo, max=hi, step=10.0
        )
        b.bind(self.stiffness, ("tissue", "stiffness_n_per_m"), to_cfg=float)

    def _controller_text(self, name: str) -> str:
        spec = self._controllers.get(name)
        text = next((getattr(spec, a) for a in ("summary", "title", "label") if getattr(spec, a, None)), "")
        return f"*{text}*" if text else ""

    # per frame --------------------------------------------------------------------------------------
    def sync(self, snap: dict) -> None:
        """Show the loop's config and operating state (called by the publisher)."""
        config = snap["config"]
        self._mode = snap["mode"]
        with self._bindings.quiet():
            if self.gains.sync(config):
                self.controller_help.content = self._controller_text(config["controller"])
            self._bindings.sync(config)
            running = bool(config["running"])
            if running != self._running:
                self._running = running
                self.run_group.options = self._run_options("Pause" if running else "Start")
            if self.clutch is not None:
                self.clutch.label = CLUTCH_LABELS[self._mode == "clutched"]
