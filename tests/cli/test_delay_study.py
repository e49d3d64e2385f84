"""The press-points experiment and the delay study on the command line: the JSON contract, clear errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from console.sim.delay_study import METRICS, plot_study, run_study, table


def console(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "console", *args], capture_output=True, text=True)


@pytest.mark.parametrize("mode", ["direct", "supervisory"])
def test_press_points_json_has_the_contract_fields(mode):
    p = console("experiment", "--task", "press-points", "--mode", mode, "--controller", "kff",
                "--delay-ms", "500", "--duration-s", "1", "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    for key in (*METRICS, "done", "mode", "delay_ms", "f_max_n"):
        assert key in r
    assert r["mode"] == mode and r["delay_ms"] == 500 and r["done"] is False  # capped at 1 s


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("experiment", "--task", "press-points", "--mode", "telepathy"), "invalid choice"),
        (("experiment", "--task", "press-points", "--delay-ms", "-5"), "--delay-ms"),
        (("experiment", "--task", "pointing", "--mode", "supervisory"), "press-points"),
        (("delay-study", "--modes", "direct pd"), "unknown mode"),
        (("delay-study", "--delay-ms", "0,-50"), "--delay-ms"),
        (("delay-study", "--delay-ms", "a"), "comma-separated"),
    ],
)
def test_bad_input_is_a_clear_error(args, message):
    p = console(*args)
    assert p.returncode == 2
    assert message in p.stderr and "Traceback" not in p.stderr


ROWS = [
    {"mode": m, "delay_ms": d, "done": d < 1000 or m == "supervisory", "run_s": 60.0, "cpu_s": 1.0,
     "completion_time_s": t, "peak_force_n": 2.0, "time_over_bound_s": 0.0, "path_error_mm": 0.5}
    for m, t in (("direct kff", 20.0), ("supervisory", 18.0))
    for d in (0.0, 1000.0)
]  # fmt: skip


def test_the_table_marks_runs_that_did_not_finish(tmp_path):
    text = table(ROWS)
    assert text.count("\n") == 1 + len(ROWS)
    assert "> 60 (not done)" in text and "| supervisory | 1000 | 18.0 |" in text
    plot_study(ROWS, str(tmp_path / "study.png"))
    assert (tmp_path / "study.png").stat().st_size > 1000


def test_run_study_refuses_bad_cells():
    with pytest.raises(ValueError, match="unknown mode"):
        run_study(["direct pd"], [0.0])
    with pytest.raises(ValueError, match="delays"):
        run_study(["supervisory"], [float("nan")])


@pytest.fixture(scope="module")
def palpation_json():
    p = console("palpation-study", "--delay-ms", "0,200", "--modes", "supervisory,direct kff", "--grid", "2",
                "--workers", "2", "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_palpation_study_json_has_the_fields(palpation_json):
    r = palpation_json
    assert r["grid_points"] == 2 and r["scene"] == "single-inclusion" and r["workers"] == 2
    assert [(row["mode"], row["delay_ms"]) for row in r["rows"]] == [
        ("supervisory", 0.0),
        ("supervisory", 200.0),
        ("direct kff", 0.0),
        ("direct kff", 200.0),
    ]
    for row in r["rows"]:
        for key in ("localization_error_mm", "completion_time_s", "peak_force_n", "presses", "found"):
            assert key in row
        assert row["found"] and row["localization_error_mm"] < 2.0, row


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--modes", "direct pd"), "unknown mode"),
        (("--delay-ms", "0,-50"), "--delay-ms"),
        (("--delay-ms", "a"), "comma-separated"),
        (("--delay-ms", "3000"), "2000"),
        (("--grid", "1"), "--grid"),
        (("--scene", "liver"), "unknown scene"),
        (("--workers", "0"), "--workers"),
    ],
)
def test_palpation_study_bad_input_is_a_clear_error(args, message):
    p = console("palpation-study", *args)
    assert p.returncode == 2
    assert message in p.stderr and "Traceback" not in p.stderr
