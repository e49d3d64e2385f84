"""``reconstruct``: 3D surface reconstruction from two laparoscope images (report chapter 7)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

HELP = """\
Reconstruct the tissue surface seen in LEFT from two laparoscope images, LEFT and RIGHT (two frames of the
moving scope), and write its depth map: float32 .npy of LEFT's shape, camera-1 z in metres, NaN where no
depth was validated. Camera axes are OpenCV's (x right, y down, z forward).

Camera: --intrinsics K.json ({"K": 3x3, "width": W, "height": H}, a calibrated scope) or --fov-deg DEG
(the report's calibration: square pixels, focal length from the diagonal field of view, image centre from
the circular field of view's rim when the frame has one, a black border reaching its corners; else the
frame's centre). A stereo rig (two cameras, e.g. a stereo endoscope or a benchmark pair
rectified beforehand): --stereo-calib CALIB, both cameras and the motion between them, from a Middlebury
calib.txt (its doffs is the principal points' offset), a .json {"K1", "K2", "R", "T_m" or "T_mm", "width",
"height"} or an OpenCV .yml/.yaml/.xml (K1, K2, R, T in mm unless units: m).

Motion: --motion MOTION.json ({"R": 3x3, "t_m": [x, y, z]}, X2 = R X1 + t, camera 1 to camera 2, metres),
e.g. from the scope holder's kinematics: depth is then metric, and only as good as that baseline (a 10 %
baseline error is a 10 % depth error). Without it the motion is estimated from the images and the scale is
unknown: depth comes out in units of the camera's displacement, unless --baseline-mm gives it.

Methods: sgbm (default; dense semi-global matching with a left-right check, texture-free regions left
invalid) or report (the report's correlation stereo in a +-4 px band around the epipolar lines with
back-validation, then interpolation of the validated depths).

examples:
  python -m console reconstruct --synthetic /tmp/pair          write a synthetic pair to try it on
  python -m console reconstruct /tmp/pair/left.png /tmp/pair/right.png \\
      --intrinsics /tmp/pair/intrinsics.json --motion /tmp/pair/motion.json \\
      --out /tmp/depth.npy --mesh /tmp/surface.ply --json
  python -m console reconstruct /tmp/pair/left.png /tmp/pair/right.png --fov-deg 68 --method report \\
      --out /tmp/depth_report.npy
  python -m console reconstruct im0.png im1.png --stereo-calib calib.txt --depth-range-mm 1000 6000 \\
      --out /tmp/depth.npy                                     a Middlebury pair, metric depth
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reconstruct",
        help="reconstruct a surface (depth map, mesh) from two laparoscope images",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("left", nargs="?", metavar="LEFT", help="first image (its camera frame is the output's)")
    p.add_argument("right", nargs="?", metavar="RIGHT", help="second image, same size")
    cam = p.add_mutually_exclusive_group()
    cam.add_argument("--fov-deg", type=float, metavar="DEG", help="diagonal field of view (report: 68)")
    cam.add_argument(
        "--intrinsics", metavar="K.json", help='calibration: {"K": 3x3, "width": W, "height": H}'
    )
    cam.add_argument(
        "--stereo-calib",
        metavar="CALIB",
        help="a stereo rig's calibration (both cameras and their motion): Middlebury calib.txt, .json or "
        "OpenCV .yml/.yaml/.xml",
    )
    p.add_argument(
        "--motion", metavar="MOTION.json", help='camera motion {"R": 3x3, "t_m": [x, y, z]} (metres)'
    )
    p.add_argument(
        "--out", metavar="DEPTH.npy", help="where to write the depth map (float32, metres, NaN invalid)"
    )
    p.add_argument(
        "--mesh", metavar="OUT.ply", help="also write a vertex-coloured triangle mesh (.ply, .obj, .glb)"
    )
    p.add_argument(
        "--pose",
        metavar="POSE.json",
        help='register the mesh in the robot frame: {"T_fulcrum_cam": 4x4} of the first camera',
    )
    p.add_argument(
        "--method", choices=("sgbm", "report"), default="sgbm", help="stereo method (default sgbm)"
    )
    p.add_argument(
        "--measure",
        choices=("report", "zncc"),
        default="report",
        help="correlation of --method report: <I1,I2>/(|I1||I2|) or zero-mean NCC (default report)",
    )
    p.add_argument(
        "--depth-range-mm",
        type=float,
        nargs=2,
        metavar=("NEAR", "FAR"),
        help="camera-1 depths to search (default 50 150 with --motion, from the feature matches without)",
    )
    p.add_argument(
        "--baseline-mm",
        type=float,
        metavar="MM",
        help="how far the camera moved, to scale an estimated motion (no --motion); with --synthetic, the "
        "pair's baseline (default 10)",
    )
    p.add_argument("--json", action="store_true", help="print timing, density and method as one JSON object")
    p.add_argument(
        "--synthetic",
        metavar="DIR",
        help="instead: write a synthetic laparoscope pair (left.png, right.png, intrinsics.json, "
        "motion.json, pose.json, depth_gt.npy) to DIR",
    )
    p.add_argument("--size", default="640x480", metavar="WxH", help="size of the --synthetic pair (640x480)")
    p.add_argument("--seed", type=int, default=0, help="scene seed of the --synthetic pair")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from console.cli import CliError
    from console.vision import ReconstructionError

    try:
        if args.synthetic:
            return write_synthetic(args)
        return run_reconstruct(args)
    except ReconstructionError as exc:
        raise CliError(str(exc)) from exc


