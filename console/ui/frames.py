"""Conversions between the loop's poses (4x4 matrices, ``{"position_m", "wxyz"}`` objects) and viser's."""

from __future__ import annotations

import numpy as np
import viser.transforms as vtf


def wxyz_position(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T_parent_child`` (4, 4) -> (wxyz, position) as viser node setters want them."""
    T = np.asarray(T, dtype=float)
    assert T.shape == (4, 4), f"a pose is (4, 4), got {T.shape}"
    return vtf.SO3.from_matrix(T[:3, :3]).wxyz, T[:3, 3].copy()


def matrix(wxyz, position) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = vtf.SO3(np.asarray(wxyz, dtype=float)).as_matrix()
    T[:3, 3] = position
    return T


def pose_json_matrix(pose: dict) -> np.ndarray:
    """A snapshot pose ``{"position_m": [3], "wxyz": [4]}`` as ``T`` (4, 4)."""
    return matrix(pose["wxyz"], pose["position_m"])


def rotate(wxyz, v) -> np.ndarray:
    return vtf.SO3(np.asarray(wxyz, dtype=float)) @ np.asarray(v, dtype=float)
