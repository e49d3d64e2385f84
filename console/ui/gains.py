"""Gain sliders built from the running controller's ``gains_schema``, rebuilt when the controller changes.

The rebuild follows the loop's config, not the dropdown: a controller chosen in one browser or over the REST
API rebuilds the sliders in every browser once the loop runs it.
"""

from __future__ import annotations

import math
from typing import Any

import viser

from console.ui.bindings import Binding, ConfigBindings


def slider_step(lo: float, hi: float) -> float:
    """A round step giving a few hundred positions over ``[lo, hi]``."""
    span = hi - lo
    if span <= 0:
        return 1.0
    return 10.0 ** math.floor(math.log10(span / 200.0))


def gains_schema(controller) -> tuple:
    """The controller's tuple of gain specs (``gains_schema``; ``gains`` in older registries)."""
    schema = getattr(controller, "gains_schema", None)
    if schema is None:
        schema = getattr(controller, "gains", ())
    return tuple(schema or ())


#: Unit words that start a gain name's unit suffix (``kp_n_per_m`` -> ``kp``): the label shows the unit text.
_UNIT_WORDS = {"n", "m", "s", "kg", "rad", "ms", "hz", "j", "w", "per"}
#: A slider whose default sits below this fraction of its travel is unusable: such gains get a number box.
_SLIDER_MIN_FRACTION = 0.02


def gain_label(spec) -> str:
    words = spec.name.split("_")
    cut = next((i for i, w in enumerate(words) if i > 0 and w in _UNIT_WORDS), len(words))
    base = "_".join(words[:cut])
    unit = spec.unit if spec.unit not in ("", "1", "-") else ""
    return f"{base} ({unit})" if unit else base


def wide(spec) -> bool:
    """Whether the range spans too many multiples of the default for a slider (kp up to 2e5 N/m)."""
    span = float(spec.max) - float(spec.min)
    return float(spec.default) > 0 and float(spec.default) < _SLIDER_MIN_FRACTION * span


class GainSliders:
    def __init__(self, server: viser.ViserServer, bindings: ConfigBindings, controllers: dict[str, Any]):
        self._server = server
        self._bindings = bindings
        self._controllers = controllers
        self.folder = server.gui.add_folder("Gains")
        self.controller: str | None = None
        self.sliders: dict[str, viser.GuiInputHandle] = {}
        self._bound: list[Binding] = []
        self._empty: viser.GuiMarkdownHandle | None = None

    def rebuild(self, controller: str, gains: dict[str, float]) -> None:
        for b in self._bound:
            self._bindings.unbind(b)
        for handle in self.sliders.values():
            handle.remove()
        if self._empty is not None:
            self._empty.remove()
            self._empty = None
        self._bound, self.sliders = [], {}
        self.controller = controller
        schema = gains_schema(self._controllers.get(controller))
        with self.folder:
            if not schema:
                self._empty = self._server.gui.add_markdown(f"*{controller} has no gains.*")
            for spec in schema:
                lo, hi = float(spec.min), float(spec.max)
                value = float(gains.get(spec.name, spec.default))
                value = min(max(value, lo), hi)
                if wide(spec):
                    handle = self._server.gui.add_number(
                        gain_label(spec),
                        value,
                        min=lo,
                        max=hi,
                        step=slider_step(0.0, value),
                        hint=spec.help or None,
                    )
                else:
                    handle = self._server.gui.add_slider(
                        gain_label(spec), lo, hi, slider_step(lo, hi), value, hint=spec.help or None
                    )
                self.sliders[spec.name] = handle
                self._bound.append(self._bindings.bind(handle, ("gains", spec.name), to_cfg=float))

    def sync(self, config: dict) -> bool:
        """Rebuild when the loop runs another controller; returns whether it did."""
        if config.get("controller") != self.controller:
            self.rebuild(config["controller"], config.get("gains", {}))
            return True
        return False
