"""A tactile array on the tool's contact face: taxels that read the pressure, with noise and saturation, at
their own sample rate; and the stiffness map a palpation builds from what they read.

The array covers the face of :class:`console.plant.palpation.Face` (default 8 x 8 taxels over 10 mm x
10 mm, as capacitive arrays for minimally invasive tools are built): each taxel reads its cell's mean
pressure plus white Gaussian noise, clipped to ``[0, saturation_kpa]`` (a taxel cannot read a pull, and
saturates). A new frame is sampled every ``1 / rate_hz``; in between the last one holds.

The stiffness map: where the face pressed (indentation above :data:`MIN_INDENTATION_M`), each taxel's
pressure over its indentation is a local stiffness per area; divided by the plain layer's it is the
relative stiffness ``k / k_s`` the tissue model predicts (:mod:`console.plant.palpation`), averaged per
map cell over every frame that pressed there.

References: R. D. Howe, W. J. Peine, D. A. Kontarinis and J. S. Son, "Remote palpation technology", IEEE
EMB Magazine 14(3), 1995; P. S. Wellman and R. D. Howe, "Extracting features from tactile maps", MICCAI
1999 (stiffness from tactile frames and indentation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from console.plant.palpation import PATCH_HALF_SIZE_M, Face, PatchError

#: Frames with a taxel indented less than this say nothing about stiffness there (noise over a tiny
#: indentation is a wild ratio).
MIN_INDENTATION_M = 0.5e-3
#: The map's cells (m); 1 mm is finer than a taxel (1.25 mm) and coarse enough to fill in a raster.
MAP_SPACING_M = 1e-3


@dataclass(frozen=True)
class TactileArray:
    """The taxels: the face they cover, noise (one standard deviation), saturation and sample rate."""

    face: Face = field(default_factory=Face)
    noise_kpa: float = 0.1
    saturation_kpa: float = 100.0
    rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_kpa) and self.noise_kpa >= 0.0):
            raise PatchError("noise_kpa", "must be finite and >= 0")
        if not (math.isfinite(self.saturation_kpa) and self.saturation_kpa > 0.0):
            raise PatchError("saturation_kpa", "must be finite and > 0")
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10_000.0):
            raise PatchError("rate_hz", "must be in [1, 10000] Hz")

    def every_ticks(self, dt_s: float) -> int:
        """Loop ticks between frames (at least one)."""
        return max(round(1.0 / (self.rate_hz * dt_s)), 1)

    def read(self, pressure_pa: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One frame ``(rows, cols)`` in kPa from the cells' mean pressures (Pa)."""
        kpa = pressure_pa * 1e-3
        if self.noise_kpa > 0.0:
            kpa += rng.normal(0.0, self.noise_kpa, kpa.shape)
        np.maximum(kpa, 0.0, out=kpa)  # a taxel reads no pull; NaN stays NaN
        return np.minimum(kpa, self.saturation_kpa, out=kpa)


class StiffnessMap:
    """Relative stiffness ``k / k_s`` averaged per cell of a grid over the patch (mutable: the loop's)."""

    def __init__(self, half_size_m: float = PATCH_HALF_SIZE_M, spacing_m: float = MAP_SPACING_M):
        n = round(2 * half_size_m / spacing_m) + 1
        self.x_m = np.linspace(-half_size_m, half_size_m, n)
        self.spacing_m = spacing_m
        self.half_size_m = half_size_m
        self.total = np.zeros((n, n))
        self.count = np.zeros((n, n), dtype=np.int64)

    def add(self, x_m: np.ndarray, y_m: np.ndarray, ratio: np.ndarray) -> None:
        """Add estimates ``ratio`` at surface points ``(x, y)`` (flat arrays; outside the grid: ignored)."""
        i = np.rint((x_m + self.half_size_m) / self.spacing_m).astype(np.int64)
        j = np.rint((y_m + self.half_size_m) / self.spacing_m).astype(np.int64)
        n = len(self.x_m)
        ok = (i >= 0) & (i < n) & (j >= 0) & (j < n) & np.isfinite(ratio)
        cell = i[ok] * n + j[ok]
        self.total += np.bincount(cell, ratio[ok], n * n).reshape(n, n)
        self.count += np.bincount(cell, None, n * n).reshape(n, n).astype(np.int64)

    def mean(self) -> np.ndarray:
        """The map ``(n, n)`` indexed ``[x, y]``; NaN where the face never pressed."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, self.total / np.maximum(self.count, 1), np.nan)


def stiffness_estimate(
    frame_kpa: np.ndarray, indentation_m: np.ndarray, k_area_pa_per_m: float
) -> np.ndarray:
    """Relative stiffness per taxel from a frame and the taxels' indentation: ``p / (delta k_s)``; NaN
    where the indentation is below :data:`MIN_INDENTATION_M`. A saturated taxel reads low: its estimate
    is a lower bound."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = frame_kpa * 1e3 / (indentation_m * k_area_pa_per_m)
    return np.where(indentation_m >= MIN_INDENTATION_M, ratio, np.nan)


#: The map's picture: each grid cell this many pixels wide.
MAP_PIXELS_PER_CELL = 8


def map_rgb(rows) -> np.ndarray:
    """The stiffness map's picture, ``(H, W, 3)`` uint8: viridis from the layer's stiffness (ratio 1) to the
    stiffest found, grey where never pressed (``rows``: the map's ``stiffness_ratio``, None there). The
    REST ``map.png`` and the browser's Palpation tab draw this one picture."""
    from matplotlib import colormaps

    ratio = np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
    seen = np.isfinite(ratio)
    top = float(ratio[seen].max()) if seen.any() else 1.0
    scaled = np.clip((ratio - 1.0) / max(top - 1.0, 1e-6), 0.0, 1.0)
    rgb = (colormaps["viridis"](np.where(seen, scaled, 0.0))[..., :3] * 255).astype(np.uint8)
    rgb[~seen] = 128
    return np.repeat(np.repeat(rgb, MAP_PIXELS_PER_CELL, axis=0), MAP_PIXELS_PER_CELL, axis=1)
