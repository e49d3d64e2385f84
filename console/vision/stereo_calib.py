"""A calibrated stereo rig: two cameras' intrinsics and the motion between them, read from the usual files.

A laparoscope moved by the robot is one camera in two poses (one intrinsics, the motion from the
kinematics). A stereo endoscope, or a benchmark pair, is two cameras: their principal points may differ, and
a pair that was rectified beforehand says so with a disparity offset (Middlebury's ``doffs = cx1 - cx0``;
depth ``Z = f B / (d + doffs)``). Ignoring it puts the depth off by a factor ``(d + doffs) / d`` (2.1x on
the Middlebury Motorcycle pair). Three formats, by file name:

- ``*.txt``: Middlebury's ``calib.txt`` (``cam0=[f 0 cx; 0 f cy; 0 0 1]``, ``cam1=[...]``, ``doffs``,
  ``baseline`` in mm, ``width``, ``height``): two rectified cameras side by side, camera 1 to the right.
- ``*.json``: ``{"K1": 3x3, "K2": 3x3, "R": 3x3, "T_m": [x, y, z], "width": W, "height": H}``; ``T_mm``
  instead of ``T_m`` for millimetres. ``X2 = R X1 + T``, as OpenCV's ``stereoCalibrate`` returns them.
- ``*.yml``, ``*.yaml``, ``*.xml``: an OpenCV ``FileStorage`` with ``K1``/``M1``, ``K2``/``M2``, ``R``,
  ``T``, ``width``/``image_width``, ``height``/``image_height``; ``T`` in millimetres (the usual
  chessboard unit) unless a ``units`` string says ``m``.
Lens distortion is not modelled: give undistorted (or rectified) images.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from console.vision.camera import Intrinsics
from console.vision.errors import ReconstructionError, read_json
from console.vision.pose import Motion

SUFFIXES = (".txt", ".json", ".yml", ".yaml", ".xml")


@dataclass(frozen=True)
class StereoCalibration:
    """Camera 1 (the output's frame), camera 2, and ``X_cam2 = R X_cam1 + t`` in metres."""

    intrinsics1: Intrinsics
    intrinsics2: Intrinsics
    motion: Motion

    @classmethod
    def load(cls, path: str | Path) -> StereoCalibration:
        """Read a rig from a file, its format told by its name (see the module docstring)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in SUFFIXES:
            raise ReconstructionError(
                f"{path}: a stereo calibration is a Middlebury calib.txt, a .json or an OpenCV .yml, .yaml "
                "or .xml"
            )
        if not path.is_file():
            raise ReconstructionError(f"{path}: no such stereo calibration file")
        import cv2

        try:
            if suffix == ".txt":
                return cls.from_middlebury(path.read_text())
            if suffix == ".json":
                return cls.from_json(read_json(path, "stereo calibration"))
            return cls.from_opencv(path)
        except (SystemError, cv2.error):  # OpenCV's own parser or accessors refused it
            raise ReconstructionError(
                f"{path}: not an OpenCV FileStorage file with the matrices K1, K2, R and T"
            ) from None
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
            first = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
            raise ReconstructionError(f"{path}: not a usable stereo calibration ({first})") from None

    @classmethod
    def from_middlebury(cls, text: str) -> StereoCalibration:
        """Middlebury 2014 ``calib.txt``: rectified cameras ``cam0`` (left, camera 1 here) and ``cam1``,
        ``baseline`` (mm) along x; ``doffs`` is already in the two principal points (``cx1 - cx0``)."""
        pairs = (line.split("=", 1) for line in text.splitlines() if "=" in line)
        fields = {k.strip(): v.strip() for k, v in pairs}
        w, h = int(fields["width"]), int(fields["height"])
        if not (0 < w <= 100_000 and 0 < h <= 100_000):
            raise ValueError(f"width and height must be 1 to 100000 px, got {w} and {h}")
        K0, K1 = _matrix(fields["cam0"]), _matrix(fields["cam1"])
        if "doffs" in fields and abs((K1[0, 2] - K0[0, 2]) - float(fields["doffs"])) > 1e-3:
            raise ValueError(f"doffs {fields['doffs']} is not cam1's cx minus cam0's")
        baseline_m = float(fields["baseline"]) * 1e-3
        if not (math.isfinite(baseline_m) and baseline_m > 0):
            raise ValueError(f"baseline must be a positive length in mm, got {fields['baseline']}")
        motion = Motion(np.eye(3), np.array([-baseline_m, 0.0, 0.0]))  # camera 2 to the right, along x
        return cls(Intrinsics.from_K(K0, w, h), Intrinsics.from_K(K1, w, h), motion)

    @classmethod
    def from_json(cls, data: dict) -> StereoCalibration:
        if "T_m" in data:
            t = np.asarray(data["T_m"], dtype=float).reshape(3)
        else:
            t = np.asarray(data["T_mm"], dtype=float).reshape(3) * 1e-3
        w, h = int(data["width"]), int(data["height"])
        return cls(
            Intrinsics.from_K(np.asarray(data["K1"], float), w, h),
            Intrinsics.from_K(np.asarray(data["K2"], float), w, h),
            Motion(np.asarray(data["R"], float), t),
        )

    @classmethod
    def from_opencv(cls, path: Path) -> StereoCalibration:
        import cv2

        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        if not fs.isOpened():
            raise ValueError("OpenCV cannot open it")
        try:

            def node(*names: str):
                for name in names:
                    n = fs.getNode(name)
                    if not n.empty():
                        return n
                raise KeyError(" or ".join(names))

            K1, K2 = (_mat(node(*names), (3, 3), names[0]) for names in (("K1", "M1"), ("K2", "M2")))
            R, T = _mat(node("R"), (3, 3), "R"), _mat(node("T"), (3,), "T")
            sides = (("width", "image_width"), ("height", "image_height"))
            w, h = (_size(node(*names), names[0]) for names in sides)
            for name in ("D1", "D2"):
                d = fs.getNode(name)
                m = None if d.empty() else d.mat()
                if m is not None and np.any(m != 0):
                    raise ValueError(
                        f"{name} holds lens distortion, which the console does not model: undistort (or "
                        "rectify) the images first and give the calibration of the images you pass"
                    )
            units = fs.getNode("units")
            scale = 1.0 if (not units.empty() and units.string().strip().lower() == "m") else 1e-3
        finally:
            fs.release()
        return cls(Intrinsics.from_K(K1, w, h), Intrinsics.from_K(K2, w, h), Motion(R, T * scale))

    @property
    def disparity_offset_px(self) -> float:
        """``cx2 - cx1``: what a rectified pair's raw disparity lacks (Middlebury's ``doffs``)."""
        return self.intrinsics2.cx_px - self.intrinsics1.cx_px


def _mat(node, shape: tuple[int, ...], name: str) -> np.ndarray:
    """An OpenCV FileStorage node as a finite float matrix of ``shape``."""
    m = node.mat()
    if m is None or m.size != int(np.prod(shape)):
        raise ValueError(f"{name} must be a matrix of {'x'.join(map(str, shape))} numbers")
    m = np.asarray(m, dtype=float).reshape(shape)
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name} holds a NaN or an infinity")
    return m


def _size(node, name: str) -> int:
    """An image side in pixels from a FileStorage node."""
    value = node.real()
    if not (node.isInt() or node.isReal()) or not 0 < value <= 100_000 or value != int(value):
        raise ValueError(f"{name} must be a whole number of pixels (1 to 100000)")
    return int(value)


def _matrix(text: str) -> np.ndarray:
    """``[a b c; d e f; g h i]`` as a 3x3 array."""
    rows = [r.split() for r in re.sub(r"[\[\]]", "", text).split(";")]
    m = np.array(rows, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"expected a 3x3 matrix of finite numbers, got {text[:80]!r}")
    return m
