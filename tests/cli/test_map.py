"""``python -m console map``: a map in this process, its summary and pictures; bad grids exit 2 at once."""

from __future__ import annotations

import json

import pytest
import xarray as xr

from console.cli import main


def test_a_small_map_in_process_writes_its_store_summary_and_pictures(tmp_path, capsys):
    out, plots = tmp_path / "m.zarr", tmp_path / "plots"
    code = main(["map", "--controllers", "kff,wave", "--delay-ms", "0:10:5", "--stiffness", "500,2000",
                 "--gain", "kp_n_per_m=1000,2000", "--duration-s", "1", "--workers", "0", "--out", str(out),
                 "--plot", str(plots), "--json", "--summary", str(tmp_path / "s.json")])  # fmt: skip
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["cells"] == 2 * 3 * 2 * 2 and summary["out"] == str(out)
    assert json.loads((tmp_path / "s.json").read_text()) == summary
    ds = xr.open_zarr(out, consolidated=False)
    assert ds["stable"].dims == ("controller", "delay_ms", "stiffness_n_per_m", "kp_n_per_m")
    assert bool(ds["computed"].all()) and "finished" in ds.attrs and "console_version" in ds.attrs
    from console.api.maps import PLOTS

    assert sorted(p.name for p in plots.iterdir()) == sorted(f"{n}.png" for n in PLOTS)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--delay-ms", "10:0:1"], "reversed"),
        (["--stiffness", ""], "no values"),
        (["--gain", "bogus=1:2:1"], "no controller of the map has a gain 'bogus'"),
        (["--gain", "kf"], "NAME=RANGE"),
        (["--controllers", "kff,nope"], "unknown 'nope'"),
        (["--delay-ms", "0:2000:1", "--stiffness", "1:1e4:log300"], "--force"),
        (["--workers", "-1"], "--workers"),
        (["--grid", "/nonexistent.json"], "--grid"),
        (["--plot", "p", "--axes", "delay_ms,kf"], "--axes takes two different axes"),
        (["--plot", "p", "--fix", "kf=1"], "--fix takes AXIS=VALUE"),
    ],
)
def test_a_bad_grid_exits_2_with_the_reason_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "m.zarr"
    assert main(["map", "--workers", "0", "--out", str(out), *args]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_pictures_over_other_axes_with_one_held(tmp_path):
    plots = tmp_path / "plots"
    grid = ["--controllers", "kff", "--delay-ms", "0:10:5", "--stiffness", "500,1000", "--gain", "kf=0.5,1"]
    pictures = ["--plot", str(plots), "--axes", "kf,delay_ms", "--fix", "stiffness_n_per_m=1000"]
    code = main(
        ["map", *grid, "--duration-s", "1", "--workers", "0", "--out", str(tmp_path / "m.zarr"), *pictures]
    )
    assert code == 0
    assert (plots / "peak_force_n.png").stat().st_size > 5000 and (plots / "zwidth.png").is_file()
