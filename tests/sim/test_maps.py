"""Stability maps (console.sim.maps): grids, chunks on Dask, the two-port boundary beside the simulation."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from console.sim import maps
from console.sim.maps import MapError, MapGrid, parse_axis, run_map

ROOT = Path(__file__).resolve().parents[2]


def _same(a, b) -> None:
    """Every variable of two datasets equal to the bit (NaN where NaN), the coordinates too."""
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    for name in a.coords:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_axes_are_ranges_log_ranges_or_lists():
    assert parse_axis("0:20:5", "d") == (0.0, 5.0, 10.0, 15.0, 20.0)
    assert parse_axis("0:1:0.1", "d")[-1] == pytest.approx(1.0)  # the stop is in, within rounding
    assert parse_axis("100:10000:log3", "k") == pytest.approx((100.0, 1000.0, 10000.0))
    assert parse_axis("1,2.5,4", "x") == (1.0, 2.5, 4.0)
    bad_ones = [("10:0:5", "reversed"), ("0:10:0", "positive"), ("", "no values"), ("a:b:c", "range"),
                ("0:10:log0", "at least one"), ("1:inf:1", "finite"), ("0:1:1e-300", "more than"),
                ("1:2:log100000000000", "more than"), ("nan,1", "finite"),
                ("0:10:inf", "finite")]  # fmt: skip
    for bad, match in bad_ones:
        with pytest.raises(MapError, match=match):
            parse_axis(bad, "d")


def test_a_grid_refuses_what_it_cannot_run():
    ok = {"controllers": ("kff",), "delay_ms": (0.0, 10.0), "stiffness_n_per_m": (500.0,)}
    cases = [
        ({"controllers": ("nope",)}, "unknown 'nope'"),
        ({"controllers": ()}, "at least one"),
        ({"delay_ms": (10.0, 0.0)}, "ascending"),
        ({"delay_ms": (0.0, 5000.0)}, "within"),
        ({"stiffness_n_per_m": (float("nan"),)}, "finite"),
        ({"gains": (("bogus", (1.0,)),)}, "no controller of the map has a gain 'bogus'"),
        ({"gains": (("kf", (20.0,)),)}, "outside the allowed range"),
        ({"delay_ms": (0.0, 2.5)}, "not a whole number of 1 ms samples"),
        ({"gains": (("kp_n_per_m", tuple(range(1, 100))), ("kd_n_s_per_m", tuple(range(1, 100))))},
         "more than a task holds"),
        ({"delay_ms": tuple(float(d) for d in range(2000)), "stiffness_n_per_m": tuple(range(1, 300))},
         "more than 500,000"),
    ]  # fmt: skip
    for change, match in cases:
        with pytest.raises(MapError, match=match):
            MapGrid(**{**ok, **change})
    big = {**ok, "delay_ms": tuple(float(d) for d in range(2000)), "stiffness_n_per_m": tuple(range(1, 300))}
    assert MapGrid(**big, force=True).n_cells == 2000 * 299


def test_a_gain_axis_varies_only_the_controllers_that_have_the_gain():
    grid = MapGrid(("kff", "pd"), (0.0, 8.0), (500.0, 3000.0), gains=(("kf", (0.5, 1.0)),), duration_s=3.0)
    ds = run_map(grid)
    assert ds["peak_force_n"].dims == ("controller", "delay_ms", "stiffness_n_per_m", "kf")
    pd_ = ds["peak_force_n"].sel(controller="pd").values
    np.testing.assert_array_equal(pd_[..., 0], pd_[..., 1])  # pd has no kf: one run, repeated
    kff = ds["peak_force_n"].sel(controller="kff").values
    assert not np.array_equal(kff[..., 0], kff[..., 1])
    assert bool(ds["computed"].all())


@pytest.mark.slow
def test_the_dask_run_gives_the_in_process_numbers_to_the_bit():
    """A LocalCluster of two worker processes against the same grid run here, chunk for chunk."""
    from console.sim.maps import local_cluster

    grid = MapGrid(("kff", "wave"), (0.0, 10.0, 20.0), tuple(np.geomspace(200.0, 5000.0, 5)),
                   gains=(("kp_n_per_m", (1000.0, 2000.0)),), duration_s=3.0, chunk_cells=12)  # fmt: skip
    assert len(maps.chunks(grid)) == 6  # two stiffnesses per chunk: three chunks per controller
    here = run_map(grid)
    with local_cluster(2) as client:
        there = run_map(grid, client)
        cluster = client.cluster
    _same(here, there)
    assert cluster.status.name == "closed"  # its worker processes with it


def _boundary(flags: np.ndarray) -> int:
    """Index of the last stable delay before the first unstable one (len - 1 if all stable)."""
    bad = np.nonzero(flags != 1)[0]
    return int(bad[0]) - 1 if bad.size else len(flags) - 1


def test_simulated_margins_agree_with_the_sampled_two_port_boundary_within_one_step():
    """KFF and P+d force feedback on soft and stiff tissue at 1 kHz, on a 1 ms grid of one-way delays and
    runs long enough (12 s) for a slow growth to show. The z-domain analysis of the sampled loop gives the
    simulation's last stable delay within one sample (exactly, but where the loop decays too slowly for a
    12 s run to call it settled), where the continuous margin is up to three samples late; on a grid of
    5 ms steps (the map's example grid) both are within one step."""
    delays = tuple(float(d) for d in range(0, 50))
    grid = MapGrid(("kff", "peff"), delays, (500.0, 2000.0), duration_s=12.0)
    ds = run_map(grid)
    exact = 0
    for name in ("kff", "peff"):
        for k in (500.0, 2000.0):
            cell = {"controller": name, "stiffness_n_per_m": k}
            sim = _boundary(ds["stable"].sel(cell).values)
            sampled = _boundary(ds["analytic_stable_1khz"].sel(cell).values)
            continuous = _boundary(ds["analytic_stable"].sel(cell).values)
            assert sim < len(delays) - 1  # the grid reaches past the boundary
            assert abs(sampled - sim) <= 1, (name, k, sim, sampled)
            assert abs(sampled - sim) <= abs(continuous - sim), (name, k, sim, sampled, continuous)
            assert abs(sim // 5 - sampled // 5) <= 1  # on a grid of 5 ms steps
            exact += sampled == sim
    assert exact >= 3
    listed = maps.disagreements(ds)
    flips = int(((ds["stable"] != ds["analytic_stable_1khz"]) & (ds["analytic_stable_1khz"] >= 0)).sum())
    assert len(listed) == flips <= 1


def test_the_wave_controller_is_stable_in_every_cell():
    grid = MapGrid(
        ("wave",), tuple(float(d) for d in range(0, 201, 20)), (100.0, 1000.0, 1e4), duration_s=4.0
    )
    ds = run_map(grid)
    assert bool((ds["stable"] == 1).all())
    assert bool((ds["analytic_stable"] == 1).all()) and np.isinf(ds["margin_ms"]).all()
    assert bool((ds["analytic_stable_1khz"] == 1).all())
    assert maps.disagreements(ds) == []


def _map_cli(out: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TQDM_DISABLE": "1"}
    cmd = [sys.executable, "-m", "console", "map", "--controllers", "kff,peff", "--delay-ms", "0:40:4",
           "--stiffness", "200:5000:log6", "--duration-s", "2", "--out", str(out), *args]  # fmt: skip
    return subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


@pytest.mark.slow
def test_a_killed_run_started_again_computes_only_the_missing_chunks(tmp_path, monkeypatch):
    """The CLI on a local cluster is killed (its whole process group, workers included) once some chunks
    are in the store; a second run computes only the chunks it lacks and the result equals an
    uninterrupted run's."""
    import zarr

    store = tmp_path / "map.zarr"
    proc = _map_cli(store, "--workers", "2", "--chunk-cells", "11")  # one stiffness a chunk: 12 chunks
    deadline = time.monotonic() + 120
    written = 0
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            written = int(np.asarray(zarr.open_array(str(store / "computed"), mode="r")[...]).sum())
        except Exception:
            written = 0
        if written:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(10)
    axes = (parse_axis("0:40:4", "d"), parse_axis("200:5000:log6", "k"))
    grid = MapGrid(("kff", "peff"), *axes, duration_s=2.0, chunk_cells=11)
    group = zarr.open_group(str(store), mode="r")
    missing = maps.missing_chunks(grid, group)
    assert 0 < len(missing) < len(maps.chunks(grid)), "killed before the first chunk or after the last"
    ran = []
    real = maps.compute_chunk
    monkeypatch.setattr(maps, "compute_chunk", lambda *a: ran.append(a[1:]) or real(*a))
    finished = run_map(grid, store=store)
    assert sorted(ran) == sorted(c.args for c in missing)
    monkeypatch.setattr(maps, "compute_chunk", real)
    _same(finished.drop_attrs(), run_map(grid).drop_attrs())
    assert "finished" in finished.attrs


def test_a_store_of_another_grid_is_refused(tmp_path):
    store = tmp_path / "m.zarr"
    run_map(MapGrid(("kff",), (0.0,), (500.0,), duration_s=1.0), store=store)
    with pytest.raises(MapError, match="holds another map"):
        run_map(MapGrid(("kff",), (0.0, 5.0), (500.0,), duration_s=1.0), store=store)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "x").write_text("")
    with pytest.raises(MapError, match="not a map store"):
        run_map(MapGrid(("kff",), (0.0,), (500.0,), duration_s=1.0), store=tmp_path / "junk")


def test_an_unreachable_scheduler_is_a_clear_error_within_seconds():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens here once closed
    t0 = time.monotonic()
    with pytest.raises(MapError, match=f"no Dask scheduler answers at tcp://127.0.0.1:{port}"):
        maps.remote_client(f"tcp://127.0.0.1:{port}", timeout_s=2.0)
    assert time.monotonic() - t0 < 15.0  # not a hang


def test_the_pictures_are_written(tmp_path):
    from console.sim.map_plots import plot_all

    ds = run_map(MapGrid(("kff", "wave"), (0.0, 5.0, 10.0), (300.0, 1000.0, 3000.0), duration_s=2.0))
    paths = plot_all(ds, tmp_path / "plots")
    from console.api.maps import PLOTS

    assert {p.name for p in paths} == {f"{n}.png" for n in PLOTS}
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000


@pytest.mark.parametrize(("k", "d"), [(300.0, 0), (300.0, 10)])
def test_the_benchmarks_dlsim_peer_is_the_simulators_loop(k, d):
    """The state space the benchmark hands scipy.signal.dlsim is the 1-DOF simulator's KFF loop: on tissue
    it never leaves (where both are linear) the contact forces agree to rounding."""
    from scipy import signal

    from console.bench.maps import kff_system
    from console.sim.onedof import OneDofPlant, simulate

    n = 3000
    r = simulate("kff", plant=OneDofPlant(k_env_n_per_m=k, x_wall_m=0.0), n_steps=n, x_d=np.full(n, 0.02),
                 delay_fwd=d, delay_bwd=d, x0_m=0.02, x0_s=0.01)  # fmt: skip
    assert np.all(r.x_s > 0)  # in contact throughout
    *system, x0 = kff_system(k, d, 0.02, 0.01)
    _, y, _ = signal.dlsim((*system, 1e-3), np.full((n, 1), 0.02), x0=x0)
    np.testing.assert_allclose(y[:, 0], r.f_e.reshape(n), rtol=0, atol=1e-9)


def test_a_grid_too_wide_for_one_stiffness_per_task_is_cut_along_the_delays_too():
    """With more delays x gains per stiffness than a task holds, chunks are blocks of delays of one
    stiffness: the numbers are those of chunks holding everything."""
    axes = ((0.0, 5.0, 10.0, 15.0), (500.0, 2000.0))
    fine = MapGrid(("kff",), *axes, gains=(("kf", (0.5, 1.0)),), duration_s=2.0, chunk_cells=4)
    coarse = MapGrid(("kff",), *axes, gains=(("kf", (0.5, 1.0)),), duration_s=2.0)
    assert [(c.k_lo, c.k_hi, c.d_lo, c.d_hi) for c in maps.chunks(fine)] == [
        (0, 1, 0, 2), (0, 1, 2, 4), (1, 2, 0, 2), (1, 2, 2, 4)
    ]  # fmt: skip
    assert len(maps.chunks(coarse)) == 1
    _same(run_map(fine).drop_attrs(), run_map(coarse).drop_attrs())


def test_a_stopped_run_keeps_what_it_finished(tmp_path):
    grid = MapGrid(("kff",), (0.0, 5.0), (300.0, 1000.0, 3000.0), duration_s=1.0, chunk_cells=2)
    calls = []
    partial = run_map(grid, store=tmp_path / "m.zarr", stop=lambda: len(calls) > 1,
                      progress=lambda done, total: calls.append(done))  # fmt: skip
    assert 0 < int(partial["computed"].sum()) < grid.n_cells and "finished" not in partial.attrs
    assert int(partial["computed"].sum()) == calls[-1]


def test_a_store_that_is_a_file_or_half_made_is_refused(tmp_path):
    grid = MapGrid(("kff",), (0.0,), (500.0,), duration_s=1.0)
    (tmp_path / "file.zarr").write_text("")
    with pytest.raises(MapError, match="is a file"):
        run_map(grid, store=tmp_path / "file.zarr")
    half = tmp_path / "half.zarr"
    half.mkdir()
    (half / ".zgroup").write_text('{"zarr_format": 2}')
    (half / ".zattrs").write_text(json.dumps({"grid_key": grid.key()}))
    with pytest.raises(MapError, match="holds another map"):
        run_map(grid, store=half)
