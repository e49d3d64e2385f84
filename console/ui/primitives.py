"""Stand-in meshes for the machines' links when the generated GLB meshes are not in ``assets/`` yet.

Each is a few boxes and cylinders in its link's own frame, as ``console.kinematics`` places the frames
(see ``link_poses`` of the master and the slave): enough to see the machines move, light enough for
software WebGL. Dimensions in metres.
"""

from __future__ import annotations

import numpy as np
import trimesh

from console.ui import layout

Mesh = tuple[np.ndarray, np.ndarray]


def _mesh(m: trimesh.Trimesh) -> Mesh:
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def _rod(z0: float, z1: float, r: float, axis: int = 2) -> trimesh.Trimesh:
    a = np.zeros(3)
    b = np.zeros(3)
    a[axis], b[axis] = z0, z1
    return trimesh.creation.cylinder(radius=r, segment=(a, b), sections=12)


def _box(extents, center=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(center)
    return m


def _ball(r: float) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=1, radius=r)


def slave_links(
    tool_arm_length_m: float = 0.24, jaw_length_m: float = 0.015
) -> dict[str, tuple[Mesh, tuple]]:
    """``{link: ((vertices, faces), rgb)}`` for the slave's links (``kinematics.slave.LINK_NAMES``)."""
    grey, dark = layout.COLOR_SLAVE, layout.COLOR_TOOL
    out = {
        "base": (_mesh(_box((0.16, 0.16, 0.012), (0.0, -0.03, -0.008))), grey),
        "platform": (_mesh(_box((0.17, 0.17, 0.01), (0.0, -0.08, 0.0))), grey),
        "tool_arm": (_mesh(_rod(-0.02, tool_arm_length_m, 0.005)), dark),
        "wrist": (_mesh(_ball(0.0065)), dark),
        "gripper": (_mesh(_rod(0.0, 0.01, 0.005)), dark),
    }
    for jaw, y in (("jaw_1", 0.0012), ("jaw_2", -0.0012)):
        out[jaw] = (_mesh(_box((0.004, 0.0022, jaw_length_m), (0.0, y, jaw_length_m / 2))), dark)
    for leg in ("p3", "l1", "l2"):
        # The motor and tube from the base joint down the leg; the rod up the leg from the platform joint.
        out[f"leg_{leg}"] = (_mesh(_rod(-0.03, 0.12, 0.009)), grey)
        out[f"leg_{leg}_rod"] = (_mesh(_rod(-0.16, 0.0, 0.004)), dark)
    return out


def master_links(h_m: float = 0.17, w_m: float = 0.05) -> dict[str, tuple[Mesh, tuple]]:
    """``{link: ((vertices, faces), rgb)}`` for the master's links (``kinematics.master.LINK_NAMES``)."""
    grey, dark = layout.COLOR_MASTER, layout.COLOR_TOOL
    return {
        "base": (_mesh(_box((0.16, 0.16, 0.06), (0.0, 0.0, -0.07))), grey),
        "yoke": (_mesh(_box((0.11, 0.02, 0.05), (0.0, 0.0, -0.02))), grey),
        "gimbal": (_mesh(_ball(0.02)), grey),
        "arm": (_mesh(_rod(-0.04, h_m - 0.01, 0.007)), dark),
        "wrist": (_mesh(_ball(0.011)), dark),
        "fork": (_mesh(_box((0.012, 0.02, 0.03), (0.0, -0.01, 0.0))), grey),
        # The stylus runs along -y from the wrist centre through the handle point (its frame) and beyond.
        "stylus": (_mesh(_rod(-0.05, w_m, 0.006, axis=1)), (230, 230, 235)),
    }
