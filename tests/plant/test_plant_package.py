"""The plant package: its public surface, and that it stays pure math (no I/O, threads or clocks)."""

from __future__ import annotations

import ast
import pathlib

import console.plant as plant

FORBIDDEN = {"viser", "fastapi", "uvicorn", "threading", "multiprocessing", "asyncio", "time", "socket"}


def test_public_names_resolve():
    for name in plant.__all__:
        assert getattr(plant, name) is not None


def test_plant_modules_import_no_io_threads_or_clocks():
    root = pathlib.Path(plant.__file__).parent
    for path in root.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module.split(".")[0]]
            else:
                continue
            assert not FORBIDDEN.intersection(names), f"{path.name} imports {names}"
