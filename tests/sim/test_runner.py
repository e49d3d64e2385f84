"""The loop process: paced at 1 kHz, commands answered, bad commands and failing steps never kill it."""

import time

import pytest

from console.sim import cpus
from console.sim.client import LoopClient, LoopError

FACTORY = "tests.sim.worlds:CounterWorld"


@pytest.fixture(scope="module")
def loop():
    with LoopClient(factory=FACTORY) as client:
        yield client


def test_loop_runs_near_real_time(loop):
    s0 = loop.snapshot()
    time.sleep(0.5)
    s1 = loop.snapshot()
    rate = (s1["steps"] - s0["steps"]) / 0.5
    assert 800 < rate < 1100
    assert s1["loop"]["ticks"] > 0


def test_call_returns_the_worlds_answer(loop):
    assert loop.call("hello")["echo"] == "hello"


def test_rejected_command_raises_with_type_and_loop_goes_on(loop):
    with pytest.raises(LoopError) as exc:
        loop.call("bad")
    assert exc.value.type == "ValueError"
    assert "bad command" in str(exc.value)
    before = loop.snapshot()["steps"]
    loop.wait_snapshot(lambda s: s["steps"] > before + 20)


def test_failing_step_is_reported_as_fault_not_death(loop):
    loop.send("boom")
    snap = loop.wait_snapshot(lambda s: any("exploded" in f for f in s["faults"]))
    assert loop.alive
    loop.wait_snapshot(lambda s: s["steps"] > snap["steps"] + 20)


def test_falling_behind_resyncs_and_counts_overruns(loop):
    before = loop.snapshot()["loop"]["overruns"]
    loop.send("slow")  # one 50 ms step: far past the re-sync threshold
    snap = loop.wait_snapshot(lambda s: s["loop"]["overruns"] > before, timeout_s=3)
    assert snap["loop"]["overruns"] - before >= 20


def test_call_async_answers_on_the_callers_event_loop(loop):
    import asyncio

    async def main():
        answers = await asyncio.gather(*(loop.call_async(f"c{k}") for k in range(20)))
        with pytest.raises(LoopError) as exc:
            await loop.call_async("bad")
        return answers, exc.value

    answers, refused = asyncio.run(main())
    assert [a["echo"] for a in answers] == [f"c{k}" for k in range(20)]
    assert refused.type == "ValueError" and "bad command" in str(refused)


def test_call_async_times_out_and_a_late_answer_is_dropped(loop):
    import asyncio

    async def main():
        # The next two steps take 50 ms each, and answers go out after the tick's step: taken in the same
        # pass as "slow2" or in the next, "late" is answered after a slow step, not within 5 ms. (With one
        # slow step, a "late" that missed the pass by a fraction of a millisecond was answered in time.)
        loop.send("slow2")
        with pytest.raises(LoopError) as exc:
            await loop.call_async("late", timeout_s=0.005)
        await asyncio.sleep(0.2)  # the late answer arrives now and must go nowhere
        return exc.value, await loop.call_async("after")

    timeout, after = asyncio.run(main())
    assert timeout.type == "Timeout"
    assert after["echo"] == "after"
    assert not loop._waiting  # nothing left waiting


def test_alive_turns_false_when_the_loop_process_dies():
    import os
    import signal

    client = LoopClient(factory=FACTORY).start()
    try:
        assert client.alive
        os.kill(client._proc.pid, signal.SIGKILL)
        deadline = time.monotonic() + 3.0
        while client.alive and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not client.alive
    finally:
        client.stop()


def test_stop_joins_the_process():
    client = LoopClient(factory=FACTORY).start()
    client.stop()
    assert not client.alive


def test_every_sample_reaches_the_sinks_in_order():
    got: list[int] = []
    with LoopClient(factory=FACTORY) as client:
        client.add_sample_sink(got.extend)
        time.sleep(0.5)
        client.send("slow")  # a late tick must not lose samples either
        time.sleep(0.3)
    assert len(got) > 300
    assert got == list(range(got[0], got[0] + len(got)))


