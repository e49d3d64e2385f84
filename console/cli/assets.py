"""``assets``: regenerate the workstation's geometry JSON and link meshes (GLB) in ``assets/``."""

from console.cli import not_built


def register(subparsers) -> None:
    p = subparsers.add_parser("assets", help="regenerate link meshes and geometry in assets/ (not built yet)")
    p.set_defaults(func=not_built("assets", "mesh generation"))
