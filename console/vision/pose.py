"""Relative camera motion between two views, and the few SE(3) helpers the vision package needs.

Convention (OpenCV's, and that of ``MOTION.json``): ``X_cam2 = R_cam2_cam1 @ X_cam1 + t_cam2_cam1_m``, i.e.
the pose ``T_cam2_cam1`` maps camera-1 coordinates to camera-2 coordinates, in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from console.vision.errors import ReconstructionError, read_json


def make_T(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """4x4 homogeneous pose from a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid pose: ``T_b_a`` from ``T_a_b``."""
    R, p = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ p)


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Points (..., 3) in frame b expressed in frame a."""
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def rotation_angle_rad(R: np.ndarray) -> float:
    """Angle of the rotation ``R`` (radians, in [0, pi])."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def angle_between_rad(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> bool:
    R = np.asarray(R, float)
    return R.shape == (3, 3) and np.allclose(R.T @ R, np.eye(3), atol=tol) and np.linalg.det(R) > 0


@dataclass(frozen=True)
class Motion:
    """Relative camera motion: ``X_cam2 = R_cam2_cam1 @ X_cam1 + t_cam2_cam1_m``.

    ``t_cam2_cam1_m`` is the origin of camera 1 seen from camera 2; the camera-2 centre in camera-1
    coordinates is ``-R_cam2_cam1.T @ t_cam2_cam1_m`` (:attr:`c2_in_cam1_m`).
    """

    R_cam2_cam1: np.ndarray
    t_cam2_cam1_m: np.ndarray

    def __post_init__(self) -> None:
        R = np.array(self.R_cam2_cam1, dtype=float)
        t = np.array(self.t_cam2_cam1_m, dtype=float).reshape(-1)
        if R.shape != (3, 3) or t.shape != (3,):
            raise ValueError(f"R must be 3x3 and t a 3-vector, got {R.shape} and {t.shape}")
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise ValueError("R and t must be finite numbers (no NaN or infinity)")
        if not is_rotation(R, tol=1e-4):
            raise ValueError("R is not a rotation matrix (R^T R != I or det R != 1)")
        # Re-orthonormalise: JSON round trips lose the last digits.
        u, _, vt = np.linalg.svd(R)
        R = u @ vt
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "R_cam2_cam1", R)
        object.__setattr__(self, "t_cam2_cam1_m", t)

    @classmethod
    def from_poses(cls, T_fulcrum_cam1: np.ndarray, T_fulcrum_cam2: np.ndarray) -> Motion:
        """Motion between two camera poses in a common (robot) frame: ``T_cam2_cam1 = T_cam2_fulcrum @
        T_fulcrum_cam1``."""
        T = invert_T(np.asarray(T_fulcrum_cam2, float)) @ np.asarray(T_fulcrum_cam1, float)
        return cls(T[:3, :3], T[:3, 3])

    @classmethod
    def from_json(cls, source: str | Path | dict) -> Motion:
        """Read ``{"R": 3x3, "t_m": [x, y, z]}`` (``X2 = R X1 + t``, metres)."""
        data = read_json(source, "motion")
        try:
            return cls(np.array(data["R"], dtype=float), np.array(data["t_m"], dtype=float))
        except (KeyError, TypeError, ValueError) as exc:
            raise ReconstructionError(
                f"motion must hold 'R' (3x3 rotation) and 't_m' (3 numbers, metres): {exc}"
            ) from exc

    def to_json(self) -> dict:
        return {"R": self.R_cam2_cam1.tolist(), "t_m": self.t_cam2_cam1_m.tolist()}

    @property
    def T_cam2_cam1(self) -> np.ndarray:
        return make_T(self.R_cam2_cam1, self.t_cam2_cam1_m)

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.t_cam2_cam1_m))

    @property
    def c2_in_cam1_m(self) -> np.ndarray:
        """Centre of camera 2 in camera-1 coordinates."""
        return -self.R_cam2_cam1.T @ self.t_cam2_cam1_m

    def scaled(self, factor: float) -> Motion:
        """Same rotation, translation times ``factor`` (a baseline known to a different scale)."""
        return Motion(self.R_cam2_cam1, self.t_cam2_cam1_m * factor)
