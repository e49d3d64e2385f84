"""Pictures of the tactile loop: the taxel frame as a heat map with its colour bar, the stiffness map as
the REST API draws it, and that map painted on the tissue where the tool pressed.

The stiffness map is rendered once, by ``GET /api/tactile/map.png``'s
:func:`console.plant.tactile.map_rgb` (viridis from the layer's stiffness to the stiffest found, grey
where never pressed); the panel shows that picture and the scene takes each pressed cell's colour from it,
so the two never disagree.

The painted map sits under :data:`TACTILE_MAP`, a frame at the fulcrum outside ``/fulcrum``: a browser in the
operator's view shadows the live fulcrum, and still sees it over its delayed site.
"""

from __future__ import annotations

import numpy as np
import viser

from console.ui import layout
from console.ui.frames import wxyz_position

TACTILE_MAP = "/tactile_map"
#: The heat map: each taxel this many pixels wide (8 x 8 taxels: 128 px).
HEAT_PIXELS_PER_TAXEL = 16
#: The colour bar's size (px): as wide as the default heat map, thin.
COLOR_BAR_PX = (12, 128)
#: The colour bar's top is the smallest 1, 2 or 5 times a power of ten above the peak, never below this.
MIN_TOP_KPA = 5.0
#: The painted map floats this far above the patch (m, towards the tool), so it is not lost in the surface.
MAP_LIFT_M = 0.0005
MAP_OPACITY = 0.8
PRESSURE_COLORMAP = "inferno"


def nice_top_kpa(peak_kpa: float) -> float:
    """The colour bar's top for a peak: 1, 2 or 5 times a power of ten, at least :data:`MIN_TOP_KPA`."""
    peak = max(float(peak_kpa), MIN_TOP_KPA)
    power = 10.0 ** np.floor(np.log10(peak))
    for step in (1.0, 2.0, 5.0):
        if step * power >= peak * (1 - 1e-12):
            return float(step * power)
    return float(10.0 * power)


def _colors(values01: np.ndarray) -> np.ndarray:
    from matplotlib import colormaps

    return (colormaps[PRESSURE_COLORMAP](np.clip(values01, 0.0, 1.0))[..., :3] * 255).astype(np.uint8)


def heat_map(pressure_kpa, top_kpa: float) -> np.ndarray:
    """The frame ``(rows, cols)`` in kPa as an RGB image, 0 kPa dark to ``top_kpa`` bright; rows down,
    columns across, as the frame's."""
    p = np.nan_to_num(np.asarray(pressure_kpa, dtype=float), nan=0.0)
    if p.ndim != 2:
        raise ValueError(f"a taxel frame is rows x cols, got shape {p.shape}")
    rgb = _colors(p / top_kpa)
    return np.repeat(np.repeat(rgb, HEAT_PIXELS_PER_TAXEL, axis=0), HEAT_PIXELS_PER_TAXEL, axis=1)


def color_bar() -> np.ndarray:
    """The heat map's colour bar, 0 at the left to the top at the right."""
    h, w = COLOR_BAR_PX
    return np.repeat(_colors(np.linspace(0.0, 1.0, w))[None], h, axis=0)


def blank(shape: tuple[int, int] = (128, 128)) -> np.ndarray:
    return np.full((*shape, 3), 128, dtype=np.uint8)


def ratio_grid(rows) -> np.ndarray:
    """A map's ``stiffness_ratio`` rows (null where never pressed) as floats, NaN where never pressed."""
    return np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)


def stiffness_picture(rows) -> np.ndarray:
    """The stiffness map as ``GET /api/tactile/map.png`` draws it, as an RGB array."""
    from console.plant.tactile import map_rgb

    return map_rgb(rows)


def cell_colors(picture: np.ndarray, n: int) -> np.ndarray:
    """Each map cell's colour ``(n, n, 3)`` in the map's picture (one block of pixels per cell)."""
    px = picture.shape[0] // n
    return picture[px // 2 :: px, px // 2 :: px][:n, :n]


class PaintedMap:
    """The pressed cells of the stiffness map as small translucent squares over the patch, coloured as the
    map's picture (one batched mesh: one node however many cells)."""

    def __init__(self, server: viser.ViserServer):
        self._scene = server.scene
        wxyz, position = wxyz_position(layout.T_WORLD_FULCRUM)
        self.root = self._scene.add_frame(TACTILE_MAP, show_axes=False, wxyz=wxyz, position=position)
        self.cells: viser.BatchedMeshHandle | None = None
        self.count = 0  # cells drawn

    def show(self, map_json: dict, picture: np.ndarray, origin_m) -> None:
        """Draw the map's pressed cells; ``origin_m`` is the patch's centre in the fulcrum frame."""
        ratio = ratio_grid(map_json["stiffness_ratio"])
        seen = np.isfinite(ratio)
        self.clear()
        if not seen.any():
            return
        x = np.asarray(map_json["x_m"], dtype=float)
        y = np.asarray(map_json["y_m"], dtype=float)
        i, j = np.nonzero(seen)
        origin = np.asarray(origin_m, dtype=float)
        # The patch's outward normal is -z in the fulcrum frame: lift towards the tool.
        positions = np.stack([x[i], y[j], np.full(len(i), -MAP_LIFT_M)], axis=1) + origin
        colors = cell_colors(picture, len(x))[i, j]
        h = 0.5 * float(map_json["spacing_m"])
        square = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]], dtype=np.float32)
        faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
        wxyzs = np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (len(i), 1))
        self.cells = self._scene.add_batched_meshes_simple(
            f"{TACTILE_MAP}/cells", square, faces, wxyzs, positions.astype(np.float32),
            batched_colors=colors.astype(np.uint8), opacity=MAP_OPACITY, side="double", lod="off",
            cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        self.count = len(i)

    def clear(self) -> None:
        if self.cells is not None:
            self.cells.remove()
        self.cells = None
        self.count = 0
