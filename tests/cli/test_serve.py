"""``serve`` as people run it: a busy port is a clear error; SIGINT/SIGTERM stop everything, ports freed."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest

from console.net import free_port

pytestmark = pytest.mark.slow


def port_free(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def start(port: int, api_port: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "console", "serve", "--port", str(port), "--api-port", str(api_port)]
    env = {**os.environ, "CONSOLE_TOKEN": "serve-test-token"}
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_healthy(proc: subprocess.Popen, api_port: int, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        try:
            if httpx.get(f"http://127.0.0.1:{api_port}/api/health", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    pytest.fail("serve did not become healthy")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_everything_and_frees_the_ports(sig):
    port, api_port = free_port(), free_port()
    proc = start(port, api_port)
    try:
        wait_healthy(proc, api_port)
        out_head = ""
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
        out_head = out
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "3D console:" in out_head and "API token:" in out_head and "stopped." in out_head
    assert "Traceback" not in err
    assert port_free(port) and port_free(api_port)
    # Each stage of the start is said as it begins, in order (a first run's compile takes a while).
    stages = ["the 1 kHz loop process", "the session recording", "the 3D viewer", "the REST API"]
    at = [err.find(text) for text in stages]
    assert all(i >= 0 for i in at) and at == sorted(at), err


@pytest.mark.parametrize("which", ["viewer", "api"])
def test_busy_port_is_a_clear_error(which):
    port, api_port = free_port(), free_port()
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", port if which == "viewer" else api_port))
        holder.listen()
        proc = start(port, api_port)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert "already in use" in err and "Traceback" not in err
    assert "3D console:" not in out


def test_bad_port_number_is_refused():
    p = subprocess.run([sys.executable, "-m", "console", "serve", "--port", "70000"], capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert p.returncode == 2 and "0..65535" in p.stderr


def test_the_session_is_recorded_and_listed_over_rest(tmp_path):
    port, api_port = free_port(), free_port()
    cmd = [sys.executable, "-m", "console", "serve", "--port", str(port), "--api-port", str(api_port),
           "--recordings-dir", str(tmp_path)]  # fmt: skip
    env = {**os.environ, "CONSOLE_TOKEN": "serve-test-token"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_healthy(proc, api_port)
        r = httpx.get(f"http://127.0.0.1:{api_port}/api/recordings",
                      headers={"Authorization": "Bearer serve-test-token"}, timeout=5.0)  # fmt: skip
        assert r.status_code == 200
        listed = r.json()
        items = listed["data"]
        assert any(item.get("active") for item in items), listed
        assert listed["recorder"]["backlog_s"] < 2.0 and listed["recorder"]["falling_behind"] is False
        auth = {"Authorization": "Bearer serve-test-token"}
        state = httpx.get(f"http://127.0.0.1:{api_port}/api/state", headers=auth, timeout=5.0).json()
        assert state["recorder"]["backlog_s"] < 2.0 and state["recorder"]["error"] is False
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Recording:" in out and str(tmp_path) in out
    assert list(tmp_path.glob("*.mcap"))


def test_a_non_loopback_host_needs_users_or_a_chosen_token(monkeypatch):
    from console.cli import CliError
    from console.cli.serve import _allowed_origins, _refuse_if_exposed

    monkeypatch.delenv("CONSOLE_TOKEN", raising=False)
    _refuse_if_exposed("127.0.0.1", None)  # loopback: the printed token is enough
    with pytest.raises(CliError, match=r"users file .* or set CONSOLE_TOKEN"):
        _refuse_if_exposed("0.0.0.0", None)
    _refuse_if_exposed("0.0.0.0", "users.toml")
    monkeypatch.setenv("CONSOLE_TOKEN", "chosen-ahead")
    _refuse_if_exposed("0.0.0.0", None)
    assert _allowed_origins(["HTTPS://Lab.Example:8443/"]) == ("https://lab.example:8443",)
    with pytest.raises(CliError, match="allow-origin"):
        _allowed_origins(["lab.example"])


def test_serve_on_the_network_without_users_refuses_to_start(tmp_path):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "CONSOLE_TOKEN"}
    out = subprocess.run(
        [sys.executable, "-m", "console", "serve", "--host", "0.0.0.0", "--port", "0", "--api-port", "0"],
        capture_output=True, text=True, timeout=60, cwd=tmp_path, env=env,
    )  # fmt: skip
    assert out.returncode != 0
    assert "users file" in out.stderr and "CONSOLE_TOKEN" in out.stderr and "Traceback" not in out.stderr


def _descendants(pid: int) -> set[int]:
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        children = []
        try:
            for task in os.listdir(f"/proc/{p}/task"):  # each thread's children (a pool spawns from its own)
                children += open(f"/proc/{p}/task/{task}/children").read().split()
        except OSError:
            continue
        for c in map(int, children):
            out.add(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigkill_of_serve_leaves_no_process_behind():
    """The loop process and the experiment worker notice their parent's death and end (no orphans at 1 kHz
    or holding a few hundred MB)."""
    port, api_port = free_port(), free_port()
    proc = start(port, api_port)
    try:
        wait_healthy(proc, api_port)
        auth = {"Authorization": "Bearer serve-test-token"}
        r = httpx.post(f"http://127.0.0.1:{api_port}/api/experiments", headers=auth, timeout=5.0,
                       json={"task": "pointing", "controller": "pd", "delay_ms": 0})  # fmt: skip
        assert r.status_code in (200, 201, 202), r.text
        deadline = time.monotonic() + 30.0
        while len(_descendants(proc.pid)) < 3 and time.monotonic() < deadline:  # loop, worker, tracker
            time.sleep(0.2)
        children = _descendants(proc.pid)
        assert len(children) >= 3, children
    finally:
        proc.kill()
        proc.wait(10)
    deadline = time.monotonic() + 8.0
    while any(map(_alive, children)) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [c for c in children if _alive(c)]
    for c in left:
        os.kill(c, signal.SIGKILL)
    assert not left, [open(f"/proc/{c}/cmdline").read() for c in left if _alive(c)]
