"""Workers end with the console that started them: a map's process group (its local cluster) included."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: A parent that starts a group leader (as the maps API starts the map CLI) and reports its pid; the leader
#: watches its parent with ``group=True`` and starts a child of its own (as the local cluster's workers).
PARENT = """
import subprocess, sys, time
leader = subprocess.Popen([sys.executable, "-c", LEADER], start_new_session=True, stdout=subprocess.PIPE,
                          text=True)
print(leader.pid, leader.stdout.readline().strip(), flush=True)
time.sleep(60)
"""
LEADER = """
import os, subprocess, sys, time
from console.lifetime import exit_with_parent
exit_with_parent(os.getppid(), 0.05, group=True)
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
print(child.pid, flush=True)
time.sleep(60)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone as far as its work goes
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="process groups")
def test_a_group_leader_takes_its_children_along_when_its_parent_dies():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    script = f"LEADER = {LEADER!r}\n{PARENT}"
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env)
    try:
        leader, child = (int(v) for v in parent.stdout.readline().split())
        assert _alive(leader) and _alive(child)
        parent.send_signal(signal.SIGKILL)  # the console killed outright
        parent.wait(10)
        deadline = time.monotonic() + 10
        while (_alive(leader) or _alive(child)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(leader) and not _alive(child)
    finally:
        if parent.poll() is None:
            parent.kill()
