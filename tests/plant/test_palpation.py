"""The palpation patch and the tactile array: the pressure integrates to the force, a plain patch presses
symmetrically, the peak over an inclusion follows the closed form (up with the stiffness ratio, down with
depth), the batched law matches a per-point loop, and bad inclusions are refused."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.plant import palpation as pp
from console.plant import tactile as tac

K_N_PER_M = 500.0


def _tilt(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-0.015, 0.015), y=st.floats(-0.015, 0.015), depth=st.floats(0.0005, 0.006),
    tilt=st.floats(-0.2, 0.2), scene=st.sampled_from(["single-inclusion", "two-inclusions", "vessel"]),
)  # fmt: skip
def test_the_pressure_map_integrates_to_the_tool_force(x, y, depth, tilt, scene):
    patch = pp.Patch(pp.scene_inclusions(scene))
    face = pp.Face()
    out = pp.press(patch, face, K_N_PER_M, [x, y, depth], _tilt(tilt))
    assert out.pressure_pa.shape == (8, 8)
    assert out.force_n == pytest.approx(out.pressure_pa.sum() * face.cell_area_m2, rel=1e-12)
    # The face's 2 x 2 midpoint rule against a fine quadrature of the same pressure field: within 1 %.
    fine = pp.press(patch, pp.Face(subsamples=8), K_N_PER_M, [x, y, depth], _tilt(tilt))
    assert out.force_n == pytest.approx(fine.force_n, rel=0.01)


def test_a_flat_press_on_a_plain_patch_is_uniform_symmetric_and_the_consoles_spring():
    face = pp.Face()
    out = pp.press(pp.Patch(), face, K_N_PER_M, [0.0, 0.0, 0.002])
    p = out.pressure_pa
    np.testing.assert_allclose(p, p[::-1, :], rtol=1e-12)
    np.testing.assert_allclose(p, p[:, ::-1], rtol=1e-12)
    np.testing.assert_allclose(p, p.T, rtol=1e-12)
    np.testing.assert_allclose(p, K_N_PER_M * 0.002 / face.area_m2, rtol=1e-12)
    assert out.force_n == pytest.approx(K_N_PER_M * 0.002, rel=1e-12)  # eq. 6.4 for the whole face


def test_an_inclusion_breaks_the_symmetry_and_its_peak_is_over_it():
    patch = pp.Patch((pp.Inclusion((0.002, 0.0, 0.005), (0.003, 0.003, 0.003), 5.0),))
    out = pp.press(patch, pp.Face(), K_N_PER_M, [0.0, 0.0, 0.002])
    p = out.pressure_pa
    assert not np.allclose(p, p[::-1, :])
    i, j = np.unravel_index(np.argmax(p), p.shape)
    x_cell = (i + 0.5) * 0.01 / 8 - 0.005
    assert abs(x_cell - 0.002) < 0.01 / 8 and j in (3, 4)


def _peak(radius_m: float, depth_m: float, ratio: float) -> tuple[float, float]:
    """The pressure right over a sphere's centre: a 9 x 9 face's middle cell, sampled at its centre."""
    patch = pp.Patch((pp.Inclusion((0.0, 0.0, depth_m), (radius_m,) * 3, ratio),))
    face = pp.Face(rows=9, cols=9, subsamples=1)
    return float(pp.press(patch, face, K_N_PER_M, [0.0, 0.0, 0.002]).pressure_pa[4, 4]), face.area_m2


@pytest.mark.parametrize("ratio", [1.5, 2.0, 4.0, 10.0])
@pytest.mark.parametrize("depth_mm", [5.0, 8.0, 11.0, 14.0])
def test_the_peak_over_a_sphere_is_the_closed_form(ratio, depth_mm):
    peak, area = _peak(0.004, depth_mm * 1e-3, ratio)
    k_area = K_N_PER_M / area
    expected = k_area * 0.002 * pp.sphere_peak_ratio(0.004, depth_mm * 1e-3, ratio)
    assert peak == pytest.approx(expected, rel=1e-12)
    # The closed form itself: H / (H - g 2a (1 - 1/r)), g = (1 + t/a) exp(-t/a), t the cover.
    t, a, H = depth_mm * 1e-3 - 0.004, 0.004, pp.LAYER_THICKNESS_M
    g = (1 + t / a) * math.exp(-t / a)
    assert pp.sphere_peak_ratio(0.004, depth_mm * 1e-3, ratio) == pytest.approx(
        H / (H - g * 2 * a * (1 - 1 / ratio)), rel=1e-12
    )


def test_the_peak_rises_with_the_stiffness_ratio_and_falls_with_depth():
    by_ratio = [_peak(0.004, 0.005, r)[0] for r in (1.0, 1.5, 2.0, 4.0, 10.0)]
    assert all(b > a for a, b in itertools.pairwise(by_ratio))
    plain = pp.press(pp.Patch(), pp.Face(rows=9, cols=9, subsamples=1), K_N_PER_M, [0, 0, 0.002])
    assert by_ratio[0] == pytest.approx(float(plain.pressure_pa[4, 4]), rel=1e-12)  # ratio 1: no inclusion
    by_depth = [_peak(0.004, d * 1e-3, 4.0)[0] for d in (5.0, 7.0, 9.0, 12.0, 15.0)]
    assert all(b < a for a, b in itertools.pairwise(by_depth))


def _ratio_one_point(patch: pp.Patch, x: float, y: float) -> float:
    """The module's law for one point, written out in floats."""
    lost = 0.0
    h = patch.half_size_m
    x, y = min(max(x, -h), h), min(max(y, -h), h)
    for inc in patch.inclusions:
        (cx, cy, d), (rx, ry, rz), r = inc.center_m, inc.radii_m, inc.stiffness_ratio
        s = 1.0 - ((x - cx) / rx) ** 2 - ((y - cy) / ry) ** 2
        chord = 2.0 * rz * math.sqrt(s) if s > 0 else 0.0
        g = float(pp.attenuation(d - rz, min(rx, ry)))
        lost += g * chord * (1.0 - 1.0 / r) / patch.thickness_m
    return 1.0 / max(1.0 - lost, pp.MIN_SOFT_FRACTION)


