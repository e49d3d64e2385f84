"""Scripted raster palpation: on ``single-inclusion`` the stiffest spot the taxels found is the inclusion
(within 2 mm, with a 100 ms delay each way), on a uniform patch nothing is found; bad arguments are clear
errors."""

from __future__ import annotations

import numpy as np
import pytest

from console.sim.palpate import localize, raster_points, run_palpation
from tests.sim.test_experiment import cli

#: A 3 x 3 raster 7 mm apart (the 10 mm face covers +-12 mm): the default 5 x 5 takes 25 presses.
SMALL = {"grid_points": 3, "grid_spacing_m": 0.007}


@pytest.fixture(scope="module")
def single():
    return run_palpation("single-inclusion", delay_ms=100.0, **SMALL)


def test_raster_palpation_localizes_the_inclusion_within_2_mm(single):
    r = single
    assert r["inclusion_found"] and r["localization_error_mm"] < 2.0, r
    assert r["presses"] == r["raster_points"] == 9, r
    assert 0.3 < r["peak_force_n"] < 5.0 and r["completion_time_s"] > 9 * 0.9
    assert r["final_mode"] == "following"


def test_a_uniform_patch_shows_no_inclusion():
    r = run_palpation("uniform", delay_ms=0.0, **SMALL)
    assert not r["inclusion_found"] and r["localization_error_mm"] is None, r
    assert r["presses"] == 9 and r["max_stiffness_ratio"] < 1.05


def test_the_raster_covers_its_grid_without_long_moves():
    pts = np.array(raster_points(3, 0.01))
    assert len(pts) == 9 and np.allclose(pts.mean(axis=0), 0.0)
    assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() == pytest.approx(0.01)


def test_localize_is_the_weighted_centre_of_the_stiff_cells():
    x = np.linspace(-0.02, 0.02, 41)
    ratio = np.full((41, 41), np.nan)
    ratio[10:30, 10:30] = 1.0
    ratio[24, 15], ratio[25, 15] = 1.3, 1.1  # the second is under half the top's excess
    assert localize(ratio, x) == pytest.approx([x[24], x[15]])
    assert localize(np.ones((41, 41)), x) is None and localize(np.full((41, 41), np.nan), x) is None


@pytest.mark.parametrize(
    "args, message",
    [
        (("--task", "palpate", "--scene", "tumour"), "unknown scene"),
        (("--task", "palpate", "--gain", "kp_n_per_m=1"), "--gain is not taken"),
    ],
)
def test_cli_bad_palpation_input_is_a_clear_error(args, message):
    p = cli(*args)
    assert p.returncode == 2
    assert message in p.stderr and "Traceback" not in p.stderr
