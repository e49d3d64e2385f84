"""End to end: ``python -m console serve`` in its own process, scripted over HTTP on loopback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest

pytestmark = pytest.mark.slow

TOKEN = "e2e-token-abcdefghijklmnop"
START_TIMEOUT_S = 60.0


JSON = {"Content-Type": "application/json"}


def base(client: httpx.Client) -> str:
    return str(client.base_url).rstrip("/")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def serve():
    port, api_port = free_port(), free_port()
    env = {**os.environ, "CONSOLE_TOKEN": TOKEN}
    cmd = [sys.executable, "-m", "console", "serve", "--host", "127.0.0.1", "--port", str(port),
           "--api-port", str(api_port)]  # fmt: skip
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    base = f"http://127.0.0.1:{api_port}"
    deadline = time.monotonic() + START_TIMEOUT_S
    try:
        while True:
            if proc.poll() is not None:
                out, err = proc.communicate()
                pytest.fail(f"serve exited with {proc.returncode}:\n{out}\n{err}")
            try:
                if httpx.get(f"{base}/api/health", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"serve did not answer on {base} within {START_TIMEOUT_S:g} s")
            time.sleep(0.2)
        client = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=5.0)
        client.viewer_port = port
        yield client
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


def test_a_script_sets_delay_drives_the_master_and_reads_state(serve):
    assert serve.get("/api/health").json()["status"] == "ok"
    assert httpx.get(f"{base(serve)}/api/state").status_code == 401
    controllers = serve.get("/api/controllers").json()["data"]
    assert controllers and all("gains" in c for c in controllers)
    cfg = serve.patch("/api/config", json={"delay_ms": {"forward": 50}}).json()
    assert cfg["delay_ms"]["forward"] == 50
    start = serve.get("/api/state").json()
    p = start["master"]["pose"]["position_m"]
    for i in range(20):
        r = serve.post("/api/master/target", json={"position_m": [p[0], p[1] + 0.0005 * i, p[2]]})
        assert r.status_code in (200, 409), r.text
        time.sleep(0.01)
    state = serve.get("/api/state").json()
    assert state["time_s"] > start["time_s"]
    assert state["delay_ms"]["forward"] == 50
    assert state["loop"]["ticks"] > start["loop"]["ticks"]  # running (its rate is the bench's business)
    bad = serve.patch("/api/config", content='{"delay_ms": {"forward": NaN}}', headers=JSON)
    assert bad.status_code == 422
    assert serve.get("/api/config").json() == cfg


def test_landing_page_links_the_3d_console(serve):
    page = httpx.get(f"{base(serve)}/").text
    assert "/docs" in page and "3D console" in page


def test_a_page_from_another_origin_cannot_open_the_viewer(serve):
    """A web page open in the operator's browser must not reach the robot through the viewer's websocket,
    nor the console's own page before it has signed in."""
    import viser
    import websockets.exceptions
    import websockets.sync.client

    url = f"ws://127.0.0.1:{serve.viewer_port}"
    sub = [f"viser-v{viser.__version__}"]
    before = serve.get("/api/config").json()
    with pytest.raises(websockets.exceptions.InvalidStatus) as info:
        websockets.sync.client.connect(url, origin="http://evil.example", subprotocols=sub, proxy=None)
    assert info.value.response.status_code == 403
    own = f"http://127.0.0.1:{serve.viewer_port}"
    with pytest.raises(websockets.exceptions.InvalidStatus) as info:  # its own page, not signed in
        websockets.sync.client.connect(url, origin=own, subprotocols=sub, proxy=None)
    assert info.value.response.status_code == 401
    signed = httpx.get(f"{own}/?token={TOKEN}", follow_redirects=False)
    assert signed.status_code == 303
    cookie = signed.headers["set-cookie"].split(";")[0]
    with websockets.sync.client.connect(
        url, origin=own, subprotocols=sub, proxy=None, additional_headers={"Cookie": cookie}
    ) as ws:
        assert ws.subprotocol == sub[0]  # the console's own page, signed in, connects
    assert serve.get("/api/config").json() == before


def test_huge_bodies_are_refused_at_once_and_the_loop_keeps_its_rate(serve):
    """Over real sockets: a 1 MB controller name and a 50 MB e-stop body are 413 without being read, and
    the loop keeps ticking through them and never sees them. (How fast it ticks under API load is the
    bench's `loop rate during the API load`: here the sender's own 50 MB share the two cores with it.)"""
    big_name = b'{"controller": "' + b"x" * 2**20 + b'"}'
    before = serve.get("/api/state").json()["loop"]["ticks"]
    t0 = time.monotonic()
    r = serve.patch("/api/config", content=big_name, headers=JSON)
    assert r.status_code == 413 and len(r.content) < 300
    r = serve.post("/api/estop", content=b"z" * (50 * 2**20), headers=JSON)
    assert r.status_code == 413 and len(r.content) < 300
    assert time.monotonic() - t0 < 3.0
    state = serve.get("/api/state").json()
    assert state["mode"] != "estop"  # the e-stop body never reached the loop
    ticked = state["loop"]["ticks"] - before
    assert ticked > 0.5 * 1000 * (time.monotonic() - t0)  # not stalled: at least half its rate throughout
