"""``python -m console emulate``: help, clean Ctrl-C, clear errors."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from console.cli import main
from tests.link.peers import Emulator, udp_port


def test_help_explains_roles_protocols_and_the_console_side(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["emulate", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for text in ("--role", "master", "--protocol", "itp", "serve --slave udp://127.0.0.1:5005", "Ctrl-C"):
        assert text in out


def test_ctrl_c_stops_cleanly_with_a_last_summary():
    emu = Emulator("--role", "master", "--port", udp_port(), "--stats").start()
    assert "listening on 127.0.0.1" in emu.banner
    code, out, err = emu.stop()
    assert code == 0 and "stopped." in err and "Traceback" not in err
    assert emu.last_stats(out)["state"] == "disabled"  # nobody enabled it


def test_a_busy_port_is_a_clear_error():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        r = subprocess.run(
            [sys.executable, "-m", "console", "emulate", "--role", "slave", "--port", str(port)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert r.returncode == 2 and f"cannot open UDP 127.0.0.1:{port}" in r.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--role", "slave", "--port", "0"], "--port must be in 1..65535"),
        (["--role", "slave", "--port", "5", "--protocol", "itp", "--state-file", "x"], "udp slave only"),
        (["--role", "slave", "--port", "5", "--duration-s", "0"], "--duration-s must be positive"),
    ],
)
def test_bad_arguments_say_why(args, message, capsys):
    assert main(["emulate", *args]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("flag, expected", [((), "SCHED_FIFO"), (("--no-realtime",), "normal scheduling")])
def test_the_emulator_runs_real_time_by_default(flag, expected):
    """As a device's servo loop would, and as the console's loop does: at normal priority a busy host starves
    it and its watchdog trips. --no-realtime opts out."""
    from console.net import free_port

    port = free_port()
    cmd = [sys.executable, "-m", "console", "emulate", "--role", "slave", "--port", str(port), "--duration-s",
           "0.3", *flag]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert expected in r.stdout.splitlines()[0], r.stdout
