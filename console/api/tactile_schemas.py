"""The bodies of ``/api/tissue`` and ``/api/tactile`` (split from :mod:`console.api.schemas` by resource)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from console.api.schemas import Incoming, ranged
from console.plant.palpation import MAX_INCLUSIONS, MAX_RADIUS_M, MAX_STIFFNESS_RATIO
from console.sim.snapshot import Outgoing
from console.sim.tissue_commands import SCENE_NAMES

Scene = Literal[SCENE_NAMES]  # type: ignore[valid-type]
Radius = Annotated[float, Field(gt=0.0, le=MAX_RADIUS_M)]


class InclusionIn(Incoming):
    """A stiff ellipsoid buried in the patch (patch frame: x, y along the surface, z the depth below it)."""

    center_m: Annotated[list[float], Field(min_length=3, max_length=3)] = Field(
        description="Centre (x, y, depth) in m: inside the patch, buried (depth above the z radius)."
    )
    radii_m: Annotated[list[Radius], Field(min_length=3, max_length=3)] = Field(
        description=f"Radii along x, y, z in m, each in (0, {MAX_RADIUS_M:g}] (a vessel: a long x radius)."
    )
    stiffness_ratio: float = Field(
        ge=1.0, le=MAX_STIFFNESS_RATIO, description="How many times stiffer than the layer it is in."
    )


class TactilePatchIn(Incoming):
    """The tactile array on the tool's face (omitted fields keep their value)."""

    rows: int | None = Field(None, ge=1, le=32, description="Taxel rows.")
    cols: int | None = Field(None, ge=1, le=32, description="Taxel columns.")
    size_m: (
        Annotated[list[Annotated[float, Field(gt=0.0, le=0.05)]], Field(min_length=2, max_length=2)] | None
    ) = Field(None, description="The face's sides (m): rows' extent, then columns'.")
    noise_kpa: float | None = Field(
        None, ge=0.0, le=100.0, description="Each taxel's noise, one sigma (kPa)."
    )
    saturation_kpa: float | None = Field(
        None, gt=0.0, le=10_000.0, description="A taxel's top reading (kPa)."
    )
    rate_hz: float | None = Field(None, ge=1.0, le=10_000.0, description="Frames per second.")


class TissuePatchIn(Incoming):
    """``PATCH /api/tissue``: a palpation scene or custom inclusions, the layer's stiffness, the reveal of a
    hidden scene; all or nothing (a refused field is 422 and nothing changes)."""

    scene: Scene | None = Field(
        None, description="default (the console's own tissue, no palpation), custom (with inclusions), "
        "uniform, single-inclusion, two-inclusions, vessel, or random (with seed; hidden until revealed).",
    )  # fmt: skip
    inclusions: Annotated[list[InclusionIn], Field(max_length=MAX_INCLUSIONS)] | None = Field(
        None, description="Custom inclusions (the scene is then custom; an empty list: a uniform patch)."
    )
    seed: int | None = Field(None, ge=0, lt=2**32, description="The random scene's seed.")
    stiffness_n_per_m: float | None = ranged(
        "stiffness_n_per_m", "The layer's stiffness under the whole face"
    )
    reveal: bool | None = Field(None, description="Show (true) or hide the scene's inclusions.")
    tactile: TactilePatchIn | None = Field(
        None, description="The tactile array (a scene must be set; its stiffness map starts anew)."
    )

    def to_patch(self) -> dict[str, Any]:
        return self.model_dump(exclude_none=True)


class TissuePublic(Outgoing):
    """The tissue: its scene, the inclusions (null while hidden), the layer's stiffness, the patch (its
    frame and size) and the tactile array on the tool's face."""

    scene: str
    name: str
    revision: int
    stiffness_n_per_m: float
    reveal: bool
    inclusions: list[dict[str, Any]] | None = None
    seed: int | None = None
    patch: dict[str, Any] | None = None
    tactile: dict[str, Any] | None = None


class TactileFramePublic(Outgoing):
    """The latest taxel frame the master received: pressure in kPa (rows x cols), when the slave measured
    it (``time_s``, loop time) and how old it is (``age_ms``: the backward delay and the snapshot's age)."""

    pressure_kpa: list[list[float]] | None
    time_s: float | None
    age_ms: float | None
    rows: int
    cols: int
    size_m: list[float]
    rate_hz: float
    scene: str


class TactileMapPublic(Outgoing):
    """The stiffness the palpation found where the tool pressed, relative to the layer's (``k / k_s``),
    indexed ``[x][y]`` over the grid ``x_m`` x ``y_m`` of the patch frame; null where it never pressed."""

    x_m: list[float]
    y_m: list[float]
    spacing_m: float
    stiffness_ratio: list[list[float | None]]
    cells_pressed: int
    scene: str
