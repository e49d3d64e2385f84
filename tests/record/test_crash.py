"""Crash safety: a recording killed with SIGKILL leaves a readable file that lost at most the last flush.

The child feeds chunks to a real :class:`~console.record.Recorder` at the loop's pace (10 rows every
10 ms) and reports each chunk it handed over; the parent kills it mid-recording, without warning.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.bench.record import SPINNER as BENCH_SPINNER
from console.record import FLUSH_PERIOD_S, RecordingError, read_recording
from console.sim.samples import WIDTH

#: The contract (CHANNELS.md): a killed session keeps everything handed to the recorder before the last
#: flush (FLUSH_PERIOD_S) and what it reported as backlog; this much more is the test's own slack (the
#: report lines reach the parent through a pipe, on a loaded host too).
SLACK_S = 0.25
#: A loaded host: processes spin at normal priority (each for at most SPIN_S) during the recording, as in the
#: loaded writer's benchmark row.
SPIN_S = 20.0
SPINNER = BENCH_SPINNER.format(limit=SPIN_S)

CHILD = """
import sys, time
import numpy as np
from console.record import Recorder
from console.sim.samples import WIDTH
r = Recorder(path=sys.argv[1], config={"controller": "pd", "gains": {}, "delay_ms": {}}).start()
rng = np.random.default_rng(0)
k = 0
next_t = time.monotonic()
while True:
    rows = rng.normal(size=(10, WIDTH))
    rows[:, 0] = (np.arange(10) + k + 1) * 1e-3
    r.sink({"rows": rows, "events": [], "config_changes": []})
    k += 10
    print(k, time.monotonic(), r.backlog_s, flush=True)
    next_t += 0.01
    time.sleep(max(next_t - time.monotonic(), 0.0))
"""


@pytest.mark.parametrize("spinners", [0, 2], ids=["idle", "every-core-busy"])
def test_sigkill_mid_recording_keeps_all_but_the_last_flush(tmp_path, spinners):
    """On an idle host and with both cores busy (two processes spinning at normal priority, the writer
    at its lowered one): what was handed over before the last flush, or the reported backlog, is on disk."""
    path = tmp_path / "killed.mcap"
    load = [subprocess.Popen([sys.executable, "-c", SPINNER]) for _ in range(spinners)]
    fed: list[tuple[int, float, float]] = []
    try:
        child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                line = child.stdout.readline()
                if not line:
                    break
                k, t, backlog = line.split()
                fed.append((int(k), float(t), float(backlog)))
                if fed[-1][1] - fed[0][1] > 3.0:  # a few flush periods into the recording
                    break
            assert fed, "the recording child produced nothing"
            os.kill(child.pid, signal.SIGKILL)
            killed_at = time.monotonic()
        finally:
            if child.poll() is None:
                child.kill()
            child.wait(10)
    finally:
        for p in load:
            p.kill()
            p.wait()
    assert child.returncode == -signal.SIGKILL
    rec = read_recording(path)
    assert not rec.complete  # no summary, no footer: the sequential reader recovered it
    # Everything handed over before the last flush and the reported backlog is on disk, in order, intact.
    bound_s = FLUSH_PERIOD_S + fed[-1][2] + SLACK_S
    safe = max((k for k, t, _ in fed if t <= killed_at - bound_s), default=0)
    assert safe > 0 and max(b for _, _, b in fed) < 0.5, "the writer kept up"
    assert rec.n >= safe, f"lost rows handed over more than {bound_s:.2f} s before the kill"
    assert rec.n % 10 == 0 and rec.n <= fed[-1][0]
    rng = np.random.default_rng(0)
    expected = rng.normal(size=(rec.n // 10, 10, WIDTH)).reshape(rec.n, WIDTH)
    expected[:, 0] = np.arange(1, rec.n + 1) * 1e-3
    assert np.array_equal(rec.rows, expected)
    # With the mcap package itself, as CHANNELS.md says: its readers need the summary a killed file lacks
    # (make_reader fails; NonSeekingReader yields nothing before EndOfFile), its stream reader gives the
    # messages that reached the disk (their chunks opened) up to EndOfFile at the cut.
    from mcap.exceptions import EndOfFile
    from mcap.reader import make_reader
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f, pytest.raises(Exception):  # noqa: B017  (mcap raises its own errors)
        list(make_reader(f).iter_messages())
    messages = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                messages += isinstance(record, Message)
        except EndOfFile:  # at the cut
            pass
    assert messages > 0


@settings(max_examples=40, deadline=None)
@given(fraction=st.floats(0.0, 1.0))
def test_a_file_cut_anywhere_reads_back_a_prefix_or_says_why(session, fraction):
    data = session.path.read_bytes()
    cut = data[: round(fraction * len(data))]
    try:
        rec = read_recording(cut)
    except RecordingError as exc:
        # Only a cut before the first chunk (schemas and channels live in it) may refuse, and it says so.
        assert "cut off" in str(exc) or "empty" in str(exc) or "not an MCAP" in str(exc)
        return
    assert np.array_equal(rec.rows, session.rows[: rec.n])
    if len(cut) < len(data):
        assert rec.truncated and not rec.complete and rec.note
    else:
        assert rec.complete and not rec.truncated


@pytest.mark.parametrize("flip", [0.3, 0.6])
def test_a_damaged_chunk_ends_the_read_there(session, flip):
    data = bytearray(session.path.read_bytes())
    data[round(flip * len(data))] ^= 0xFF
    try:
        rec = read_recording(bytes(data))
    except RecordingError:
        return  # damaged before the first whole chunk
    assert np.array_equal(rec.rows, session.rows[: rec.n])


@pytest.mark.parametrize("missing_bytes", [1, 4, 8])
def test_a_file_cut_inside_its_closing_magic_is_not_complete(session, missing_bytes):
    rec = read_recording(session.path.read_bytes()[:-missing_bytes])
    assert rec.truncated and not rec.complete and rec.note
    assert np.array_equal(rec.rows, session.rows)


def test_a_writer_that_falls_behind_says_so_and_closing_writes_everything(tmp_path, monkeypatch):
    """A slow disk (each chunk's write takes 40 ms while chunks come every 10 ms): the status reports the
    backlog and falling_behind, and close waits for the writer to finish, so no row handed over is lost and
    the file gets its summary."""
    from console.record import Recorder, read_recording
    from console.record import recorder as recorder_mod
    from console.record.writer import RecordingWriter

    real = RecordingWriter.write_samples

    def slow(self, rows, log_ns):
        time.sleep(0.04)
        return real(self, rows, log_ns)

    monkeypatch.setattr(RecordingWriter, "write_samples", slow)
    monkeypatch.setattr(recorder_mod, "BACKLOG_WARN_S", 0.5)
    rec = Recorder(path=tmp_path / "slow.mcap", config={"recording": True}).start()
    rng = np.random.default_rng(1)
    n_chunks = 150
    for k in range(n_chunks):
        rows = rng.normal(size=(10, WIDTH))
        rows[:, 0] = (np.arange(10) + 1 + 10 * k) * 1e-3
        rec.sink({"rows": rows, "events": [], "config_changes": []})
        time.sleep(0.002)
    status = rec.status()
    assert status["backlog_s"] > 0.5 and status["falling_behind"], status
    rec.close(timeout_s=5.0)  # about 6 s of writing left: close must wait, it is making progress
    assert rec.status()["backlog_s"] == 0.0
    back = read_recording(tmp_path / "slow.mcap")
    assert back.complete and back.n == 10 * n_chunks
