"""The two machines as sets of rigid bodies: a mesh per body and its pose from a snapshot.

With ``console.kinematics`` present, a body's pose is ``link_poses`` of the snapshot's joint state (master:
``joints_rad``; slave: ``serial``, ``actuators`` and the gripper opening) and its mesh comes from the
generated GLBs in ``assets/`` (``<robot>_links.glb`` with one node per link, or ``<robot>/<link>.glb``),
else from the stand-ins of :mod:`console.ui.primitives`. Without the kinematics the machines are drawn as a
few primitives posed from the Cartesian poses in the snapshot, so the console still shows something true.
"""

from __future__ import annotations

import functools
import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from console.kinematics import master as master_kin
from console.kinematics import slave as slave_kin
from console.ui import layout, primitives


@dataclass(frozen=True)
class Body:
    """One rigid body in its own frame: either GLB bytes or a triangle mesh with one colour."""

    name: str
    color: tuple[int, int, int]
    glb: bytes | None = None
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None


@dataclass(frozen=True)
class RobotModel:
    """Bodies and ``poses(snapshot) -> {body: T_base_body}`` (base: the fulcrum, or the master base).

    ``scales(snapshot)`` gives per-body (x, y, z) scale for primitives that stretch (the fallback shaft).
    """

    name: str
    bodies: dict[str, Body]
    poses: Callable[[dict], dict[str, np.ndarray]]
    scales: Callable[[dict], dict[str, tuple[float, float, float]]] | None = None
    from_kinematics: bool = False


def _glb_meshes(assets_dir: Path | None, robot: str, names) -> dict[str, bytes]:
    """GLB bytes per link: from ``<robot>/<link>.glb`` files, or split out of ``<robot>_links.glb``."""
    out: dict[str, bytes] = {}
    if assets_dir is None:
        return out
    for name in names:
        path = assets_dir / robot / f"{name}.glb"
        if path.is_file():
            out[name] = path.read_bytes()
    combined = assets_dir / f"{robot}_links.glb"
    if combined.is_file() and len(out) < len(names):
        split = _split_glb(str(combined), combined.stat().st_mtime_ns)
        out.update({k: v for k, v in split.items() if k in names and k not in out})
    return out


@functools.lru_cache(maxsize=8)
def _split_glb(path: str, mtime_ns: int) -> dict[str, bytes]:
    """One GLB per node of a combined file (cached: every console, test or browser reuses the split)."""
    scene = trimesh.load(path, force="scene")
    out = {}
    for node in scene.graph.nodes_geometry:
        _, geometry = scene.graph[node]
        # Meshes are authored in their link's frame: drop any node placement of the combined file.
        with io.BytesIO() as buf:
            trimesh.Scene(scene.geometry[geometry].copy()).export(buf, file_type="glb")
            out[node] = buf.getvalue()
    return out


def _kinematic(robot: str, joints_of, stand_ins, assets_dir: Path | None) -> RobotModel:
    link_poses = {"master": master_kin, "slave": slave_kin}[robot].link_poses
    names = tuple(link_poses(joints_of(None)))
    glbs = _glb_meshes(assets_dir, robot, names)
    bodies = {}
    for name in names:
        if name in glbs:
            bodies[name] = Body(name, layout.COLOR_SLAVE, glb=glbs[name])
        elif name in stand_ins:
            (v, f), color = stand_ins[name]
            bodies[name] = Body(name, color, vertices=v, faces=f)
    last: dict[str, np.ndarray] = {}

    def poses(snap: dict) -> dict[str, np.ndarray]:
        nonlocal last
        try:
            last = {k: T for k, T in link_poses(joints_of(snap)).items() if k in bodies}
        except ValueError:
            pass  # joints the model refuses (out of its workspace): keep the last drawable pose
        return last

    return RobotModel(robot, bodies, poses, from_kinematics=True)


def _master_joints(snap: dict | None):
    return np.zeros(6) if snap is None else np.asarray(snap["master"]["joints_rad"], dtype=float)


def _slave_joints(snap: dict | None):
    from console.kinematics import slave

    if snap is None:
        T = np.eye(4)
        T[2, 3] = 0.1
        return slave.inverse_kinematics(T)
    s = snap["slave"]
    return slave.SlaveJoints(
        slave.SerialJoints(*map(float, s["serial"])),
        slave.SlaveActuators(*map(float, s["actuators"])),
        float(s["gripper_opening_m"]),
    )


def master_model(assets_dir: Path | None) -> RobotModel:
    return _kinematic("master", _master_joints, primitives.master_links(), assets_dir)


def slave_model(assets_dir: Path | None) -> RobotModel:
    return _kinematic("slave", _slave_joints, primitives.slave_links(), assets_dir)
