"""Headless experiments: the report's numbers, determinism, the CLI contract and its errors."""

import json
import subprocess
import sys

import pytest

from console.sim.experiment import TASKS, run_experiment


def test_report_approach_scenario_reproduces_section_6_2_3():
    r = run_experiment("approach")
    assert r["contact_speed_m_s"] == pytest.approx(1.0247, abs=0.01)
    assert r["peak_force_n"] <= 50.0 * 1.01
    assert r["contact_lost"] is False


@pytest.mark.parametrize("task", TASKS)
def test_every_task_runs_through_the_workstation(task):
    r = run_experiment(task, "kff_rsc", 20.0, {}, seed=1, duration_s=1.5)
    assert r["model"] == "6dof" and r["task"] == task
    assert r["final_mode"] in ("following", "safety_override")
    assert r["position_rms_m"] < 0.01


def test_experiment_is_deterministic_for_a_seed():
    a = run_experiment("pointing", "wave", 50.0, {"b_n_s_per_m": 20.0}, seed=7, duration_s=1.0)
    b = run_experiment("pointing", "wave", 50.0, {"b_n_s_per_m": 20.0}, seed=7, duration_s=1.0)
    assert a == b


def test_bad_arguments_are_value_errors():
    with pytest.raises(ValueError, match="unknown task"):
        run_experiment("juggle", "pd")
    with pytest.raises(ValueError, match="controller"):
        run_experiment("pointing", "nope")
    with pytest.raises(ValueError, match="delay_ms"):
        run_experiment("pointing", "pd", -5.0)
    with pytest.raises(ValueError, match="kp_n_per_m"):
        run_experiment("pointing", "pd", 0.0, {"kp_n_per_m": -1.0})


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "console", "experiment", *args], capture_output=True, text=True
    )


def test_cli_prints_one_json_object():
    p = cli("--task", "approach", "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    for key in ("peak_force_n", "contact_speed_m_s", "contact_lost", "min_force_after_contact_n",
                "safety_interventions"):  # fmt: skip
        assert key in r


def test_cli_gain_and_delay_reach_the_run():
    p = cli("--task", "pointing", "--controller", "pd", "--gain", "kp_n_per_m=1500", "--delay-ms", "10",
            "--duration-s", "0.5", "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["gains"]["kp_n_per_m"] == 1500.0 and r["delay_ms"] == 10


@pytest.mark.parametrize(
    "args, message",
    [
        (("--task", "juggle"), "unknown task"),
        (("--task", "pointing", "--gain", "kp"), "NAME=VALUE"),
        (("--task", "pointing", "--gain", "kp_n_per_m=abc"), "not a number"),
        (("--task", "pointing", "--controller", "nope"), "unknown controller"),
    ],
)
def test_cli_bad_input_is_a_clear_error(args, message):
    p = cli(*args)
    assert p.returncode == 2
    assert message in p.stderr and "Traceback" not in p.stderr
