"""Teleoperation controllers (report section 5.2) and their registry.

``CONTROLLERS`` maps a name to a :class:`Controller`; the passivity layer applies to any of them by name
suffix, ``"kff+tdpa"``, or with :func:`with_tdpa`. Sign convention and the step signatures: see
:mod:`console.teleop.controllers._base`.
"""

from __future__ import annotations

from collections.abc import Mapping

from console.teleop.controllers import four_channel, kff, pd, peff, rsc, wave
from console.teleop.controllers._base import NAMES, Controller
from console.teleop.controllers.tdpa import with_tdpa
from console.teleop.gains import Gains, GainSpec, validate

CONTROLLERS: dict[str, Controller] = {
    "pd": pd.CONTROLLER,
    "peff": peff.CONTROLLER,
    "kff": kff.CONTROLLER,
    "rsc": rsc.RSC,
    "kff_rsc": rsc.KFF_RSC,
    "wave": wave.CONTROLLER,
    "four_channel": four_channel.IDEAL,
    "four_channel_practical": four_channel.PRACTICAL,
}
assert tuple(CONTROLLERS) == NAMES

TDPA_SUFFIX = "+tdpa"


def get_controller(name: str) -> Controller:
    """Controller by registry name, optionally with the ``+tdpa`` suffix for the passivity layer."""
    base, tdpa = (name[: -len(TDPA_SUFFIX)], True) if name.endswith(TDPA_SUFFIX) else (name, False)
    if base not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; known: {sorted(CONTROLLERS)} (optionally +tdpa)")
    ctrl = CONTROLLERS[base]
    return with_tdpa(ctrl) if tdpa else ctrl


def gain_specs(name: str) -> tuple[GainSpec, ...]:
    return get_controller(name).gains


def validate_gains(name: str, gains: Mapping[str, object] | None = None) -> Gains:
    """Defaults filled in and every gain checked against the controller's schema (ValueError otherwise)."""
    return validate(name, gain_specs(name), gains)


__all__ = [
    "CONTROLLERS",
    "NAMES",
    "Controller",
    "gain_specs",
    "get_controller",
    "validate_gains",
    "with_tdpa",
]
