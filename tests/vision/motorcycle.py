"""The Middlebury Motorcycle pair that scikit-image ships, down-sampled: its calibration (from the
``stereo_motorcycle`` docstring) and ground-truth depth, for the tests that take it as a real stereo rig."""

from __future__ import annotations

import numpy as np

F_PX, CX0, CY, DOFFS, BASELINE_MM, W, H = 994.978, 311.193, 254.877, 31.086, 193.001, 741, 500
#: Its Middlebury ``calib.txt``: camera 1's principal point is ``doffs`` to the right of camera 0's.
CALIB_TXT = f"""cam0=[{F_PX} 0 {CX0}; 0 {F_PX} {CY}; 0 0 1]
cam1=[{F_PX} 0 {CX0 + DOFFS}; 0 {F_PX} {CY}; 0 0 1]
doffs={DOFFS}
baseline={BASELINE_MM}
width={W}
height={H}
ndisp=270
"""
#: Camera-0 depths the scene spans (m): about 2.1 to 5.0.
DEPTH_RANGE_M = (1.0, 6.0)


def depth_truth(disp: np.ndarray) -> np.ndarray:
    """Camera-0 depth (m) from the ground-truth disparity (Middlebury: ``Z = f B / (d + doffs)``); NaN where
    the disparity is not finite (no ground truth)."""
    d = np.where(np.isfinite(disp), disp, np.nan)
    return F_PX * BASELINE_MM * 1e-3 / (d + DOFFS)
