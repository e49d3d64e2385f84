"""The packages of ``console`` form layers, and no import runs back up: a device does not know the world that
drives it, the world does not know the links that may stand in for its devices, the loop knows no viewer."""

from __future__ import annotations

import ast
import pathlib

import console

#: Lowest first. A package imports only from the layers below its own (not from a neighbour in its layer).
LAYERS = (
    ("_jit", "config", "lifetime", "net", "auth"),
    ("kinematics", "teleop", "safety"),
    ("plant",),
    ("devices",),
    ("sim", "link"),
    ("record", "vision"),
    ("ui", "api"),
    ("app", "worlds"),
    ("bench",),
    ("cli",),
    ("__main__", "__init__"),
)

ROOT = pathlib.Path(console.__file__).parent


def _package(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    return rel.parts[0]


def _imports() -> list[tuple[str, str, str]]:
    """``(package, imported package, file)`` for each import of another package, also in functions."""
    out = []
    for f in ROOT.rglob("*.py"):
        pkg = _package(f)
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                parts = name.split(".")
                if parts[0] == "console" and len(parts) > 1 and parts[1] != pkg:
                    out.append((pkg, parts[1], str(f.relative_to(ROOT))))
    return out


def _layer(pkg: str) -> int:
    for i, layer in enumerate(LAYERS):
        if pkg in layer:
            return i
    raise AssertionError(f"console/{pkg} is in no layer of tests/test_layers.py: place it")


def test_every_package_has_a_layer():
    for path in ROOT.iterdir():
        if path.suffix == ".py" or (path.is_dir() and (path / "__init__.py").exists()):
            _layer(path.stem if path.suffix else path.name)


def test_no_import_runs_back_up():
    upward = [
        f"{f}: {pkg} (layer {_layer(pkg)}) imports {dep} (layer {_layer(dep)})"
        for pkg, dep, f in _imports()
        if _layer(dep) >= _layer(pkg)
    ]
    assert not upward, "\n".join(upward)


def test_linked_devices_share_the_models_state_not_their_plants():
    from console.devices.master_arm import MasterArm
    from console.devices.master_reading import MasterReading
    from console.devices.slave_arm import SlaveArm
    from console.devices.slave_command import SlaveCommand
    from console.link.itp_master import ItpMaster
    from console.link.itp_slave import ItpSlave
    from console.link.udp_master import UdpMaster
    from console.link.udp_slave import UdpSlave

    for linked in (UdpMaster, ItpMaster):
        assert issubclass(linked, MasterReading) and not issubclass(linked, MasterArm)
    for linked in (UdpSlave, ItpSlave):
        assert issubclass(linked, SlaveCommand) and not issubclass(linked, SlaveArm)
