"""``emulate``: a simulated device behind the UDP wire protocol, in its own process."""

from console.cli import not_built


def register(subparsers) -> None:
    p = subparsers.add_parser("emulate", help="run a device emulator behind the UDP link (not built yet)")
    p.set_defaults(func=not_built("emulate", "the device emulator"))
