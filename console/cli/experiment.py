"""``experiment``: a scripted task run headless, metrics printed as JSON."""

from console.cli import not_built


def register(subparsers) -> None:
    p = subparsers.add_parser("experiment", help="run a scripted task headless (not built yet)")
    p.set_defaults(func=not_built("experiment", "headless experiments"))
