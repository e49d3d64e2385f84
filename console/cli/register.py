"""``register``: a preoperative model registered onto a reconstructed surface (report chapter 7)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from console.cli import CliError

HELP = """\
Register a preoperative MODEL (the organ's surface and its internal targets, from MRI/CT) onto a
reconstructed SURFACE, and write where the model is in the surface's frame: T_patient_model (4x4, metres),
the fitness (share of the surface the model explains within 3 mm), the inlier RMSE, success and its reason.

MODEL: any mesh trimesh reads (STL, PLY, OBJ, GLB, ...); in a scene (GLB) the largest mesh is the surface and
the others are targets, by name. Millimetres are recognised (a model over 3 m across) and scaled.
SURFACE: a mesh or point cloud (PLY, OBJ, STL: its vertices), e.g. `reconstruct --mesh surface.ply`, or a
.npy (N, 3) point array in metres (NaN rows skipped). A depth map (H, W) is not points: mesh it first.

--init global (default) aligns from anywhere (FPFH features + RANSAC, then robust point-to-plane ICP);
--init identity runs the ICP alone, for a model already within about a centimetre. --nonrigid adds a
smooth displacement field fitted to the surface's normal residuals after the rigid result (which it does
not change): the surface fit and, with --truth, the targets' error after it. A surface the model does not
explain (fitness < 0.8 or inlier RMSE > 1.5 mm) is reported as failed (exit code 1) rather than as a
confident pose.

examples:
  python -m console register --synthetic /tmp/reg                write a model, a surface and their truth
  python -m console register /tmp/reg/model.glb /tmp/reg/surface.ply --truth /tmp/reg/truth.json \\
      --out /tmp/reg/T.json --json
  python -m console register liver.stl surface.ply --nonrigid --out T.json
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "register",
        help="register a preoperative model (organ, tumour, vessels) onto a reconstructed surface",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("model", nargs="?", metavar="MODEL", help="preoperative model: STL, PLY, OBJ, GLB, ...")
    p.add_argument("surface", nargs="?", metavar="SURFACE", help="reconstructed surface: PLY/OBJ/STL or .npy")
    p.add_argument("--init", choices=("global", "identity"), default="global", help="initial alignment")
    p.add_argument("--nonrigid", action="store_true", help="add a smooth non-rigid refinement")
    p.add_argument("--out", metavar="T.json", help="where to write the result (JSON)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--truth", metavar="TRUTH.json", help="a known pose (from --synthetic): report the TRE")
    p.add_argument(
        "--synthetic",
        metavar="DIR",
        help="instead: write a synthetic model.glb, surface.ply and truth.json to DIR",
    )
    p.add_argument("--seed", type=int, default=0, help="scene seed of --synthetic")
    p.add_argument("--deformation-mm", type=float, default=0.0, help="--synthetic's deformation amplitude")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.synthetic:
        return write_synthetic(args)
    if not args.model or not args.surface:
        raise CliError("give MODEL and SURFACE (or --synthetic DIR to make a pair to try)")
    if args.out is None:
        raise CliError("--out T.json is required")
    out = Path(args.out)
    if out.is_dir():
        raise CliError(f"--out {out} is a directory; give a file name")
    return run_register(args, out)


def load_surface(path: str):
    """(N, 3) points in metres from a .npy array or a mesh/point-cloud file's vertices."""
    import numpy as np
    import trimesh

    p = Path(path)
    if not p.is_file():
        raise CliError(f"SURFACE {p}: no such file")
    if p.suffix.lower() == ".npy":
        try:
            pts = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise CliError(f"SURFACE {p}: not a numpy array ({exc})") from None
        if pts.ndim == 2 and pts.shape[1] != 3:
            raise CliError(f"SURFACE {p}: a {pts.shape} array looks like a depth map, not (N, 3) points; "
                           "mesh it first (reconstruct --mesh surface.ply)")  # fmt: skip
        return pts.reshape(-1, 3) if pts.ndim == 2 else pts
    try:
        loaded = trimesh.load(str(p), process=False)
    except Exception as exc:  # trimesh raises many kinds on a file it cannot parse
        raise CliError(f"SURFACE {p}: not a mesh or point cloud trimesh can read ({exc})") from None
    geometry: object = loaded
    if isinstance(loaded, trimesh.Scene):
        geometry = loaded.to_geometry() if loaded.geometry else None
    vertices = getattr(geometry, "vertices", None)
    if vertices is None or len(vertices) == 0:
        raise CliError(f"SURFACE {p}: holds no points")
    return np.asarray(vertices, float)


def run_register(args: argparse.Namespace, out: Path) -> int:
    from console.vision.preop import SceneTruth, load_model
    from console.vision.registration import register

    truth = None
    if args.truth:
        try:
            truth = SceneTruth.from_json(json.loads(Path(args.truth).read_text()))
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise CliError(f"cannot read --truth {args.truth}: {exc}") from None
    try:
        model = load_model(args.model)
    except ValueError as exc:
        raise CliError(f"MODEL {exc}") from None
    points = load_surface(args.surface)
    bar = _Bar()
    try:
        result = register(model, points, init=args.init, nonrigid=args.nonrigid, truth=truth, progress=bar)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    finally:
        bar.close()
    summary = result.to_json()
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(summary, indent=2))
    except OSError as exc:
        raise CliError(f"--out {out}: cannot write ({exc.strerror or exc})") from None
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        word = "registered" if result.succeeded else "FAILED"
        tre = "" if result.tre_mm is None else f", TRE {result.tre_mm:.2f} mm"
        print(f"{word}: {result.reason}{tre} ({result.timing_s['total_s']:.2f} s) -> {out}")
        if result.nonrigid is not None:
            nr_tre = "" if result.tre_nonrigid_mm is None else f", TRE {result.tre_nonrigid_mm:.2f} mm"
            print(f"non-rigid: inlier RMSE {result.nonrigid_rmse_mm:.2f} mm{nr_tre}")
    return 0 if result.succeeded else 1


def write_synthetic(args: argparse.Namespace) -> int:
    import trimesh

    from console.vision.preop import model_scene, synthetic_scene

    d = Path(args.synthetic)
    d.mkdir(parents=True, exist_ok=True)
    model, points, truth = synthetic_scene(args.seed, deformation_mm=args.deformation_mm)
    model_scene(model).export(d / "model.glb")
    trimesh.PointCloud(points).export(d / "surface.ply")
    (d / "truth.json").write_text(json.dumps(truth.to_json(), indent=2))
    files = ["model.glb", "surface.ply", "truth.json"]
    if args.json:
        print(json.dumps({"dir": str(d), "files": files, "points": len(points),
                          "model_vertices": len(model.surface.vertices)}, indent=2))  # fmt: skip
    else:
        print(f"wrote a synthetic model, a {len(points)}-point surface and their truth to {d}; try:")
        print(f"  python -m console register {d}/model.glb {d}/surface.ply --truth {d}/truth.json "
              f"--out {d}/T.json")  # fmt: skip
    return 0


class _Bar:
    """A tqdm bar on stderr (stdout stays pure JSON), silent when stderr is not a terminal."""

    def __init__(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=100, desc="register", unit="%", file=sys.stderr, disable=None, leave=False)

    def __call__(self, fraction: float, stage: str) -> None:
        self.bar.set_description(stage, refresh=False)
        self.bar.n = round(100 * min(max(fraction, 0.0), 1.0))
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()
