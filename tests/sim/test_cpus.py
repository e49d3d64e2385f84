"""The loop's CPU: chosen from ``CONSOLE_LOOP_CPU``, the loop process pinned to it, the console's busy
threads (the loop client's readers, the API server) kept off it."""

from __future__ import annotations

import os
import threading

import pytest

from console.sim import cpus
from console.sim.client import LoopClient

FACTORY = "tests.sim.worlds:CounterWorld"
TWO_CPUS = pytest.mark.skipif(len(cpus.allowed_cpus()) < 2, reason="needs two CPUs or more")


@pytest.mark.parametrize(
    ("setting", "allowed", "expected"),
    [
        ("auto", {0, 1}, [1]),
        ("", {0, 1, 2, 3}, [3, 2, 1]),  # the lowest CPU stays with everything else
        ("auto", {0}, []),  # one CPU: nothing to set apart
        ("off", {0, 1}, []),
        (" 0 ", {0, 1}, [0]),
        ("1", {1}, []),
    ],
)
def test_the_setting_picks_the_cpus_the_loop_may_claim(setting, allowed, expected):
    assert cpus.loop_cpus(setting, allowed) == expected


@pytest.mark.parametrize("setting", ["7", "fast"])
def test_a_setting_that_cannot_be_honoured_says_so_and_pins_nothing(setting, capsys):
    assert cpus.loop_cpus(setting, {0, 1}) == []
    assert "CONSOLE_LOOP_CPU" in capsys.readouterr().err


def test_a_cpu_is_claimed_by_one_holder_at_a_time(tmp_path):
    first, held = cpus.claim([3, 2], str(tmp_path))
    second, held2 = cpus.claim([3, 2], str(tmp_path))
    third, none = cpus.claim([3, 2], str(tmp_path))
    assert (first, second, third) == (3, 2, None) and none is None
    held.close()  # released (as when its process ends): free again
    assert cpus.claim([3, 2], str(tmp_path))[0] == 3
    held2.close()


def test_an_existing_lock_file_is_opened_read_only(tmp_path):
    """``flock`` needs no write access: a lock file another user made (here: read-only) still claims."""
    path = tmp_path / "console-loop-cpu-5.lock"
    path.write_text("")
    path.chmod(0o444)
    cpu, held = cpus.claim([5], str(tmp_path))
    assert cpu == 5
    held.close()


def test_the_lock_directory_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(cpus.LOCK_DIR_ENV, str(tmp_path))
    assert cpus.lock_dir() == str(tmp_path)
    cpu, held = cpus.claim([9])
    assert cpu == 9 and (tmp_path / "console-loop-cpu-9.lock").exists()
    held.close()


def test_no_affinity_no_candidates(monkeypatch):
    monkeypatch.delattr(os, "sched_setaffinity")
    assert cpus.loop_cpus("auto", {0, 1}) == []


def _affinity_in_thread(fn) -> set[int]:
    got: list[set[int]] = []

    def run():
        fn()
        got.append(set(os.sched_getaffinity(0)))

    t = threading.Thread(target=run)
    t.start()
    t.join()
    return got[0]


@TWO_CPUS
def test_pin_and_keep_off_set_the_calling_thread_only():
    before = set(os.sched_getaffinity(0))
    cpu = max(before)
    assert _affinity_in_thread(lambda: cpus.pin_to(cpu)) == {cpu}
    assert _affinity_in_thread(lambda: cpus.keep_off(cpu)) == before - {cpu}
    assert _affinity_in_thread(lambda: cpus.keep_off(cpu, threading.get_native_id())) == before - {cpu}
    assert _affinity_in_thread(lambda: cpus.keep_off(None)) == before
    assert set(os.sched_getaffinity(0)) == before  # this thread untouched


@TWO_CPUS
def test_the_loop_runs_on_its_cpu_and_the_readers_keep_off_it(monkeypatch):
    monkeypatch.setenv(cpus.LOOP_CPU_ENV, "auto")
    with LoopClient(factory=FACTORY) as client:
        assert client.cpu in cpus.loop_cpus("auto")
        assert os.sched_getaffinity(client._proc.pid) == {client.cpu}
        assert client.wait_snapshot(lambda s: "loop" in s)["loop"]["cpu"] == client.cpu
        for t in client._threads:
            if t.name.startswith("_read"):
                assert client.cpu not in os.sched_getaffinity(t.native_id), t.name


@TWO_CPUS
def test_a_second_loop_does_not_share_the_first_ones_cpu(monkeypatch):
    """Two loops on one CPU would take turns at it; on two CPUs the second one goes unpinned."""
    monkeypatch.setenv(cpus.LOOP_CPU_ENV, "auto")
    with LoopClient(factory=FACTORY) as a, LoopClient(factory=FACTORY) as b:
        assert a.cpu is not None and b.cpu != a.cpu
        if b.cpu is None:
            assert os.sched_getaffinity(b._proc.pid) == cpus.allowed_cpus()
    with LoopClient(factory=FACTORY) as c:  # both gone: the first choice is free again
        assert c.cpu == cpus.loop_cpus("auto")[0]


def test_off_leaves_the_loop_unpinned(monkeypatch):
    monkeypatch.setenv(cpus.LOOP_CPU_ENV, "off")
    with LoopClient(factory=FACTORY) as client:
        assert client.cpu is None
        assert client.wait_snapshot(lambda s: "loop" in s)["loop"]["cpu"] is None
        assert os.sched_getaffinity(client._proc.pid) == cpus.allowed_cpus()


@TWO_CPUS
def test_the_api_server_thread_keeps_off_the_loops_cpu():
    from console.api import ApiServer

    async def app(scope, receive, send):  # a bare ASGI app: only the thread's placement matters here
        pass

    cpu = max(cpus.allowed_cpus())
    with ApiServer(app, "127.0.0.1", 0, avoid_cpu=cpu) as server:
        assert cpu not in os.sched_getaffinity(server._thread.native_id)
