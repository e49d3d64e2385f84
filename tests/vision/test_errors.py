"""Bad input gets a clear ReconstructionError (a ValueError), never a crash or a silent garbage surface."""

import numpy as np
import pytest

from console.vision import Motion, ReconstructionError, load_image, reconstruct
from console.vision.dense import check_motion


def test_the_error_is_a_value_error():
    assert issubclass(ReconstructionError, ValueError)


def test_unreadable_files(tmp_path):
    with pytest.raises(ReconstructionError, match="no such file"):
        load_image(tmp_path / "missing.png")
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    with pytest.raises(ReconstructionError, match="decode"):
        load_image(junk)


def test_images_of_different_sizes(pair_small):
    with pytest.raises(ReconstructionError, match="differ in size"):
        reconstruct(pair_small.image1, pair_small.image2[:-1], pair_small.intrinsics, pair_small.motion)


def test_images_not_matching_the_intrinsics(pair_small, pair640):
    with pytest.raises(ReconstructionError, match="intrinsics"):
        reconstruct(pair_small.image1, pair_small.image2, pair640.intrinsics, pair640.motion)


@pytest.mark.parametrize("method", ["sgbm", "report"])
@pytest.mark.parametrize("known_motion", [True, False])
def test_no_texture(pair_small, method, known_motion):
    flat = np.full_like(pair_small.image1, 120)
    flat = (flat + np.random.default_rng(0).normal(0, 1.0, flat.shape)).clip(0, 255).astype(np.uint8)
    motion = pair_small.motion if known_motion else None
    with pytest.raises(ReconstructionError, match="no texture"):
        reconstruct(flat, flat.copy(), pair_small.intrinsics, motion, method=method)


def test_pure_rotation_given(pair_small):
    still = Motion(pair_small.motion.R_cam2_cam1, np.zeros(3))
    with pytest.raises(ReconstructionError, match="no baseline"):
        reconstruct(pair_small.image1, pair_small.image2, pair_small.intrinsics, still)


def test_pure_rotation_estimated(pair_small, small_rolled_view):
    with pytest.raises(ReconstructionError, match="parallax"):
        reconstruct(pair_small.image1, small_rolled_view.image, pair_small.intrinsics, None, method="sgbm")


@pytest.mark.parametrize("t", [[0, 0, 0.01], [0.002, 0, -0.01]])
def test_motion_along_the_optical_axis(pair_small, t):
    with pytest.raises(ReconstructionError, match="optical axis"):
        check_motion(Motion(np.eye(3), np.array(t, float)))
    with pytest.raises(ReconstructionError, match="optical axis"):
        reconstruct(pair_small.image1, pair_small.image2, pair_small.intrinsics, Motion(np.eye(3), t))


def test_wrong_depth_range_finds_nothing_and_says_so(pair_small):
    with pytest.raises(ReconstructionError, match="outside the depth range"):
        reconstruct(
            pair_small.image1,
            pair_small.image2,
            pair_small.intrinsics,
            pair_small.motion,
            depth_range_m=(1.0, 2.0),
        )


def test_bad_motion_json(tmp_path):
    p = tmp_path / "m.json"
    p.write_text('{"R": [[1, 0, 0], [0, 1, 0], [0, 0, 2]], "t_m": [0.01, 0, 0]}')
    with pytest.raises(ReconstructionError, match="motion"):
        Motion.from_json(p)


@pytest.mark.parametrize("method", ["sgbm", "report"])
def test_progress_reports_fractions_up_to_one(pair_small, method):
    seen = []
    reconstruct(
        pair_small.image1,
        pair_small.image2,
        pair_small.intrinsics,
        pair_small.motion,
        method=method,
        progress=lambda f, msg: seen.append((f, msg)),
    )
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and all(0 <= f <= 1 for f in fractions)
    assert all(isinstance(m, str) and m for _, m in seen)
