"""End to end: ``python -m console serve`` records its session; Ctrl-C leaves a complete, readable file."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest

from console.record import channels as ch
from console.record import read_recording
from tests.record.test_schemas import messages_with_schemas, violations

pytestmark = pytest.mark.slow

TOKEN = "record-e2e-token-abcdefgh"
START_TIMEOUT_S = 60.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_serve_session_is_recorded_and_closed_cleanly_on_sigint(tmp_path):
    port, api_port = free_port(), free_port()
    recordings = tmp_path / "recordings"
    cmd = [sys.executable, "-m", "console", "serve", "--port", str(port), "--api-port", str(api_port),
           "--recordings-dir", str(recordings)]  # fmt: skip
    proc = subprocess.Popen(
        cmd,
        env={**os.environ, "CONSOLE_TOKEN": TOKEN},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    api = httpx.Client(base_url=f"http://127.0.0.1:{api_port}", headers={"Authorization": f"Bearer {TOKEN}"})
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            assert proc.poll() is None, f"serve exited: {proc.communicate()}"
            try:
                if api.get("/api/health", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "serve did not start"
            time.sleep(0.2)
        assert api.patch("/api/config", json={"delay_ms": {"forward": 30}}).status_code == 200
        p = api.get("/api/state").json()["master"]["pose"]["position_m"]
        for i in range(10):
            api.post("/api/master/target", json={"position_m": [p[0], p[1], p[2] - 0.005 * i]})
            time.sleep(0.1)
        time.sleep(1.5)  # past the first /link report
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        api.close()
    assert proc.returncode == 0, proc.stderr.read()
    files = list(recordings.glob("session-*.mcap"))
    assert len(files) == 1
    rec = read_recording(files[0])
    assert rec.complete and not rec.truncated and rec.n > 200
    t = rec.column("time_s")
    assert np.allclose(np.diff(t), 1e-3)  # every tick from the first recorded one: nothing lost
    assert any((c["patch"] or {}).get("delay_ms") == {"forward": 30} for c in rec.configs)
    assert rec.config_at(rec.n - 1)["delay_ms"] == {"forward": 30, "backward": 30}
    target = rec.column("target_position_m")
    assert np.ptp(target[:, 2]) > 0.01  # the scripted operator's motion is in the record
    assert rec.link and rec.link[0]["kind"] == "sim"
    topics = set()
    for topic, _, schema, msg in messages_with_schemas(files[0]):
        assert violations(msg, schema) == [], f"{topic}: {json.dumps(msg)[:200]}"
        topics.add(topic)
    assert topics >= set(ch.schemas()) - {ch.EVENTS}  # events only if the press tripped the force bound
