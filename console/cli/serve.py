"""``serve``: the browser console (viser scene + REST API) around the real-time loop."""

from console.cli import not_built


def register(subparsers) -> None:
    p = subparsers.add_parser("serve", help="start the 3D console and REST API (not built yet)")
    p.set_defaults(func=not_built("serve", "the browser console"))
