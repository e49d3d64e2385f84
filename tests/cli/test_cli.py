"""The command line: help lists every subcommand; unbuilt ones say so and exit non-zero."""

import subprocess
import sys

import pytest

from console.cli import SUBCOMMANDS, main


def test_help_lists_every_subcommand():
    out = subprocess.run(
        [sys.executable, "-m", "console", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for name in ("serve", "experiment", "reconstruct", "bench", "emulate"):
        assert name in out


def test_no_subcommand_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_unknown_subcommand_is_an_error():
    with pytest.raises(SystemExit) as exc:
        main(["fly"])
    assert exc.value.code == 2


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_every_subcommand_has_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip()


def test_the_pointing_experiment_reports_the_scope_from_the_command_line(capsys):
    import json

    args = ["experiment", "--task", "pointing", "--camera", "follow", "--video-latency-ms", "100",
            "--duration-s", "2", "--json"]  # fmt: skip
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert 0.0 <= out["tool_in_view_fraction"] <= 1.0 and out["camera_pointing_error_deg"] >= 0.0
    assert "position_rms_m" in out  # beside the task's own metrics


def test_a_video_latency_out_of_range_is_refused(capsys):
    assert main(["experiment", "--task", "pointing", "--camera", "follow", "--video-latency-ms", "900"]) == 2
    assert "video_latency_ms: 900 is outside [0, 500] ms" in capsys.readouterr().err
