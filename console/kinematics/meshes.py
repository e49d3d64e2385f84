"""Link meshes of the master and the slave, built with trimesh from the geometry, one per rigid body.

Each mesh is drawn in its body's own frame, the frame :func:`console.kinematics.slave.link_poses` and
:func:`console.kinematics.master.link_poses` return, so a viewer places it with that pose unchanged. Colours
are per-vertex (every primitive keeps its own vertices, so colours never bleed across parts).

Slave: the gross stage's base plate (M frame) hangs from a stand; each lead-screw leg is drawn as a
telescoping actuator in three bodies (motor and outer tube at the base joint, a middle tube at the leg's
midpoint, a rod ending in the platform joint); the platform carries the tool-roll motor; the 24 cm, 10 mm
tool arm ends in the millirobot's wrist, its roll link and two jaws. Master: the Impulse Engine 3000's
housing, its gimbal (outer ring about y, inner bearing about x), the sliding shaft, the added wrist and the
stylus.

``python -m console assets`` writes them as ``assets/slave_links.glb`` and ``assets/master_links.glb``.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import trimesh

from console.kinematics import master as master_kin
from console.kinematics import slave as slave_kin

SLAVE_GLB = "slave_links.glb"
MASTER_GLB = "master_links.glb"

#: Facets around a cylinder: round enough at viewing distance, small enough to keep both files < 1 MB.
SECTIONS = 20

ALUMINIUM = (178, 183, 190, 255)
DARK = (58, 60, 66, 255)
MOTOR = (28, 28, 32, 255)
STEEL = (214, 216, 220, 255)
ANODIZED = (52, 101, 164, 255)
MILLIROBOT = (222, 150, 52, 255)
GRIP = (40, 40, 44, 255)


def _colour(mesh: trimesh.Trimesh, rgba) -> trimesh.Trimesh:
    mesh.unmerge_vertices()  # flat facets: a viewer's computed normals then show edges crisply
    mesh.visual.vertex_colors = np.tile(np.asarray(rgba, dtype=np.uint8), (len(mesh.vertices), 1))
    return mesh


def _axis_frame(axis: str, centre) -> np.ndarray:
    """Transform taking trimesh's z-aligned primitives to ``axis`` ('x', 'y' or 'z') at ``centre``."""
    T = np.eye(4)
    if axis == "x":
        T[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    elif axis == "y":
        T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    T[:3, 3] = centre
    return T


def cylinder(radius: float, a: float, b: float, rgba, axis: str = "z", at=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """Cylinder along ``axis`` from coordinate ``a`` to ``b`` on it, through the point ``at``."""
    k = "xyz".index(axis)
    centre = np.array(at, dtype=float)
    centre[k] = 0.5 * (a + b)
    m = trimesh.creation.cylinder(radius=radius, height=abs(b - a), sections=SECTIONS)
    m.apply_transform(_axis_frame(axis, centre))
    return _colour(m, rgba)


def box(extents, centre, rgba) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    return _colour(m, rgba)


def sphere(radius: float, centre, rgba) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    m.apply_translation(centre)
    return _colour(m, rgba)


def hull(points, rgba) -> trimesh.Trimesh:
    return _colour(trimesh.convex.convex_hull(np.asarray(points, dtype=float)), rgba)


def _join(parts) -> trimesh.Trimesh:
    return trimesh.util.concatenate(parts)


def slave_link_meshes(geometry: slave_kin.SlaveGeometry | None = None) -> dict[str, trimesh.Trimesh]:
    """``{body: mesh}`` for every name in ``slave.LINK_NAMES``, each in its own frame (metres)."""
    g = slave_kin.default_slave_geometry() if geometry is None else geometry
    lim = g.limits
    # Stage length: three overlapping stages reach 3x it (>= the longest stroke), and none pokes past a
    # joint at the shortest stroke.
    tube = lim.lead_screw_min_m
    assert 3.0 * tube > lim.lead_screw_max_m, "telescoping legs: stages too short for the stroke"
    joints_m = np.array([(0.0, 0.0, 0.0), g.p_o1m_m, g.p_o2m_m])
    centre = joints_m.mean(axis=0)
    plate_r = float(np.max(np.linalg.norm(joints_m - centre, axis=1))) + 0.035
    base = [cylinder(plate_r, -0.052, -0.040, ALUMINIUM, at=centre)]
    base += [box((0.010, 0.010, 0.034), (x, y, -0.023), DARK) for x, y, _ in joints_m]
    # A cantilever arm to a column standing beside the operating table, 15 cm below the incision.
    post_x, floor_z = centre[0] + plate_r + 0.13, g.g_mf[2][3] + 0.15
    base += [
        box((0.16, 0.03, 0.012), (centre[0] + plate_r + 0.06, centre[1], -0.046), ALUMINIUM),
        box((0.035, 0.035, floor_z + 0.052), (post_x, centre[1], 0.5 * (floor_z - 0.052)), DARK),
    ]
    out = {"base": _join(base)}
    for leg in ("p3", "l1", "l2"):
        out[f"leg_{leg}"] = _join(
            [
                box((0.012, 0.012, 0.012), (0, 0, 0), DARK),
                cylinder(0.013, 0.008, 0.055, MOTOR),
                cylinder(0.009, 0.055, tube, ALUMINIUM),
            ]
        )
        out[f"leg_{leg}_mid"] = cylinder(0.007, -0.5 * tube, 0.5 * tube, STEEL)
        out[f"leg_{leg}_rod"] = _join([cylinder(0.005, -tube, -0.006, STEEL), sphere(0.008, (0, 0, 0), DARK)])
    P = np.array([0.0, g.p_wy_m, 0.0])
    corners = [np.zeros(3), np.array(g.s1w_m), np.array(g.s2w_m)]
    outline = [c + 0.018 * (c - P) / np.linalg.norm(c - P) for c in corners]
    out["platform"] = _join(
        [
            hull([(*c[:2], z) for c in outline for z in (-0.004, 0.004)], ANODIZED),
            cylinder(0.011, -0.012, 0.006, DARK, at=P),
            cylinder(0.014, -0.050, -0.004, MOTOR, at=P + np.array([0.0, 0.034, 0.0])),
        ]
    )
    L, r = g.tool_arm_length_m, 0.5 * g.tool_diameter_m
    out["tool_arm"] = _join(
        [
            cylinder(r, -0.06, L - 0.006, STEEL),
            cylinder(0.012, -0.030, -0.015, DARK),
            box((0.006, 0.004, 0.012), (0.013, 0.0, -0.0225), MILLIROBOT),  # shows the roll
            cylinder(0.007, -0.075, -0.060, MILLIROBOT),  # hydraulic connector
            box((0.006, 0.0015, 0.010), (0.0, 0.0042, L - 0.002), STEEL),
            box((0.006, 0.0015, 0.010), (0.0, -0.0042, L - 0.002), STEEL),
        ]
    )
    out["wrist"] = _join(
        [cylinder(0.0022, -0.0055, 0.0055, DARK, axis="y"), cylinder(r * 0.9, -0.002, 0.005, MILLIROBOT)]
    )
    pivot = g.wrist_to_jaw_pivot_m
    out["gripper"] = _join(
        [
            cylinder(r * 0.9, 0.005, pivot - 0.0015, MILLIROBOT),
            box((0.0012, 0.006, 0.004), (0.0033, 0.0, pivot), MILLIROBOT),
            box((0.0012, 0.006, 0.004), (-0.0033, 0.0, pivot), MILLIROBOT),
            cylinder(0.0009, -0.0042, 0.0042, DARK, axis="x", at=(0.0, 0.0, pivot)),
        ]
    )
    J = g.jaw_length_m
    for name, side in (("jaw_1", 1.0), ("jaw_2", -1.0)):
        pts = [(x, side * y, 0.0) for x in (-0.0024, 0.0024) for y in (0.0, 0.0022)]
        pts += [(x, side * y, J) for x in (-0.0010, 0.0010) for y in (0.0, 0.0008)]
        out[name] = hull(pts, STEEL)
    return out


def master_link_meshes(geometry: master_kin.MasterGeometry | None = None) -> dict[str, trimesh.Trimesh]:
    """``{body: mesh}`` for every name in ``master.LINK_NAMES``, each in its own frame (metres)."""
    g = master_kin.DEFAULT_GEOMETRY if geometry is None else geometry
    h, w = g.h_m, g.w_m
    out = {
        "base": _join(
            [
                box((0.22, 0.20, 0.10), (0.0, 0.0, -0.10), DARK),
                cylinder(0.07, -0.050, -0.042, GRIP),
                box((0.02, 0.012, 0.06), (0.0, 0.066, -0.02), DARK),
                box((0.02, 0.012, 0.06), (0.0, -0.066, -0.02), DARK),
                *[
                    box((0.03, 0.03, 0.01), (x, y, -0.155), GRIP)
                    for x in (-0.09, 0.09)
                    for y in (-0.08, 0.08)
                ],
            ]
        ),
        "yoke": _join(
            [
                _colour(
                    trimesh.creation.annulus(r_min=0.040, r_max=0.048, height=0.012, sections=32), ALUMINIUM
                ),
                cylinder(0.004, 0.046, 0.062, STEEL, axis="y"),
                cylinder(0.004, -0.062, -0.046, STEEL, axis="y"),
            ]
        ),
        "gimbal": _join(
            [cylinder(0.014, -0.025, 0.025, ALUMINIUM), cylinder(0.0035, -0.042, 0.042, STEEL, axis="x")]
        ),
        "arm": _join([cylinder(0.006, -0.11, h - 0.012, STEEL), cylinder(0.010, -0.118, -0.106, DARK)]),
        "wrist": _join(
            [
                cylinder(0.011, -0.030, -0.012, ANODIZED),
                box((0.004, 0.014, 0.034), (0.019, 0.0, -0.006), ANODIZED),
                box((0.004, 0.014, 0.034), (-0.019, 0.0, -0.006), ANODIZED),
                box((0.042, 0.014, 0.004), (0.0, 0.0, -0.021), ANODIZED),
            ]
        ),
        "fork": _join(
            [
                box((0.026, 0.012, 0.012), (0.0, 0.0, 0.0), ALUMINIUM),
                cylinder(0.0025, -0.021, 0.021, STEEL, axis="x"),
                cylinder(0.008, -0.012, 0.012, MOTOR, axis="y"),  # the stylus roll motor
            ]
        ),
        "stylus": _join(
            [
                cylinder(0.0055, -0.075, w - 0.012, ANODIZED, axis="y"),
                cylinder(0.0075, -0.035, 0.015, GRIP, axis="y"),
                _colour(
                    trimesh.creation.cone(radius=0.0055, height=0.014, sections=SECTIONS).apply_transform(
                        _axis_frame("y", (0.0, -0.075, 0.0)) @ np.diag([1.0, 1.0, -1.0, 1.0])
                    ),
                    STEEL,
                ),
            ]
        ),
    }
    return out


def to_glb(meshes: dict[str, trimesh.Trimesh]) -> bytes:
    """One GLB holding each body as a named node with an identity transform."""
    scene = trimesh.Scene()
    for name in sorted(meshes):
        scene.add_geometry(meshes[name], geom_name=name, node_name=name)
    return scene.export(file_type="glb")


def load_link_meshes(path: str | Path) -> dict[str, trimesh.Trimesh]:
    """``{body: mesh}`` from a GLB written by :func:`to_glb` (e.g. ``assets/slave_links.glb``)."""
    data = Path(path).read_bytes()
    scene = trimesh.load(io.BytesIO(data), file_type="glb", force="scene")
    return {name: scene.geometry[name] for name in scene.geometry}


def write_assets(out_dir: str | Path) -> dict[str, int]:
    """Write the slave geometry JSON and both GLBs into ``out_dir``; returns ``{file name: bytes}``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    geometry = slave_kin.SlaveGeometry.design()
    files = {
        "slave_geometry.json": geometry.to_json().encode(),
        SLAVE_GLB: to_glb(slave_link_meshes(geometry)),
        MASTER_GLB: to_glb(master_link_meshes()),
    }
    for name, data in files.items():
        (out_dir / name).write_bytes(data)
    return {name: len(data) for name, data in files.items()}


def posed_scene(meshes: dict[str, trimesh.Trimesh], poses: dict[str, np.ndarray], T_view_world=None):
    """The bodies placed at ``poses`` (optionally re-expressed by ``T_view_world``), concatenated."""
    T_view_world = np.eye(4) if T_view_world is None else np.asarray(T_view_world)
    return trimesh.util.concatenate(
        [meshes[n].copy().apply_transform(T_view_world @ poses[n]) for n in poses]
    )


def render_preview(path: str | Path, slave_joints=None, master_joints=None, dpi: int = 110) -> None:
    """Draw both machines (slave z-up, master beside it) with matplotlib into a PNG, for a quick look."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if slave_joints is None:
        tilt = np.eye(4)
        tilt[:3, :3] = trimesh.transformations.rotation_matrix(math.radians(20), (1, 0.3, 0))[:3, :3]
        tilt[:3, 3] = tilt[:3, 2] * 0.12 + tilt[:3, 2] * 0.025
        slave_joints = slave_kin.inverse_kinematics(tilt, gripper_opening_m=0.006)
    master_joints = np.array([0.2, -0.15, 0.02, 0.3, 0.4, 0.5]) if master_joints is None else master_joints
    scenes = [
        ("slave (fulcrum frame, shown z-up)",
         posed_scene(slave_link_meshes(), slave_kin.link_poses(slave_joints), slave_kin.T_ZUP_FULCRUM)),
        ("master (base frame)", posed_scene(master_link_meshes(), master_kin.link_poses(master_joints))),
    ]  # fmt: skip
    fig = plt.figure(figsize=(12, 6.5), dpi=dpi)
    light = np.array([0.4, -0.5, 0.8]) / np.linalg.norm([0.4, -0.5, 0.8])
    for k, (title, mesh) in enumerate(scenes):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        tris = mesh.vertices[mesh.faces]
        rgb = mesh.visual.vertex_colors[mesh.faces[:, 0], :3] / 255.0
        shade = 0.45 + 0.55 * np.abs(mesh.face_normals @ light)
        ax.add_collection3d(Poly3DCollection(tris, facecolors=rgb * shade[:, None], edgecolors="none"))
        lo, hi = mesh.bounds
        mid, span = (lo + hi) / 2, float(np.max(hi - lo)) / 2
        ax.set(xlim=(mid[0] - span, mid[0] + span), ylim=(mid[1] - span, mid[1] + span))
        ax.set(zlim=(mid[2] - span, mid[2] + span), title=title, xlabel="x (m)", ylabel="y (m)")
        ax.view_init(elev=18, azim=-60)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
