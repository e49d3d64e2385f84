"""``python -m console serve --slave udp://...``: the console hardware-linked, end to end over loopback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest

from console.cli import main
from tests.link.peers import Emulator, udp_port

TOKEN = "link-e2e-token-abcdefghijkl"
START_TIMEOUT_S = 60.0


def _tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_serve_drives_the_emulated_slave_and_shows_the_link():
    port = udp_port()
    with Emulator("--role", "slave", "--port", port, "--realtime"):
        api = _tcp_port()
        cmd = [sys.executable, "-m", "console", "serve", "--port", str(_tcp_port()), "--api-port", str(api),
               "--no-record", "--slave", f"udp://127.0.0.1:{port}"]  # fmt: skip
        proc = subprocess.Popen(cmd, env={**os.environ, "CONSOLE_TOKEN": TOKEN}, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
        auth = {"Authorization": f"Bearer {TOKEN}"}
        client = httpx.Client(base_url=f"http://127.0.0.1:{api}", headers=auth)
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            while True:
                assert proc.poll() is None, proc.communicate()
                try:
                    if client.get("/api/health", timeout=1.0).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                assert time.monotonic() < deadline, "serve did not start"
                time.sleep(0.2)
            state = client.get("/api/state").json()
            link = state["link"]
            assert link["status"] == "ok" and link["kind"] == "udp"
            assert link["slave"]["url"] == f"udp://127.0.0.1:{port}" and link["slave"]["counters"]["rx"] > 0
            assert link["slave"]["rtt_ms_p50"] is not None and link["slave"]["loss"] is not None
        finally:
            client.close()
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--slave", "tcp://127.0.0.1:1"], "--slave: 'tcp://127.0.0.1:1': expected sim"),
        (["--master", "udp://127.0.0.1"], "needs a host and a port"),
        (["--slave", "itp://127.0.0.1:5?arm=7"], "arm must be 0 or 1"),
    ],
)
def test_serve_refuses_bad_device_urls(args, message, capsys):
    assert main(["serve", *args]) == 2
    assert message in capsys.readouterr().err


def test_serve_refuses_an_itp_master_port_it_cannot_listen_on(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        assert main(["serve", "--master", f"itp://127.0.0.1:{port}"]) == 2
    assert "cannot listen on UDP" in capsys.readouterr().err
