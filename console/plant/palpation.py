"""Palpation: a tissue patch with buried stiff inclusions, pressed by a flat tool face.

Laparoscopy takes away the touch surgeons use to find tumours and arteries hidden in tissue. This module is
the tissue side of a tactile loop: the pressure distribution over the tool's contact face, not only a point
force.

Model (a Winkler foundation of series columns, attenuated by an elastic cover layer):

* The patch is a soft layer of thickness ``H`` over a rigid base, its surface the plane ``z = 0`` of the
  patch frame, ``z`` the depth below the surface (into the tissue). A Winkler foundation (Winkler 1867;
  Kerr 1964 for the family of foundation models) treats each surface point as an independent column of
  springs: the pressure is ``p(x, y) = k(x, y) delta(x, y)`` for a local indentation ``delta > 0``.
* Buried inclusions are ellipsoids (centre, three radii along the patch axes) ``r`` times stiffer than the
  layer. A column through an inclusion is two springs in series: soft over ``H - L``, stiff over the chord
  ``L(x, y)``, which stiffens it by ``H / (H - L (1 - 1/r))``.
* The cover of soft tissue above an inclusion spreads the load before it reaches it, so a deeper inclusion
  is felt less. The attenuation is the elastic half-space's decay of a periodic surface pressure of
  wavenumber ``q`` with depth, ``sigma_z / p = (1 + q t) exp(-q t)`` (Johnson 1985, section 2.9), with
  ``q = 1 / a`` for an inclusion of (narrower) horizontal radius ``a`` under a cover ``t`` (its top's depth).

Together, the local stiffness over the patch (closed form)::

    k(x, y) = k_s H / (H - sum_i g_i L_i(x, y) (1 - 1 / r_i)),   g_i = (1 + t_i / a_i) exp(-t_i / a_i)

with ``k_s = stiffness_n_per_m / A_face`` the layer's stiffness per area, so a flat press of the whole face
on plain tissue gives the console's spring ``F = stiffness_n_per_m delta`` (eq. 6.4). Over a sphere of
radius ``a`` whose centre is ``d`` deep the peak is :func:`sphere_peak_ratio`: it rises with ``r`` and
falls with ``d``. The tool force is the integral of the pressure over the face (the midpoint rule on the
face's sample points) along the patch's outward normal.

Limits: columns do not share load with their neighbours (no lateral coupling: the bump over an inclusion
has the inclusion's footprint, not the wider one a continuum gives); small strain and a linear layer (no
hyperelasticity, no viscosity); frictionless (normal pressure only); the patch is flat; a face over the
patch's edge sees the plain layer beyond it. Mechanical imaging by tactile arrays over such phantoms is
Wellman and Howe (1999) and Egorov and Sarvazyan (2008); a continuum model (finite elements) is what this
one approximates.

References: E. Winkler, *Die Lehre von der Elasticitaet und Festigkeit* (1867); A. D. Kerr, "Elastic and
viscoelastic foundation models", J. Appl. Mech. 31 (1964); K. L. Johnson, *Contact Mechanics* (1985),
section 2.9; P. S. Wellman and R. D. Howe, "Extracting features from tactile maps", MICCAI 1999;
V. Egorov and A. P. Sarvazyan, "Mechanical imaging of the breast", IEEE TMI 27(9), 2008.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

#: The patch: 40 mm x 40 mm of a 30 mm layer (deep enough for a 15 mm inclusion 15 mm deep).
PATCH_HALF_SIZE_M = 0.02
LAYER_THICKNESS_M = 0.03
#: The columns' stiffening is floored here (inclusions stacked over the whole layer would make it infinite).
MIN_SOFT_FRACTION = 0.02
#: Horizontal radii up to this (a vessel: a cylinder is an ellipsoid far longer than the patch).
MAX_RADIUS_M = 1.0
MAX_STIFFNESS_RATIO = 100.0
MAX_INCLUSIONS = 16


class PatchError(ValueError):
    """A patch, face or inclusion refused: ``field`` names what is wrong (as the REST body spells it)."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message


