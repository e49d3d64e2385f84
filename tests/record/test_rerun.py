"""Re-runs and comparisons: deterministic, faithful to the recording, and clear about bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from console.cli import main
from console.record import RunSpec, compare, format_table, operator_motion, read_recording, rerun, run_one
from console.record.metrics import TABLE
from console.sim.samples import MODE_CODES, columns
from tests.record.sessions import record_world

#: A short stretch keeps each re-run to a fraction of a second.
SHORT_S = 0.2


def test_rerunning_the_recorded_controller_and_delay_reproduces_the_recording(session):
    rec = read_recording(session.path)
    run = rerun(operator_motion(rec), RunSpec(session.controller, session.delay_ms))
    assert np.array_equal(run.rows, rec.rows)  # same world, same seed, same inputs at the same ticks
    assert [c["tissue"]["stiffness_n_per_m"] for c in run.configs] == [500.0, 900.0]
    assert run.config_of_row[249] == 0 and run.config_of_row[250] == 1


def test_same_recording_and_controller_give_the_same_metrics(session):
    rec = read_recording(session.path).head(round(SHORT_S / 1e-3))
    motion = operator_motion(rec)
    a = run_one(motion, RunSpec("wave", 50.0))
    b = run_one(motion, RunSpec("wave", 50.0))
    assert a["metrics"] == b["metrics"] and a["trace"] == b["trace"]


def test_controllers_and_delays_change_the_outcome(session):
    result = compare(read_recording(session.path), ["pd", "wave"], [0, session.delay_ms])
    runs = {(r["controller"], r["delay_ms"]): r["metrics"] for r in result["runs"]}
    assert len(runs) == 4 and result["samples"] == len(session.rows)
    assert len({m["force_rms_n"] for m in runs.values()}) == 4
    # The re-run of the recorded pair scores exactly as the recording.
    assert runs[(session.controller, float(session.delay_ms))] == result["recorded"]["metrics"]
    # The wave variables keep the teleoperator passive at any delay (report 5.2.3); PD under delay does not.
    assert runs[("wave", float(session.delay_ms))]["passivity_energy_min_j"] >= -1e-9
    assert runs[("pd", float(session.delay_ms))]["passivity_energy_min_j"] < 0
    for m in [result["recorded"]["metrics"], *runs.values()]:
        assert {k for k, _, _ in TABLE} <= set(m)
        assert m["peak_force_n"] > 0.5 and m["sum_sq_force_n2_s"] > 0


def test_parallel_workers_give_the_serial_answer(session):
    rec = read_recording(session.path)
    kw = {"duration_s": SHORT_S}
    serial = compare(rec, ["pd", "kff"], [0, 20], workers=1, **kw)
    parallel = compare(rec, ["pd", "kff"], [0, 20], workers=2, **kw)
    assert serial["runs"] == parallel["runs"]


def test_clutch_presses_are_replayed(tmp_path):
    # Clutch before tick 100, release before tick 200: the re-run's modes follow the recording's.
    s = record_world(tmp_path / "clutch.mcap", 300, clutch={100: False, 200: True})
    rec = read_recording(s.path)
    motion = operator_motion(rec)
    assert motion.clutch == ((100, False), (200, True))
    run = rerun(motion, RunSpec(s.controller, s.delay_ms))
    clutched = MODE_CODES.index("clutched")
    assert np.array_equal(
        columns(run.rows, "mode_code") == clutched, columns(rec.rows, "mode_code") == clutched
    )


def test_bad_controllers_and_delays_are_refused_before_anything_runs(session):
    rec = read_recording(session.path)
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        compare(rec, ["pd", "nope"], [0])
    with pytest.raises(ValueError, match="outside"):
        compare(rec, ["pd"], [5000])
    with pytest.raises(ValueError):
        compare(rec, [], [0])


def test_the_table_names_every_run(session):
    result = compare(read_recording(session.path), ["pd"], [0, 100], duration_s=SHORT_S)
    text = format_table(result)
    assert text.splitlines()[0].split()[:3] == ["run", "controller", "delay"]
    assert len(text.splitlines()) == 2 + 3  # header, rule, recorded + two runs
    assert "| recorded |" in format_table(result, markdown=True)


# the command line --------------------------------------------------------------------------------------
def test_cli_json_output_and_plot(session, tmp_path, capsys):
    out = tmp_path / "cmp.png"
    code = main([
        "compare", str(session.path), "--controllers", "pd,wave", "--delay-ms", "0,40", "--duration-s",
        str(SHORT_S), "--json", "--plot", str(out), "--workers", "1",
    ])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err
    result = json.loads(captured.out)  # stdout is pure JSON: progress goes to stderr
    assert [(r["controller"], r["delay_ms"]) for r in result["runs"]] == [
        ("pd", 0.0), ("pd", 40.0), ("wave", 0.0), ("wave", 40.0)]  # fmt: skip
    assert result["recorded"]["controller"] == session.controller
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and result["plot"] == str(out)


def test_cli_prints_a_table(session, capsys):
    assert main(["compare", str(session.path), "--controllers", "kff", "--duration-s", str(SHORT_S)]) == 0
    out = capsys.readouterr().out
    assert "recorded" in out and "kff" in out and "peak F (N)" in out


def test_cli_looks_ids_up_in_the_recordings_dir(session, capsys):
    args = ["compare", session.path.name, "--recordings-dir", str(session.path.parent), "--controllers", "pd"]
    assert main([*args, "--duration-s", "0.05"]) == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--controllers", "pd,bogus"], "unknown controller 'bogus'"),
        (["--delay-ms", "abc"], "not a number"),
        (["--delay-ms", "-5"], "outside"),
        (["--duration-s", "0"], "positive"),
    ],
)
def test_cli_bad_arguments_exit_2_with_an_error(session, capsys, args, message):
    assert main(["compare", str(session.path), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err
