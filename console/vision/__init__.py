"""Vision: 3D surface reconstruction from two laparoscope images (report chapter 7).

Pure math, no I/O beyond reading image files in :func:`load_image`. Camera axes are OpenCV's (x right,
y down, z forward); motions are ``X_cam2 = R_cam2_cam1 X_cam1 + t_cam2_cam1_m``.

Entry point: :func:`reconstruct` -> :class:`Reconstruction` (depth map, points, colours, mesh).
Building blocks: :class:`Intrinsics` (from the field of view or a calibration), :class:`Motion`,
:class:`ScopeHolder` (4-DOF laparoscope holder), the synthetic laparoscope :func:`synthetic_pair`.
"""

from console.vision.camera import Intrinsics, estimate_fov_circle, intrinsics_from_fov_image
from console.vision.dense import dense_depth, rectify
from console.vision.errors import ReconstructionError
from console.vision.motion import MotionEstimate, detect_and_match, estimate_motion
from console.vision.pipeline import METHODS, Reconstruction, load_image, reconstruct
from console.vision.pose import Motion
from console.vision.scope import ScopeHolder, ScopeJoints
from console.vision.surface import depth_mesh, depth_to_points, register_points
from console.vision.synthetic import SyntheticPair, laparoscope_intrinsics, synthetic_pair

__all__ = [
    "METHODS",
    "Intrinsics",
    "Motion",
    "MotionEstimate",
    "Reconstruction",
    "ReconstructionError",
    "ScopeHolder",
    "ScopeJoints",
    "SyntheticPair",
    "dense_depth",
    "depth_mesh",
    "depth_to_points",
    "detect_and_match",
    "estimate_fov_circle",
    "estimate_motion",
    "intrinsics_from_fov_image",
    "laparoscope_intrinsics",
    "load_image",
    "reconstruct",
    "rectify",
    "register_points",
    "synthetic_pair",
]