@dataclass(frozen=True)
class Inclusion:
    """An ellipsoid in the patch frame: ``center_m`` ``(x, y, depth)``, ``radii_m`` along x, y, z."""

    center_m: tuple[float, float, float]
    radii_m: tuple[float, float, float]
    stiffness_ratio: float

    def to_json(self) -> dict:
        return {"center_m": list(self.center_m), "radii_m": list(self.radii_m),
                "stiffness_ratio": self.stiffness_ratio}  # fmt: skip


def check_inclusion(inc: Inclusion, half_size_m: float = PATCH_HALF_SIZE_M,
                    thickness_m: float = LAYER_THICKNESS_M) -> None:  # fmt: skip
    """PatchError unless ``inc`` is a finite inclusion buried inside the patch."""
    c, r, k = inc.center_m, inc.radii_m, inc.stiffness_ratio
    if len(c) != 3 or not all(math.isfinite(v) for v in c):
        raise PatchError("center_m", "must be three finite numbers (x, y, depth)")
    if len(r) != 3 or not all(math.isfinite(v) and 0.0 < v <= MAX_RADIUS_M for v in r):
        raise PatchError("radii_m", f"must be three radii in (0, {MAX_RADIUS_M:g}] m")
    if not (math.isfinite(k) and 1.0 <= k <= MAX_STIFFNESS_RATIO):
        raise PatchError("stiffness_ratio", f"must be in [1, {MAX_STIFFNESS_RATIO:g}]")
    if max(abs(c[0]), abs(c[1])) > half_size_m:
        raise PatchError("center_m", f"is outside the patch (|x|, |y| <= {half_size_m:g} m)")
    if not c[2] - r[2] > 0.0:
        raise PatchError("center_m", "the inclusion must be buried: depth greater than its z radius")
    if c[2] + r[2] > thickness_m:
        raise PatchError("center_m", f"the inclusion reaches below the layer ({thickness_m:g} m thick)")


def attenuation(cover_m, radius_m):
    """Johnson's decay ``(1 + q t) exp(-q t)`` of a pressure of wavenumber ``q = 1/radius`` at depth ``t``."""
    qt = np.asarray(cover_m, dtype=float) / np.asarray(radius_m, dtype=float)
    return (1.0 + qt) * np.exp(-qt)


def sphere_peak_ratio(radius_m: float, depth_m: float, stiffness_ratio: float,
                      thickness_m: float = LAYER_THICKNESS_M) -> float:  # fmt: skip
    """``k / k_s`` right over a sphere's centre: ``H / (H - g 2a (1 - 1/r))``, ``g`` the cover's
    attenuation of :func:`attenuation` for a cover ``d - a``."""
    g = float(attenuation(depth_m - radius_m, radius_m))
    return thickness_m / (thickness_m - g * 2.0 * radius_m * (1.0 - 1.0 / stiffness_ratio))


