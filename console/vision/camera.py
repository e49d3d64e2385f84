"""Pinhole camera model of the laparoscope: intrinsics from the field of view, and the image centre from the
circular field of view's boundary (report section 7.1, "Calibration", eqs. 7.1-7.4).

Camera axes are OpenCV's: x right, y down, z forward (out of the lens). Pixel ``(u, v)`` = (column, row).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from console.vision.errors import ReconstructionError, read_json

#: Pixels darker than this fraction of the bright-region median are taken as outside the circular field of
#: view (the scope's tube is black; tissue under the 1/Z^2 light stays well above a quarter of the median).
FOV_DARK_FRACTION = 0.25
#: At least this many boundary pixels must be seen to fit the circle; fewer means the circle lies outside
#: the frame (or there is none) and the image centre is used.
MIN_CIRCLE_POINTS = 40
#: The fitted circle must pass within 2 px of this fraction of the border's edge ...
MIN_CIRCLE_INLIERS = 0.6
#: Grey levels at or below this are black whatever the picture: left out of the bright reference.
FOV_BLACK_DN = 8
#: The corners are looked at this far in (px): a capture card's frame line or a ragged edge is not border.
CORNER_INSET_PX = 4
#: The fitted lit edge lies this far inside the rim (px, measured on photographs masked by a circle).
FIELD_EDGE_PX = 0.0
#: ... over at least this fraction of the full turn (the rest may be cut off by the frame).
MIN_CIRCLE_ARC = 0.1


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels: ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` maps camera-frame
    directions to pixels (report eq. 7.1 with ``alpha_u = fx``, ``alpha_v = fy``, ``u0 = cx``, ``v0 = cy``;
    OpenCV's sign convention, so no minus sign from eq. 7.2-7.3).

    ``fov_radius_px`` is the radius of the circular field of view when known (None: the whole frame).
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    fov_radius_px: float | None = None

    def __post_init__(self) -> None:
        if not (self.fx_px > 0 and self.fy_px > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx_px}, fy={self.fy_px}")
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"image size must be positive, got {self.width_px}x{self.height_px}")

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels, OpenCV's order."""
        return (self.width_px, self.height_px)

    @classmethod
    def from_K(cls, K: np.ndarray, width_px: int, height_px: int) -> Intrinsics:
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or abs(K[0, 1]) > 1e-9 or np.any(K[2] != (0, 0, 1)):
            raise ValueError(
                f"K must be a 3x3 upper-triangular pinhole matrix with no skew, got {K.tolist()}"
            )
        return cls(
            float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width_px), int(height_px)
        )

    @classmethod
    def from_fov(
        cls,
        width_px: int,
        height_px: int,
        fov_diagonal_rad: float,
        centre_px: tuple[float, float] | None = None,
        fov_radius_px: float | None = None,
    ) -> Intrinsics:
        """Square pixels (``k_u = k_v``) and the focal length from the diagonal angle of view, measured in
        pixels ("the unit of measurement was chosen to be the grid size", section 7.1):
        ``f = (diagonal / 2) / tan(fov / 2)``. ``centre_px`` defaults to the middle of the frame."""
        if not 0.0 < fov_diagonal_rad < math.pi:
            raise ValueError(
                f"diagonal field of view must be in (0, 180) degrees, got {fov_diagonal_rad} rad"
            )
        f = focal_from_diagonal_fov(width_px, height_px, fov_diagonal_rad)
        cx, cy = centre_px if centre_px is not None else ((width_px - 1) / 2.0, (height_px - 1) / 2.0)
        return cls(f, f, float(cx), float(cy), int(width_px), int(height_px), fov_radius_px)

    @classmethod
    def from_json(cls, source: str | Path | dict) -> Intrinsics:
        """Read ``{"K": 3x3, "width": W, "height": H}`` (``fov_radius_px`` optional)."""
        data = read_json(source, "intrinsics")
        try:
            intr = cls.from_K(np.array(data["K"], dtype=float), int(data["width"]), int(data["height"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ReconstructionError(f"intrinsics must hold 'K' (3x3), 'width' and 'height': {exc}") from exc
        radius = data.get("fov_radius_px")
        return intr if radius is None else intr.with_fov_radius(float(radius))

    def to_json(self) -> dict:
        out = {"K": self.K.tolist(), "width": self.width_px, "height": self.height_px}
        if self.fov_radius_px is not None:
            out["fov_radius_px"] = self.fov_radius_px
        return out

    def with_fov_radius(self, radius_px: float | None) -> Intrinsics:
        return Intrinsics(
            self.fx_px, self.fy_px, self.cx_px, self.cy_px, self.width_px, self.height_px, radius_px
        )

    def scaled(self, factor: float) -> Intrinsics:
        """Intrinsics of the image resized by ``factor`` (pixel centres at integer coordinates)."""
        w, h = round(self.width_px * factor), round(self.height_px * factor)
        sx, sy = w / self.width_px, h / self.height_px
        r = None if self.fov_radius_px is None else self.fov_radius_px * sx
        return Intrinsics(
            self.fx_px * sx,
            self.fy_px * sy,
            (self.cx_px + 0.5) * sx - 0.5,
            (self.cy_px + 0.5) * sy - 0.5,
            w,
            h,
            r,
        )

    def fov_mask(self) -> np.ndarray:
        """Pixels inside the circular field of view (all pixels when its radius is unknown), shape (H, W),
        read-only."""
        return _fov_mask(self.width_px, self.height_px, self.cx_px, self.cy_px, self.fov_radius_px)

    def rays(self) -> np.ndarray:
        """Camera-frame ray directions ``K^-1 [u, v, 1]`` of every pixel (z = 1), shape (H, W, 3)."""
        v, u = np.mgrid[0 : self.height_px, 0 : self.width_px].astype(float)
        return np.stack([(u - self.cx_px) / self.fx_px, (v - self.cy_px) / self.fy_px, np.ones_like(u)], -1)


@functools.lru_cache(maxsize=8)
def _fov_mask(w: int, h: int, cx: float, cy: float, radius: float | None) -> np.ndarray:
    # Cached (read-only): every stage of a reconstruction asks for it, at up to 1280x1024.
    if radius is None:
        mask = np.ones((h, w), dtype=bool)
    else:
        du2 = (np.arange(w, dtype=np.float32)[None, :] - cx) ** 2
        dv2 = (np.arange(h, dtype=np.float32)[:, None] - cy) ** 2
        mask = du2 + dv2 <= radius**2
    mask.setflags(write=False)
    return mask


def focal_from_diagonal_fov(width_px: int, height_px: int, fov_diagonal_rad: float) -> float:
    """Focal length in pixels of a square-pixel camera whose image diagonal spans ``fov_diagonal_rad``."""
    return 0.5 * math.hypot(width_px, height_px) / math.tan(0.5 * fov_diagonal_rad)


def fit_circle(points_px: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle through ``points_px`` (N, 2): ``(cx, cy, r)`` (Kasa's algebraic fit:
    ``u^2 + v^2 = a u + b v + c`` is linear in ``a, b, c``)."""
    pts = np.asarray(points_px, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
        raise ValueError(f"need at least 3 points of shape (N, 2), got {pts.shape}")
    A = np.column_stack([pts, np.ones(len(pts))])
    rhs = (pts**2).sum(1)
    (a, b, c), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    cx, cy = a / 2.0, b / 2.0
    return float(cx), float(cy), float(math.sqrt(max(c + cx * cx + cy * cy, 0.0)))


def estimate_fov_circle(image: np.ndarray) -> tuple[float, float, float] | None:
    """Centre and radius ``(cx, cy, r)`` of the circular field of view, from its boundary (section 7.1:
    "camera center was recovered from the circular field of view"); None when the frame has no such border.

    A circular field of view leaves a black border that reaches the frame's corners. So: pixels darker than
    :data:`FOV_DARK_FRACTION` of the bright region's median are dark; the border is the dark region
    connected to the corners, and all four corners must be in it (a rectangular frame without a border has
    none, and gets None, whatever dark content it shows). The circle is fitted to the border's inner edge
    (frame-edge pixels left out), with the points more than 2 px inside or outside the fit dropped and the
    fit repeated: dark content touching the border bulges it inward, never outward. The result must
    explain most of the edge (:data:`MIN_CIRCLE_INLIERS`) over a wide arc, or it is None.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    gray = cv2.GaussianBlur(gray, (5, 5), 1.0)
    lit = gray[gray > FOV_BLACK_DN]  # the border may be most of the frame (an HD tower's 16:9 picture)
    if lit.size == 0:
        return None
    dark = (gray <= FOV_DARK_FRACTION * float(np.median(lit))).astype(np.uint8)
    h, w = gray.shape
    inset = CORNER_INSET_PX  # a capture card's thin frame line is not the border
    corners = ((inset, inset), (inset, w - 1 - inset), (h - 1 - inset, inset), (h - 1 - inset, w - 1 - inset))
    if not all(dark[r, c] for r, c in corners):
        return None
    _, labels = cv2.connectedComponents(dark, connectivity=8)
    border = np.isin(labels, [labels[r, c] for r, c in corners])
    # The field of view is the largest region the border leaves; text printed in the border is not in it.
    n_view, view = cv2.connectedComponents((~border).astype(np.uint8), connectivity=4)
    if n_view < 2:
        return None
    sizes = np.bincount(view.ravel(), minlength=n_view)
    sizes[0] = 0  # label 0 is the border itself
    field = view == int(np.argmax(sizes))
    edge = field & ~(cv2.erode(field.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
    edge[: inset + 2, :] = edge[-inset - 2 :, :] = False
    edge[:, : inset + 2] = edge[:, -inset - 2 :] = False
    vs, us = np.nonzero(edge)
    pts = np.column_stack([us, vs]).astype(float)
    if len(pts) < MIN_CIRCLE_POINTS:
        return None
    keep = np.ones(len(pts), dtype=bool)
    for _ in range(4):
        if keep.sum() < MIN_CIRCLE_POINTS:
            return None
        cx, cy, r = fit_circle(pts[keep])
        keep = np.abs(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - r) < 2.0
    angles = np.arctan2(pts[keep, 1] - cy, pts[keep, 0] - cx)
    covered = np.unique(np.floor((angles + np.pi) / (2 * np.pi) * 36).astype(int)).size / 36
    if keep.mean() < MIN_CIRCLE_INLIERS or covered < MIN_CIRCLE_ARC or not r > 0:
        return None
    # The edge runs along the field's outermost lit pixel, which the 5 px blur puts about a pixel inside the
    # rim's darkest neighbour.
    return cx, cy, r + FIELD_EDGE_PX


def intrinsics_from_fov_image(image: np.ndarray, fov_diagonal_rad: float) -> Intrinsics:
    """The report's calibration: square pixels, focal length from the diagonal angle of view, image centre
    from the circular field of view (the frame's middle when the circle cannot be seen)."""
    h, w = image.shape[:2]
    circle = estimate_fov_circle(image)
    if circle is None:
        return Intrinsics.from_fov(w, h, fov_diagonal_rad)
    cx, cy, r = circle
    return Intrinsics.from_fov(w, h, fov_diagonal_rad, centre_px=(cx, cy), fov_radius_px=r)