@pytest.mark.parametrize("scene", ["two-inclusions", "vessel", "random"])
def test_the_batched_law_matches_a_per_point_loop(scene):
    patch = pp.Patch(pp.scene_inclusions(scene, seed=3))
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.025, 0.025, (2, 300))
    batched = patch.stiffness_ratio(x.reshape(20, 15), y.reshape(20, 15)).ravel()
    np.testing.assert_allclose(batched, [_ratio_one_point(patch, a, b) for a, b in zip(x, y, strict=True)])


@pytest.mark.parametrize("seed", range(20))
def test_random_scenes_stay_in_the_stated_ranges(seed):
    (inc,) = pp.scene_inclusions("random", seed)
    pp.check_inclusion(inc)
    assert 3e-3 <= 2 * inc.radii_m[0] <= 15e-3 and 3e-3 <= inc.center_m[2] <= 15e-3
    assert 1.5 <= inc.stiffness_ratio <= 10.0
    assert pp.scene_inclusions("random", seed) == pp.scene_inclusions("random", seed)


BAD = {
    "outside the patch": (((0.03, 0.0, 0.005), (0.003,) * 3, 2.0), "center_m"),
    "negative radius": (((0.0, 0.0, 0.005), (-0.003, 0.003, 0.003), 2.0), "radii_m"),
    "ratio below one": (((0.0, 0.0, 0.005), (0.003,) * 3, 0.5), "stiffness_ratio"),
    "nan centre": (((0.0, math.nan, 0.005), (0.003,) * 3, 2.0), "center_m"),
    "nan ratio": (((0.0, 0.0, 0.005), (0.003,) * 3, math.nan), "stiffness_ratio"),
    "breaks the surface": (((0.0, 0.0, 0.002), (0.003,) * 3, 2.0), "center_m"),
    "below the layer": (((0.0, 0.0, 0.028), (0.003,) * 3, 2.0), "center_m"),
}


@pytest.mark.parametrize("name", BAD)
def test_bad_inclusions_are_refused_naming_the_field(name):
    (c, r, k), field = BAD[name]
    with pytest.raises(pp.PatchError) as err:
        pp.Patch((pp.Inclusion(c, r, k),))
    assert err.value.field == field


def test_nan_pose_gives_a_nan_force_not_a_silent_zero():
    out = pp.press(pp.Patch(), pp.Face(), K_N_PER_M, [0.0, math.nan, math.nan])
    assert math.isnan(out.force_n)


# The tactile array --------------------------------------------------------------------------------------


def test_taxels_add_noise_clip_at_zero_and_saturate():
    array = tac.TactileArray(noise_kpa=0.5, saturation_kpa=10.0)
    rng = np.random.default_rng(1)
    pressure = np.zeros((8, 8))
    pressure[0, 0] = 50e3  # 50 kPa: beyond saturation
    pressure[1:, :] = 5e3
    frames = np.stack([array.read(pressure.copy(), rng) for _ in range(400)])
    assert frames.min() >= 0.0 and frames.max() <= 10.0
    assert np.all(frames[:, 0, 0] == 10.0)
    assert frames[:, 1:, :].mean() == pytest.approx(5.0, abs=0.01)
    assert frames[:, 1:, :].std() == pytest.approx(0.5, rel=0.05)
    assert array.every_ticks(1e-3) == 1 and tac.TactileArray(rate_hz=100.0).every_ticks(1e-3) == 10


def test_the_stiffness_estimate_recovers_the_models_ratio_from_a_clean_frame():
    patch = pp.Patch(pp.scene_inclusions("single-inclusion"))
    face = pp.Face(subsamples=1)
    out = pp.press(patch, face, K_N_PER_M, [0.004, -0.003, 0.002])
    clean = tac.TactileArray(face=face, noise_kpa=0.0, saturation_kpa=1e3)
    frame = clean.read(out.pressure_pa, np.random.default_rng(0))
    ratio = tac.stiffness_estimate(frame, out.indentation_m, K_N_PER_M / face.area_m2)
    centres = face.sample_points_m().reshape(-1, 2) + np.array([0.004, -0.003])
    np.testing.assert_allclose(ratio.ravel(), patch.stiffness_ratio(centres[:, 0], centres[:, 1]), rtol=1e-9)
    shallow = tac.stiffness_estimate(frame, np.full((8, 8), 1e-4), 1.0)
    assert np.all(np.isnan(shallow))  # too shallow a press says nothing


def test_the_map_averages_per_cell_and_leaves_unpressed_cells_empty():
    m = tac.StiffnessMap(0.02, 0.001)
    m.add(np.array([0.0, 0.0002, 0.01, 0.5]), np.array([0.0, 0.0, 0.0, 0.0]), np.array([1.0, 3.0, 2.0, 9.0]))
    mean = m.mean()
    assert mean.shape == (41, 41) and mean[20, 20] == 2.0 and mean[30, 20] == 2.0
    assert np.isnan(mean).sum() == 41 * 41 - 2