#: Mesh formats ``--mesh`` writes (trimesh's exporters for a triangle mesh with vertex colours).
MESH_FORMATS = ("ply", "obj", "glb", "gltf", "stl", "off")


def _outputs(out_arg: str, mesh_arg: str | None):
    """``(depth path, mesh path or None)``: ``.npy`` added as numpy adds it, the folders made, a folder that
    cannot be written or a mesh format that cannot be written refused (CliError) before any work."""
    import os

    from console.cli import CliError

    out = Path(out_arg)
    if out.is_dir():
        raise CliError(f"--out {out} is a directory; give a file name")
    if out.suffix != ".npy":
        out = out.with_name(out.name + ".npy")  # what numpy writes: say so
    paths = [("--out", out)]
    mesh = None
    if mesh_arg is not None:
        mesh = Path(mesh_arg)
        ext = mesh.suffix.lower().lstrip(".")
        if ext not in MESH_FORMATS:
            raise CliError(f"--mesh {mesh_arg}: cannot write .{ext or '(none)'}; use one of "
                           f"{', '.join('.' + f for f in MESH_FORMATS)}")  # fmt: skip
        paths.append(("--mesh", mesh))
    for flag, p in paths:
        if p.is_dir():
            raise CliError(f"{flag} {p} is a directory; give a file name")
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CliError(f"{flag} {p}: cannot make its folder ({exc.strerror or exc})") from None
        if not os.access(p.parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
            raise CliError(f"{flag} {p}: not writable")
    return out, mesh


def _parse_size(text: str) -> tuple[int, int]:
    from console.cli import CliError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CliError(f"--size must look like 640x480, got {text!r}") from None
    if not (32 <= w <= 4096 and 32 <= h <= 4096):
        raise CliError(f"--size must be between 32x32 and 4096x4096, got {text}")
    return w, h


def write_synthetic(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from console.vision.synthetic import synthetic_pair

    w, h = _parse_size(args.size)
    baseline_m = 1e-3 * (args.baseline_mm if args.baseline_mm else 10.0)
    out = Path(args.synthetic)
    out.mkdir(parents=True, exist_ok=True)
    pair = synthetic_pair(args.seed, width_px=w, height_px=h, baseline_m=baseline_m)
    cv2.imwrite(str(out / "left.png"), pair.image1)
    cv2.imwrite(str(out / "right.png"), pair.image2)
    (out / "intrinsics.json").write_text(json.dumps(pair.intrinsics.to_json(), indent=2))
    (out / "motion.json").write_text(json.dumps(pair.motion.to_json(), indent=2))
    (out / "pose.json").write_text(json.dumps({"T_fulcrum_cam": pair.view1.T_fulcrum_cam.tolist()}, indent=2))
    np.save(out / "depth_gt.npy", pair.view1.depth_m.astype(np.float32))
    summary = {
        "dir": str(out),
        "size": [w, h],
        "baseline_m": pair.motion.baseline_m,
        "depth_range_m": [float(np.nanmin(pair.view1.depth_m)), float(np.nanmax(pair.view1.depth_m))],
        "files": ["left.png", "right.png", "intrinsics.json", "motion.json", "pose.json", "depth_gt.npy"],
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"wrote a synthetic {w}x{h} pair to {out} (baseline {1e3 * pair.motion.baseline_m:.2f} mm); try:"
        )
        print(
            f"  python -m console reconstruct {out}/left.png {out}/right.png "
            f"--intrinsics {out}/intrinsics.json --motion {out}/motion.json --out {out}/depth.npy "
            f"--mesh {out}/surface.ply"
        )
    return 0


def run_reconstruct(args: argparse.Namespace) -> int:
    import numpy as np

    from console.cli import CliError
    from console.vision import Intrinsics, Motion, ReconstructionError, intrinsics_from_fov_image, load_image
    from console.vision.pipeline import reconstruct

    if not args.left or not args.right:
        raise CliError("give two images, LEFT and RIGHT (or --synthetic DIR to make a pair)")
    if args.out is None:
        raise CliError("--out DEPTH.npy is required")
    if args.fov_deg is None and args.intrinsics is None and args.stereo_calib is None:
        raise CliError("give the camera: --fov-deg DEG (e.g. 68), --intrinsics K.json or --stereo-calib FILE")
    if args.stereo_calib and (args.motion or args.baseline_mm):
        raise CliError("--stereo-calib gives the motion between the cameras: no --motion or --baseline-mm")
    if args.motion and args.baseline_mm:
        raise CliError("--baseline-mm scales an estimated motion; with --motion the baseline is the motion's")
    out, mesh_path = _outputs(args.out, args.mesh)  # refused before any work, not after
    img1, img2 = load_image(args.left), load_image(args.right)
    if img1.shape != img2.shape:
        raise ReconstructionError(
            f"the images differ in size: {img1.shape[1]}x{img1.shape[0]} and {img2.shape[1]}x{img2.shape[0]}"
        )
    intr2 = None
    if args.stereo_calib:
        from console.vision.stereo_calib import StereoCalibration

        rig = StereoCalibration.load(args.stereo_calib)
        intr, intr2 = rig.intrinsics1, rig.intrinsics2
    elif args.intrinsics:
        intr = Intrinsics.from_json(args.intrinsics)
    else:
        if not 1.0 < args.fov_deg < 179.0:
            raise CliError(f"--fov-deg must be between 1 and 179, got {args.fov_deg}")
        intr = intrinsics_from_fov_image(img1, math.radians(args.fov_deg))
    motion = rig.motion if args.stereo_calib else Motion.from_json(args.motion) if args.motion else None
    depth_range = None
    if args.depth_range_mm:
        near, far = args.depth_range_mm
        if not 0 < near < far:
            raise CliError(f"--depth-range-mm needs 0 < NEAR < FAR, got {near} {far}")
        depth_range = (1e-3 * near, 1e-3 * far)
    try:
        rec = reconstruct(
            img1,
            img2,
            intr,
            motion,
            method=args.method,
            depth_range_m=depth_range,
            baseline_m=None if args.baseline_mm is None else 1e-3 * args.baseline_mm,
            measure=args.measure,
            intrinsics2=intr2,
        )
    except ValueError as exc:
        if isinstance(exc, ReconstructionError):
            raise
        raise CliError(str(exc)) from exc
    mesh_info = None
    mesh = None
    if mesh_path is not None:
        T = None
        if args.pose:
            try:
                T = np.array(json.loads(Path(args.pose).read_text())["T_fulcrum_cam"], dtype=float)
            except (OSError, KeyError, ValueError, TypeError) as exc:
                raise CliError(f'cannot read --pose {args.pose} ({{"T_fulcrum_cam": 4x4}}): {exc}') from exc
            if T.shape != (4, 4):
                raise CliError(f"--pose T_fulcrum_cam must be 4x4, got {T.shape}")
        mesh = rec.mesh(T_fulcrum_cam=T)
        mesh_info = {
            "path": str(mesh_path),
            "vertices": len(mesh.vertices),
            "triangles": len(mesh.faces),
            "frame": "fulcrum" if T is not None else "camera1",
        }
    try:
        np.save(out, np.asarray(rec.depth_m, dtype=np.float32))
        if mesh is not None:
            mesh.export(mesh_path)
    except OSError as exc:
        raise CliError(f"cannot write the result: {exc.strerror or exc} ({exc.filename or out})") from None
    summary = {
        "method": rec.method,
        "out": str(out),
        "shape": list(rec.depth_m.shape),
        "density": rec.density,
        "density_before_texture_mask": rec.stats.get("density_before_texture_mask"),
        "valid_pixels": int(rec.valid.sum()),
        "timing_s": rec.stats["timing"],
        "scale_source": rec.scale_source,
        "scale_known": motion is not None or args.baseline_mm is not None,
        "depth_range_m": rec.stats["depth_range_m"],
        "baseline": rec.motion.baseline_m,
        "intrinsics": rec.intrinsics.to_json(),
        "mesh": mesh_info,
    }
    if args.method == "report":
        summary.update({k: rec.stats[k] for k in ("measure", "measured_fraction", "interpolated_fraction")})
    if "motion_estimate" in rec.stats:
        summary["motion_estimate"] = rec.stats["motion_estimate"]
        summary["motion"] = rec.motion.to_json()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        d = rec.depth_m[rec.valid]
        unit = "m" if summary["scale_known"] else "baselines"
        unmasked = rec.stats.get("density_before_texture_mask")
        before = "" if unmasked is None else f" ({100 * unmasked:.1f} % before the texture mask)"
        print(
            f"{rec.method}: {100 * rec.density:.1f} % of the field of view valid{before}, depth "
            f"{np.min(d):.4g}-{np.max(d):.4g} {unit}, {1e3 * rec.stats['timing']['total_s']:.0f} ms -> {out}"
        )
        if not summary["scale_known"]:
            print(f"scale: {rec.scale_source}", file=sys.stderr)
        if mesh_info:
            print(f"mesh: {mesh_info['triangles']} triangles ({mesh_info['frame']} frame) -> {args.mesh}")
    return 0
