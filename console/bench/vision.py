"""Benchmark rows for vision: the report's pipeline (about 2 hours in the report) and the dense pipeline of
the robot-held scope, on synthetic laparoscope pairs rendered once per process (rendering is not timed)."""

from __future__ import annotations

import functools

from console.bench import best_of, row


@functools.cache
def _pair(width_px: int, height_px: int):
    from console.vision.synthetic import synthetic_pair

    return synthetic_pair(0, width_px=width_px, height_px=height_px)


def _reconstruct(width_px: int, height_px: int, **kwargs) -> None:
    from console.vision import reconstruct

    p = _pair(width_px, height_px)
    reconstruct(p.image1, p.image2, p.intrinsics, **kwargs)


@row("vision.report_pipeline_162x214", unit="s", op="<=", target=2.0, group="vision")
def report_pipeline_162x214() -> float:
    """The report's whole pipeline at its image size (214x162): features, eight-point + LH motion,
    +-4 px band correlation stereo both ways, triangulation, interpolation. The report: ~2 h."""
    return best_of(lambda: _reconstruct(214, 162, method="report"), repeat=3, number=1)


@row("vision.dense_640x480", unit="ms", op="<=", target=100.0, group="vision")
def dense_640x480() -> float:
    """Rectify, semi-global matching with left-right check, depth, given the kinematic motion."""
    p = _pair(640, 480)
    return 1e3 * best_of(lambda: _reconstruct(640, 480, motion=p.motion, method="sgbm"), repeat=10, number=1)


@row("vision.dense_1280x1024", unit="ms", op="<=", target=500.0, group="vision")
def dense_1280x1024() -> float:
    p = _pair(1280, 1024)
    return 1e3 * best_of(lambda: _reconstruct(1280, 1024, motion=p.motion, method="sgbm"), repeat=6, number=1)


@functools.cache
def _live_snapshot() -> dict:
    """A snapshot of the console's world at rest: the default tissue, the camera arm at home."""
    from console.sim.world import World

    return World().snapshot()


@row("vision.scope_frame_320x256", unit="ms", op="<=", target=50.0, group="vision")
def scope_frame_320x256() -> float:
    """``GET /api/camera/frame.png``'s work without HTTP: pick the delayed snapshot, ray-cast the tissue from
    the scope's pose (one ray a pixel), draw the instrument's shaft, encode the PNG. The tissue's scene is
    built once before (the API keeps it per tissue); each call is a new snapshot, so nothing is cached."""
    from console.api.scope_frames import ScopeFrames
    from console.sim.snapshot_history import SnapshotHistory

    frames, history, snap = ScopeFrames(lambda tissue: tissue), SnapshotHistory(), _live_snapshot()
    clock = iter(range(1, 10**6))

    def one() -> None:
        live = {**snap, "time_s": 0.01 * next(clock)}
        history.push(live)
        frames.frame(history, live, (320, 256))

    one()  # builds the tissue's scene
    return 1e3 * best_of(one, repeat=10, number=3)


@row("vision.scope_reconstruction_end_to_end", unit="s", op="<=", target=2.0, group="vision")
def scope_reconstruction_end_to_end() -> float:
    """``POST /api/camera/reconstruct`` with its defaults (320x256, a 5-degree pan) from the request's checks
    to the job's ``done``, over the real loop process: the arm steps to the second view at its bounded speed
    (about 0.17 s) and back, a spawned worker builds the tissue's scene, renders the two views, runs the
    dense stereo with the known motion and meshes the surface; best of three jobs."""
    import time

    from console.api import schemas
    from console.api.reconstructions import ReconstructionManager
    from console.api.scope_reconstruction import take_with_arm
    from console.sim.client import LoopClient

    manager = ReconstructionManager(spare=True)  # as the console runs it
    loop = LoopClient().start()

    def one() -> None:
        spec, params = take_with_arm(
            schemas.ScopeReconstructionCreate(), loop.call, loop.snapshot, manager.current_tissue
        )
        job_id = manager.submit("scope", spec, params)["id"]
        deadline = time.monotonic() + 120.0
        while (job := manager.get(job_id)) is not None and job["status"] not in ("done", "failed"):
            if time.monotonic() > deadline:
                raise TimeoutError(f"reconstruction {job_id} did not finish in 120 s")
            time.sleep(0.01)
        if job is None or job["status"] != "done":
            raise RuntimeError(f"the reconstruction failed: {job and job['error']}")

    try:
        return best_of(one, repeat=3, number=1)
    finally:
        manager.close()
        loop.stop()


#: The TRE of the timed registrations' last run, for the row after the timing's (the same run, not another).
_REGISTRATION_TRE_MM: dict[str, float] = {}


@row("vision.registration_20k_vs_10k", unit="s", op="<=", target=2.0, group="vision")
def registration_20k_vs_10k() -> float:
    """``register`` from scratch (FPFH + RANSAC, then Tukey point-to-plane ICP, then the fit measured on
    the model's triangles) of a 20 k-point reconstruction (60 % of the organ, 0.5 mm noise, holes, 1 % stray
    points) onto the 10 242-vertex synthetic liver 20 mm / 15 degrees away; best of three. The scene is
    generated once, not timed; the TRE of the same runs is the next row."""
    from console.vision.preop import synthetic_scene
    from console.vision.registration import register

    model, points, truth = synthetic_scene(0)
    register(model, points[:1000], truth=truth)  # Open3D's import and first-call setup, not timed

    def one() -> None:
        r = register(model, points, truth=truth)
        if not r.succeeded or r.tre_mm is None:
            raise RuntimeError(f"the benchmark's registration failed: {r.reason}")
        _REGISTRATION_TRE_MM["worst"] = max(_REGISTRATION_TRE_MM.get("worst", 0.0), r.tre_mm)

    _REGISTRATION_TRE_MM.clear()
    return best_of(one, repeat=3, number=1)


@row("vision.registration_20k_vs_10k_tre", unit="mm", op="<=", target=1.0, group="vision")
def registration_20k_vs_10k_tre() -> float:
    """The largest target registration error (tumour and vessel centroids) over the timed runs above."""
    if "worst" not in _REGISTRATION_TRE_MM:
        registration_20k_vs_10k()
    return _REGISTRATION_TRE_MM["worst"]
