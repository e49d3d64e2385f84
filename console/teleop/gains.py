"""Gain schemas and their validation.

Each controller declares a tuple of :class:`GainSpec`; :func:`validate` fills defaults, rejects unknown names
and checks ranges element-wise, so a gain may be a scalar or an array broadcasting to ``(*batch, n_axes)``
(a sweep over configurations).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GainSpec:
    """One tunable: name with unit suffix, unit text, inclusive range, default and a help line."""

    name: str
    unit: str
    min: float
    max: float
    default: float
    help: str

    def __post_init__(self) -> None:
        if not self.min <= self.default <= self.max:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")


Gains = dict[str, float | np.ndarray]


def validate(
    controller: str, specs: tuple[GainSpec, ...], gains: Mapping[str, object] | None = None
) -> Gains:
    """Complete ``gains`` with defaults and check them against ``specs``.

    Raises ValueError naming the controller, the gain and its allowed range for an out-of-range or
    non-finite value, and listing the known names for an unknown one. Scalars come back as floats, arrays as
    float arrays.
    """
    gains = dict(gains or {})
    known = {s.name: s for s in specs}
    unknown = sorted(set(gains) - set(known))
    if unknown:
        raise ValueError(f"{controller}: unknown gain(s) {unknown}; known: {sorted(known)}")
    out: Gains = {}
    for s in specs:
        value = gains.get(s.name, s.default)
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)) or np.any(arr < s.min) or np.any(arr > s.max):
            raise ValueError(
                f"{controller}: gain {s.name} = {value!r} outside the allowed range "
                f"[{s.min:g}, {s.max:g}] {s.unit}"
            )
        out[s.name] = float(arr) if arr.ndim == 0 else arr
    return out
