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
