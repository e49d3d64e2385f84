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


def test_the_stability_flag_agrees_with_a_60_s_run_across_the_margin():
    """The flag of a 4 s sweep, measured as growth, against what a 60 s run shows: a motion that is still
    there at the end, as large as half a minute before, is not stable (growing, or a sustained limit cycle);
    one that died out is. KFF and KFF+RSC over delays that cross their margins, on two stiffnesses."""
    from console.sim.onedof import OneDofPlant, simulate

    delays, ks = [0, 2, 4, 6, 8, 10, 12, 16], [500.0, 2000.0]
    sweep = run_sweep(["kff", "kff_rsc"], delays, ks, duration_s=4.0)
    n = 60_000
    x_d = np.minimum(0.05 * np.arange(n) * 1e-3, 0.07)  # the sweep's push: 5 cm/s to 2 cm past the wall
    D, K = np.meshgrid(delays, ks, indexing="ij")
    plant = OneDofPlant(k_env_n_per_m=K[..., None], x_wall_m=0.05)
    for ci, name in enumerate(sweep.controllers):
        r = simulate(name, None, plant, n_steps=n, x_d=x_d[:, None, None, None], delay_fwd=D, delay_bwd=D)
        speed = np.abs(r.v_s[..., 0])
        early, late = speed[30_000:35_000].max(axis=0), speed[55_000:60_000].max(axis=0)
        truth = (late < 1e-7) | (late < 0.5 * early)
        assert np.array_equal(sweep.stable[ci], truth), (name, sweep.stable[ci], truth)
        assert truth.any() and not truth.all()  # the grid crosses the margin
    # The case: KFF on 500 N/m at 8 ms one way grows (about 4x in 8 s), and the flag says so.
    assert not sweep.stable[0, 4, 0] and 0.1 < sweep.growth_rate_per_s[0, 4, 0] < 0.3


def test_wave_variables_at_long_delays_are_stable_though_not_yet_settled_in_8_s():
    """At 0.5-1 s of delay the wave controller's motion is still decaying at the end of an 8 s run; the old
    settling test called that unstable, the growth says it dies out."""
    r = run_sweep(["wave"], [500, 1000], [500, 10000], duration_s=8.0)
    assert r.stable.all()
    assert np.all(r.growth_rate_per_s < -0.1)
    assert all(row["growth_rate_per_s"] is not None for row in r.rows())


def test_rows_say_where_the_master_cannot_render_the_felt_stiffness_passively():
    """Colgate with latency, the 1-DOF master's 2 N s/m at 1 kHz and the loop's 2 samples: 800 N/m felt at
    most without delay (the exact stability limit of that sampled wall is 801 N/m), 4000 / 45 = 89 N/m with
    10 ms each way. KFF feels 400 N/m on 500 N/m tissue (its PD in series), 1667 N/m on 1e4 N/m."""
    r = run_sweep(["kff", "four_channel_practical"], [0, 10], [500, 10000], duration_s=0.5)
    assert r.passive_rendering.tolist() == [[[True, False], [False, False]], [[True, False], [False, False]]]
    rows = {(row["controller"], row["delay_ms"], row["stiffness_n_per_m"]): row["passive_rendering"]
            for row in r.rows()}  # fmt: skip
    assert rows[("kff", 0.0, 500.0)] is True and rows[("kff", 0.0, 10000.0)] is False
