"""``reconstruct``: 3D surface reconstruction from two laparoscope images."""

from console.cli import not_built


def register(subparsers) -> None:
    p = subparsers.add_parser("reconstruct", help="reconstruct a surface from two images (not built yet)")
    p.set_defaults(func=not_built("reconstruct", "surface reconstruction"))
