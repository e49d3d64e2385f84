"""Batched sweeps: KFF goes unstable on stiff tissue as the delay grows, the wave controller does not."""

import json
import subprocess
import sys

import numpy as np
import pytest

from console.sim.sweep import run_sweep


@pytest.fixture(scope="module")
def sweep():
    return run_sweep(["kff", "wave"], [0, 20, 50], [500, 10000], duration_s=3.0)


def test_kff_is_stable_without_delay_and_unstable_with_it_on_stiff_tissue(sweep):
    kff = sweep.stable[0]
    assert kff[0, 0]  # no delay, soft tissue
    assert not kff[1, 1] and not kff[2, 1]  # 20 and 50 ms on 1e4 N/m
    assert sweep.peak_force_n[0, 2, 1] > 10 * sweep.peak_force_n[0, 0, 1]


def test_wave_controller_stays_stable_over_the_grid(sweep):
    assert sweep.stable[1].all()
    assert np.all(sweep.peak_force_n[1] < 20.0)


def test_batched_sweep_equals_single_configurations(sweep):
    single = run_sweep(["kff"], [20], [10000], duration_s=3.0)
    assert single.peak_force_n[0, 0, 0] == pytest.approx(sweep.peak_force_n[0, 1, 1], rel=1e-12)


def test_bad_grids_are_value_errors():
    for args in (([], [500]), ([-5], [500]), ([0], [0]), ([0], [float("nan")])):
        with pytest.raises(ValueError):
            run_sweep(["kff"], *args)


def test_cli_json_and_plot(tmp_path):
    png = tmp_path / "sweep.png"
    p = subprocess.run(
        [sys.executable, "-m", "console", "sweep", "--controllers", "pd,wave", "--delay-ms", "0,50",
         "--stiffness", "1000", "--duration-s", "1", "--plot", str(png), "--json"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout)["rows"]
    assert len(rows) == 4 and {r["controller"] for r in rows} == {"pd", "wave"}
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("args", [["--controllers", "nope"], ["--delay-ms", "a,b"], ["--stiffness", "-1"]])
def test_cli_bad_input_is_a_clear_error(args):
    p = subprocess.run([sys.executable, "-m", "console", "sweep", *args], capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.startswith("error:")