def test_loop_process_ends_when_its_parent_is_killed(tmp_path):
    """A console killed with SIGKILL must not leave its loop process spinning at 1 kHz forever."""
    import os
    import signal
    import subprocess
    import sys

    script = tmp_path / "parent.py"
    script.write_text(
        "import sys, time\n"
        f"sys.path.insert(0, {str(__import__('pathlib').Path(__file__).resolve().parents[2])!r})\n"
        "from console.sim.client import LoopClient\n"
        "if __name__ == '__main__':\n"  # spawn re-imports the main module in the child
        "    c = LoopClient(factory='tests.sim.worlds:CounterWorld').start()\n"
        "    print(c._proc.pid, flush=True)\n"
        "    time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    parent.send_signal(signal.SIGKILL)
    parent.wait(10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.kill(child, signal.SIGKILL)
    raise AssertionError("the loop process outlived its parent")


POLICY_CHILD = """
import os, sys
from console.sim.runner import _raise_priority
got = _raise_priority(sys.argv[1] if len(sys.argv) > 1 else None)
policy = os.sched_getscheduler(0)
print(got, policy == os.SCHED_FIFO, os.getpriority(os.PRIO_PROCESS, 0))
"""


def _policy_child(*args, env=None):
    import os
    import subprocess
    import sys

    run_env = {**os.environ, "PYTHONPATH": os.getcwd(), **(env or {})}
    out = subprocess.run(
        [sys.executable, "-c", POLICY_CHILD, *args], capture_output=True, text=True, env=run_env, timeout=60
    )
    got, fifo, nice = out.stdout.split()
    return got, fifo == "True", int(nice), out.stderr


@pytest.mark.parametrize("wanted", ["fifo", "nice", "normal"])
def test_the_loop_reports_the_scheduling_it_obtained(wanted):
    got, fifo, nice = _policy_child(wanted)[:3]
    assert got in ("fifo", "nice", "normal")
    assert fifo == (got == "fifo")  # the name says what the kernel has
    if got == "nice":
        assert nice < 0
    if wanted == "normal":
        assert got == "normal" and not fifo and nice == 0
    if wanted == "nice":
        assert got != "fifo"


def test_an_unknown_scheduler_setting_says_so_and_uses_the_default():
    got, fifo, _, err = _policy_child(env={"CONSOLE_LOOP_SCHEDULER": "turbo"})
    assert "CONSOLE_LOOP_SCHEDULER='turbo' is not one of fifo, nice, normal" in err
    assert got in ("fifo", "nice", "normal") and fifo == (got == "fifo")


def test_snapshots_say_how_the_loop_is_scheduled(loop):
    assert loop.snapshot()["loop"]["scheduler"] in ("fifo", "nice", "normal")


def test_a_call_waiting_when_the_loop_dies_is_told_it_stopped_at_once():
    import asyncio
    import os
    import signal
    import threading

    client = LoopClient(factory=FACTORY).start()
    cancelled = threading.Event()
    killed_at = []

    def kill_soon():
        # Off the loop's CPU: the stall spins there under SCHED_FIFO, and a thread the kernel places behind
        # it waits for the spin (the kill would land after the answer). The stall lasts five seconds, so
        # the kill lands inside it even when the loop's CPU could not be kept (no CPU of its own).
        cpus.keep_off(client.cpu)
        if not cancelled.wait(0.1):
            os.kill(client._proc.pid, signal.SIGKILL)
            killed_at.append(time.monotonic())

    killer = threading.Thread(target=kill_soon, daemon=True)
    try:
        client.send("stall5")  # a five-second step: the call below is still waiting when the kill lands
        time.sleep(0.1)
        killer.start()
        with pytest.raises(LoopError) as exc:
            asyncio.run(client.call_async("never answered", timeout_s=10.0))
        assert exc.value.type == "Stopped"
        assert killed_at and time.monotonic() - killed_at[0] < 1.0  # at once, not the 10 s timeout
        with pytest.raises(LoopError) as again:  # and a new call is refused without waiting
            client.call("too late", timeout_s=10.0)
        assert again.value.type == "Stopped"
    finally:
        cancelled.set()
        client.stop()


def test_a_call_after_stop_is_refused_not_left_waiting():
    client = LoopClient(factory=FACTORY).start()
    client.stop()
    with pytest.raises(LoopError) as exc:
        client.call("hello", timeout_s=5.0)
    assert exc.value.type == "Stopped"
    assert not client._waiting


def test_a_loop_below_its_rate_is_reported_degraded_and_recovers(loop):
    """Ticks of 1.5 ms: simulated time falls behind the clock, loop.degraded says so with the real-time
    factor; light ticks again: it clears within the one-second window."""
    time.sleep(0.5)
    assert loop.wait_snapshot(lambda s: s["loop"].get("degraded") is False, 3.0)
    loop.send("heavy")
    slow = loop.wait_snapshot(lambda s: s["loop"].get("real_time_factor", 1.0) < 0.9, 5.0)
    assert slow["loop"]["degraded"] is True and slow["loop"]["rate_hz"] < 900
    loop.send("light")
    back = loop.wait_snapshot(lambda s: s["loop"].get("degraded") is False, 5.0)
    assert back["loop"]["real_time_factor"] > 0.99
