"""Where things stand in the operating room the console draws, and how big and what colour they are.

The scene's world frame is z-up (viser's default), metres. The slave's world is the fulcrum (trocar) frame:
its z axis points into the patient along the tool at zero insertion, so the fulcrum frame sits at the
abdominal wall with z pointing down (``console.kinematics.slave.T_ZUP_FULCRUM``). The master stands at the
surgeon's console, on the far side of a short gap, in its own base frame (origin at the gimbal centre, z up,
the stylus along -y at zero, pointing at the surgeon). With these two placements a hand motion and the tool
motion it commands point the same way on screen (:func:`R_fulcrum_master_base`).

Nothing here imports viser: the placements are plain 4x4 poses, and tests may use them without a browser.
"""

from __future__ import annotations

import numpy as np


def _pose(R: np.ndarray, p: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


#: The fulcrum (trocar) over the patient's abdomen: x along the table, z down into the body.
T_WORLD_FULCRUM = _pose(np.diag([1.0, -1.0, -1.0]), (0.30, 0.0, 1.00))

#: The master's base frame at the surgeon's console: z up, -y (the stylus) towards the surgeon at world -x.
T_WORLD_MASTER_BASE = _pose(
    np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
    (-0.35, 0.0, 0.98),
)


def R_fulcrum_master_base() -> np.ndarray:
    """Rotation that maps master-base directions to fulcrum directions as the scene places them.

    A hand pushed away from the surgeon moves the tool away from the surgeon; a hand raised raises the tool.
    """
    return T_WORLD_FULCRUM[:3, :3].T @ T_WORLD_MASTER_BASE[:3, :3]


#: Default tissue when the world does not describe one: a plane this deep below the fulcrum (m).
DEFAULT_TISSUE_DEPTH_M = 0.12
#: Side of the drawn tissue patch (m).
TISSUE_PATCH_SIZE_M = 0.16
#: Grid resolution of the tissue patch (vertices per side): light enough for software WebGL.
TISSUE_PATCH_RES = 24
#: The safety shell is drawn this far off the tissue when the safety layer does not publish a margin (m).
DEFAULT_SAFETY_MARGIN_M = 0.005

#: Force arrows: metres of arrow per newton (5 N -> 15 cm), and their thickness.
FORCE_ARROW_M_PER_N = 0.03
#: Arrows are drawn this far to the side of the point a force acts at (m), out of the tool shaft.
FORCE_ARROW_OFFSET_M = 0.015
FORCE_ARROW_SHAFT_M = 0.004
FORCE_ARROW_HEAD_M = 0.01
#: Forces smaller than this are not drawn (a zero-length arrow renders as a stray cone).
FORCE_ARROW_MIN_N = 0.02

#: Patient body and tables (drawn once): box sizes (m) and centres (world).
PATIENT_SIZE_M = (0.50, 0.36, 0.20)
PATIENT_CENTER_WORLD = (0.30, 0.0, 0.90)
TABLE_SIZE_M = (0.70, 0.50, 0.05)
TABLE_CENTER_WORLD = (0.30, 0.0, 0.775)
CONSOLE_SIZE_M = (0.30, 0.40, 0.04)
CONSOLE_CENTER_WORLD = (-0.35, 0.0, 0.87)

#: Initial camera of every new browser: both machines in view, from the side.
CAMERA_POSITION = (-0.16, -0.86, 1.40)
CAMERA_LOOK_AT = (0.12, 0.0, 1.13)

# Colours (RGB 0-255).
COLOR_MASTER = (110, 120, 135)
COLOR_SLAVE = (185, 190, 200)
COLOR_TOOL = (70, 75, 85)
COLOR_TISSUE = (214, 120, 120)
#: The tissue's opacity while a registration's overlay shows what lies under it ("X-ray eyes").
TISSUE_SEE_THROUGH_OPACITY = 0.3
COLOR_SHELL_IDLE = (250, 200, 60)
COLOR_SHELL_ACTIVE = (235, 60, 40)
COLOR_PATIENT = (230, 200, 180)
COLOR_TABLE = (90, 110, 130)
COLOR_TROCAR = (40, 160, 220)
COLOR_SCOPE = (30, 35, 40)
COLOR_FORCE_ENV = (220, 30, 30)
COLOR_FORCE_FEEDBACK = (245, 140, 0)
COLOR_TARGET = (60, 200, 90)
#: The lab view's ghost of the slave where the operator's video shows it (console.ui.ghost).
COLOR_GHOST = (90, 170, 255)