@dataclass(frozen=True, eq=False)
class Patch:
    """A patch and its inclusions, with the per-inclusion constants of the closed form stacked ``(n,)``."""

    inclusions: tuple[Inclusion, ...] = ()
    half_size_m: float = PATCH_HALF_SIZE_M
    thickness_m: float = LAYER_THICKNESS_M
    # The closed form's per-inclusion constants, ``(n, 1)`` each, set on construction.
    _cx: np.ndarray = field(init=False, repr=False)
    _cy: np.ndarray = field(init=False, repr=False)
    _inv_rx2: np.ndarray = field(init=False, repr=False)
    _inv_ry2: np.ndarray = field(init=False, repr=False)
    _weight: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.inclusions) > MAX_INCLUSIONS:
            raise PatchError("inclusions", f"at most {MAX_INCLUSIONS}")
        for inc in self.inclusions:
            check_inclusion(inc, self.half_size_m, self.thickness_m)
        c = np.array([i.center_m for i in self.inclusions], dtype=float).reshape(-1, 3)
        r = np.array([i.radii_m for i in self.inclusions], dtype=float).reshape(-1, 3)
        ratio = np.array([i.stiffness_ratio for i in self.inclusions], dtype=float)
        # The narrower horizontal radius sets the pressure's wavenumber (a vessel: its own radius).
        g = attenuation(c[:, 2] - r[:, 2], np.minimum(r[:, 0], r[:, 1]))
        object.__setattr__(self, "_cx", c[:, 0:1])
        object.__setattr__(self, "_cy", c[:, 1:2])
        object.__setattr__(self, "_inv_rx2", (1.0 / r[:, 0:1]) ** 2)
        object.__setattr__(self, "_inv_ry2", (1.0 / r[:, 1:2]) ** 2)
        # Each inclusion's softness lost per unit of its chord's relative length: g 2 r_z (1 - 1/r) / H.
        weight = g * 2.0 * r[:, 2] * (1.0 - 1.0 / ratio) / self.thickness_m
        object.__setattr__(self, "_weight", weight[:, None])

    def stiffness_ratio(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """``k(x, y) / k_s`` at surface points (any matching shapes; the closed form of the module)."""
        x, y = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
        shape = np.broadcast_shapes(x.shape, y.shape)
        flat = self.ratio_flat(np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel())
        return flat.reshape(shape)

    def ratio_flat(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """:meth:`stiffness_ratio` of flat arrays ``(P,)`` (the loop's path: no reshaping)."""
        if not self.inclusions:
            return np.ones(x_m.shape)
        h = self.half_size_m  # beyond the edge: the patch's rim continues (nothing new appears there)
        dx = np.minimum(np.maximum(x_m, -h), h) - self._cx  # (n, P); np.clip costs twice this
        dy = np.minimum(np.maximum(y_m, -h), h) - self._cy
        dx *= dx
        dx *= self._inv_rx2
        dy *= dy
        dy *= self._inv_ry2
        s = np.subtract(1.0, dx, out=dx)
        s -= dy
        np.maximum(s, 0.0, out=s)
        np.sqrt(s, out=s)
        lost = self._weight.T @ s if len(self.inclusions) > 1 else self._weight[0] * s[0]
        return 1.0 / np.maximum(1.0 - lost.ravel(), MIN_SOFT_FRACTION)


@dataclass(frozen=True)
class Face:
    """The tool's flat contact face: ``rows x cols`` cells over ``size_m``, each sampled ``subsamples``
    times per side (the midpoint rule of the pressure integral)."""

    rows: int = 8
    cols: int = 8
    size_m: tuple[float, float] = (0.01, 0.01)
    subsamples: int = 2

    def __post_init__(self) -> None:
        if not (1 <= self.rows <= 64 and 1 <= self.cols <= 64 and 1 <= self.subsamples <= 8):
            raise PatchError("face", "rows and cols in [1, 64], subsamples in [1, 8]")
        if not all(math.isfinite(s) and 0.0 < s <= 0.05 for s in self.size_m):
            raise PatchError("size_m", "each side in (0, 0.05] m")

    @property
    def area_m2(self) -> float:
        return self.size_m[0] * self.size_m[1]

    @property
    def cell_area_m2(self) -> float:
        return self.area_m2 / (self.rows * self.cols)

    def sample_points_m(self) -> np.ndarray:
        """Sample points in the face frame ``(rows * s, cols * s, 2)``: x down the rows, y along a row, the
        centres of the sub-grid's cells, about the face's centre."""
        s = self.subsamples
        nx, ny = self.rows * s, self.cols * s
        x = (np.arange(nx) + 0.5) / nx * self.size_m[0] - 0.5 * self.size_m[0]
        y = (np.arange(ny) + 0.5) / ny * self.size_m[1] - 0.5 * self.size_m[1]
        return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)


class Press(NamedTuple):
    pressure_pa: np.ndarray  # (rows, cols) mean pressure over each cell of the face
    force_n: float  # the integral of the pressure: the tissue's push along the patch's outward normal
    indentation_m: np.ndarray  # (rows, cols) mean indentation of each cell (negative: a gap)


class Presser:
    """:func:`press` with the face's sample points and cell averaging kept (the loop presses every tick)."""

    def __init__(self, patch: Patch, face: Face):
        self.patch, self.face = patch, face
        pts = face.sample_points_m()
        self._uv_T = np.ascontiguousarray(pts.reshape(-1, 2).T)  # (2, P)
        # Each cell's mean over its sub-samples, as one matrix (cells, P).
        s = face.subsamples
        cell = (np.arange(face.rows * s)[:, None] // s) * face.cols + np.arange(face.cols * s)[None, :] // s
        self._mean = np.zeros((face.rows * face.cols, cell.size))
        self._mean[cell.ravel(), np.arange(cell.size)] = 1.0 / (s * s)
        self._zeros = np.zeros((face.rows, face.cols))
        self._zeros.flags.writeable = False

    def press(self, stiffness_n_per_m: float, p_patch_face: np.ndarray, R_patch_face: np.ndarray) -> Press:
        """The face, its centre at ``p_patch_face`` and its axes ``R_patch_face`` (z along the tool, into
        the tissue), pressed into the patch: pressure per cell, force, indentation per cell."""
        q = R_patch_face[:, :2] @ self._uv_T + p_patch_face[:, None]  # (3, P) sample points, patch frame
        depth = q[2]
        f = self.face
        deepest = depth.max()
        # Not touching: no pressure anywhere. A NaN pose stays NaN: the monitor sees it.
        if not deepest > 0.0:
            indent = (self._mean @ depth).reshape(f.rows, f.cols)
            return Press(self._zeros if deepest == deepest else indent * np.nan, float(deepest) * 0.0, indent)
        ratio = self.patch.ratio_flat(q[0], q[1])
        k_area = stiffness_n_per_m / f.area_m2
        p = (k_area * ratio) * np.maximum(depth, 0.0)
        cells = self._mean @ np.stack((p, depth), axis=1)  # (cells, 2): mean pressure, mean indentation
        pressure = cells[:, 0].reshape(f.rows, f.cols)
        return Press(pressure, float(cells[:, 0].sum()) * f.cell_area_m2, cells[:, 1].reshape(f.rows, f.cols))


def press(patch: Patch, face: Face, stiffness_n_per_m: float, p_patch_face, R_patch_face=None) -> Press:
    """One press (see :meth:`Presser.press`); ``R_patch_face`` defaults to a face parallel to the patch."""
    R = np.eye(3) if R_patch_face is None else np.asarray(R_patch_face, dtype=float)
    return Presser(patch, face).press(stiffness_n_per_m, np.asarray(p_patch_face, dtype=float), R)


# Named scenes -------------------------------------------------------------------------------------------
SCENES = ("uniform", "single-inclusion", "two-inclusions", "vessel", "random")


def scene_inclusions(name: str, seed: int = 0) -> tuple[Inclusion, ...]:
    """The inclusions of a named scene (``random``: one inclusion drawn from ``seed``, 3-15 mm across, its
    centre 3-15 mm deep and still buried, 1.5-10 times stiffer, anywhere 5 mm inside the patch's edge)."""
    if name == "uniform":
        return ()
    if name == "single-inclusion":  # 8 mm across, centre 5 mm deep, 4 times stiffer
        return (Inclusion((0.004, -0.003, 0.005), (0.004, 0.004, 0.004), 4.0),)
    if name == "two-inclusions":
        return (
            Inclusion((-0.007, 0.005, 0.006), (0.003, 0.003, 0.003), 5.0),
            Inclusion((0.006, -0.006, 0.009), (0.005, 0.005, 0.005), 3.0),
        )
    if name == "vessel":  # an artery 5 mm across, 6 mm deep, along x: a cylinder across the patch
        return (Inclusion((0.0, 0.003, 0.006), (MAX_RADIUS_M, 0.0025, 0.0025), 6.0),)
    if name == "random":
        rng = np.random.default_rng(seed)
        radius = float(rng.uniform(1.5e-3, 7.5e-3))
        depth = float(rng.uniform(max(3e-3, radius + 1e-3), 15e-3))
        edge = PATCH_HALF_SIZE_M - 5e-3
        x, y = (float(v) for v in rng.uniform(-edge, edge, 2))
        return (Inclusion((x, y, depth), (radius, radius, radius), float(rng.uniform(1.5, 10.0))),)
    raise PatchError("scene", f"unknown scene {name!r}; the scenes: {', '.join(SCENES)}")
