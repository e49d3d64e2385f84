"""``assets``: regenerate the workstation's geometry JSON and link meshes (GLB) in ``assets/``."""

from __future__ import annotations

import argparse
from pathlib import Path

from console.cli import CliError

#: The repository's assets folder, the default output.
DEFAULT_OUT = Path(__file__).resolve().parents[2] / "assets"

HELP = """\
Regenerate the workstation's assets from the geometry in code (deterministic: the same bytes every run):

  slave_geometry.json  the slave's constants of section 3.1.2 (g_mf, s1w, s2w, p_o1m, p_o2m, p_wy, tool arm,
                       gripper) and its limits; read by console.kinematics.slave by default
  slave_links.glb      one mesh per rigid body of the slave (base, telescoping legs, platform, tool arm,
                       wrist, gripper, jaws), each in its own frame as slave.link_poses() places it
  master_links.glb     the same for the master (Impulse Engine 3000 base, gimbal, shaft, wrist, stylus)

examples:
  python -m console assets                       rewrite assets/ in the repository
  python -m console assets --out /tmp/a --preview /tmp/a/preview.png
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "assets",
        help="regenerate link meshes (GLB) and slave geometry (JSON) in assets/",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--out", metavar="DIR", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})"
    )
    p.add_argument(
        "--preview",
        metavar="PNG",
        type=Path,
        default=None,
        help="also draw both machines in a sample pose into this PNG (matplotlib)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from console.kinematics import meshes

    try:
        sizes = meshes.write_assets(args.out)
    except OSError as exc:
        raise CliError(f"cannot write assets to {args.out}: {exc}") from exc
    for name, size in sizes.items():
        print(f"wrote {args.out / name} ({size / 1024:.1f} KiB)")
    if args.preview is not None:
        meshes.render_preview(args.preview)
        print(f"wrote {args.preview}")
    return 0
