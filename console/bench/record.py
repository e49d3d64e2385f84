"""Benchmark rows for recording: what it costs the loop, how big it is, and how fast comparisons run.

Overhead: one live session (the real loop process, an operator target moving at 50 Hz) alternates
phases with and without a recorder behind the loop client's sample sink; the loop's step-period p99 (its
own one-second window) is read at the end of each phase, and the medians of the two kinds are compared.
The same run gives the bytes per second of a recording of a moving operator.

Comparison throughput is measured on a synthetic operator motion (a press into the tissue with a slow
wave) through controller-delay pairs in parallel processes, and scaled to a 60 s recording: re-run time
is linear in the recording's length (one world step per recorded tick).

A long recording (20 minutes of a moving session, written once per run by the real writer into a temporary
directory, about 700 MB) is opened in a fresh process, closed cleanly and killed (cut inside a late chunk):
the time until replay can show it (index, a snapshot half-way, the overview), the growth of the process's
peak memory over that, and a scrub into a chunk not decoded yet.
"""

from __future__ import annotations

import functools
import math
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from console.bench import row

#: Phases of the overhead run (s each) and how many of each kind; readings start after the first second
#: so the loop's one-second timing window covers only the current phase.
PHASE_S = 1.6
PHASES = 6
READ_AT_S = (1.1, 1.55)
#: The comparison row: seconds of motion per pair, pairs, and the recording length it is scaled to.
COMPARE_MOTION_S = 4.0
COMPARE_CONTROLLERS = ("pd", "peff", "kff", "wave")
COMPARE_DELAY_MS = 50.0
SCALE_TO_S = 60.0


@functools.lru_cache(maxsize=1)
def _live() -> dict[str, float]:
    from console.record import Recorder, read_recording
    from console.sim.client import LoopClient
    from console.sim.commands import SetMasterTarget

    loop = LoopClient().start()
    directory = Path(tempfile.mkdtemp(prefix="console-bench-record-"))
    recorder = Recorder(directory, snapshot=loop.snapshot).start()
    recording = threading.Event()
    loop.add_sample_sink(lambda chunk: recorder.sink(chunk) if recording.is_set() else None)
    home = np.asarray(loop.snapshot()["master"]["target"]["position_m"], dtype=float)
    stop = threading.Event()

    def operator() -> None:
        # Down into the tissue and a sideways wave: forces, the force bound and every column move.
        t0 = time.perf_counter()
        while not stop.is_set():
            t = time.perf_counter() - t0
            d = np.array([0.01 * math.sin(2.0 * t), 0.0, -0.04 - 0.01 * math.sin(1.3 * t)])
            loop.send(SetMasterTarget(tuple(home + d)))
            time.sleep(0.02)

    hand = threading.Thread(target=operator, daemon=True)
    p99 = {True: [], False: []}
    try:
        hand.start()
        time.sleep(1.0)
        for phase in range(2 * PHASES):
            on = phase % 2 == 1
            (recording.set if on else recording.clear)()
            t0 = time.monotonic()
            for at in READ_AT_S:
                time.sleep(max(t0 + at - time.monotonic(), 0.0))
                p99[on].append(float(loop.snapshot()["loop"]["step_p99_ms"]))
            time.sleep(max(t0 + PHASE_S - time.monotonic(), 0.0))
    finally:
        stop.set()
        hand.join(1.0)
        recording.clear()
        recorder.close()
        loop.stop()
    try:
        size = recorder.path.stat().st_size
        rec = read_recording(recorder.path)
        rows = rec.n
    finally:
        for f in directory.glob("*"):
            f.unlink()
        directory.rmdir()
    off, on = statistics.median(p99[False]), statistics.median(p99[True])
    return {
        "overhead_pct": 100.0 * (on - off) / off,
        "bytes_per_s": size / max(rows * 1e-3, 1e-9),
        "error": recorder.error,
    }


@row("record: loop step p99, recording vs not", unit="%", op="<=", target=5.0, group="record")
def step_p99_overhead_pct() -> float:
    """Increase of the loop's step-period p99 while a recorder writes every chunk (negative: noise)."""
    r = _live()
    if r["error"]:
        raise RuntimeError(r["error"])
    return r["overhead_pct"]


@row("record: size of a moving session", unit="kB/s", op="<=", target=600.0, group="record")
def bytes_per_second() -> float:
    """Bytes on disk per second of loop time: exact float64 rows at 1 kHz, zstd-compressed JSON."""
    return _live()["bytes_per_s"] / 1e3


@row("record: sink call (loop client's reader thread)", unit="us", op="<=", target=20.0, group="record")
def sink_us() -> float:
    from console.bench import best_of
    from console.record import Recorder
    from console.sim.samples import WIDTH

    with tempfile.TemporaryDirectory() as d:
        r = Recorder(path=Path(d) / "sink.mcap", config={})  # not started: the hand-over alone is timed
        chunk = {"rows": np.zeros((10, WIDTH)), "events": [], "config_changes": []}
        seconds = best_of(lambda: r.sink(chunk), repeat=5, number=2000)
    return seconds * 1e6


@row("record: writer throughput (10-row chunks)", unit="chunks/s", op=">=", target=300.0, group="record")
def writer_chunks_per_s() -> float:
    """Chunks encoded and written per second by the writer (the loop delivers 100 per second)."""
    from console.record.writer import RecordingWriter
    from console.sim.samples import WIDTH

    rng = np.random.default_rng(0)
    chunks = [rng.normal(size=(10, WIDTH)) for _ in range(500)]
    with tempfile.TemporaryDirectory() as d:
        w = RecordingWriter(Path(d) / "w.mcap")
        t0 = time.perf_counter()
        for k, c in enumerate(chunks):
            w.write_samples(c, k)
            if k % 50 == 49:
                w.flush()
        w.close()
        return len(chunks) / (time.perf_counter() - t0)


#: The loaded writer row: how long the busy processes spin at most (s), whatever happens to the bench.
SPIN_LIMIT_S = 30.0
SPINNER = "import time\nt = time.monotonic()\nwhile time.monotonic() - t < {limit}: pass\n"


@row("record: writer throughput, every core busy", unit="chunks/s", op=">=", target=200.0, group="record")
def writer_chunks_per_s_loaded() -> float:
    """The writer at its own lowered priority (as the recorder runs it) while one spinning process per CPU
    competes at normal priority: it must still outpace the loop's 100 chunks a second, twice over."""
    import subprocess
    import sys

    from console.record.recorder import _lower_priority

    spinners = [
        subprocess.Popen([sys.executable, "-c", SPINNER.format(limit=SPIN_LIMIT_S)])
        for _ in range(os.cpu_count() or 1)
    ]
    result: list[float] = []
    try:
        time.sleep(0.5)  # the spinners are up

        def run() -> None:
            _lower_priority()
            result.append(writer_chunks_per_s())

        t = threading.Thread(target=run)
        t.start()
        t.join(SPIN_LIMIT_S)
    finally:
        for p in spinners:
            p.kill()
            p.wait()
    if not result:
        raise RuntimeError("the writer did not finish while the host was loaded")
    return result[0]


def _synthetic_recording(duration_s: float):
    """A recording of an operator only (targets; the rest of each row is at rest): what a re-run needs."""
    from console.record.reader import Recording
    from console.sim.liveconfig import default_config
    from console.sim.samples import WIDTH, offset
    from console.sim.world import World

    home = World().master.position_m.copy()
    n = round(duration_s / 1e-3)
    t = np.arange(1, n + 1) * 1e-3
    rows = np.zeros((n, WIDTH))
    rows[:, 0] = t
    rows[:, offset("target_position_m")] = home + np.stack(
        [0.01 * np.sin(2.0 * t), np.zeros(n), -0.06 * np.minimum(t / 1.0, 1.0)], axis=1
    )
    rows[:, offset("target_wxyz")] = (1.0, 0.0, 0.0, 0.0)
    rows[:, offset("gripper_cmd")] = 0.5
    config = {"sample_index": 0, "time_s": 0.0, "patch": None, "config": default_config().to_json()}
    return Recording(rows, [config], [], [])


@row("record: comparison throughput, 60 s recording", unit="pairs/s", op=">=", target=0.1, group="record")
def compare_pairs_per_s() -> float:
    """Controller-delay pairs re-run per second on a 60 s recording, on all cores.

    Two comparisons of the same pairs, on a short and a longer motion, give the fixed cost (worker start)
    and the cost per second of motion; the row is their sum for 60 s.
    """
    from console.record import compare

    workers = min(os.cpu_count() or 1, len(COMPARE_CONTROLLERS))
    elapsed = []
    for seconds in (0.1, COMPARE_MOTION_S):
        rec = _synthetic_recording(seconds)
        t0 = time.perf_counter()
        result = compare(rec, COMPARE_CONTROLLERS, [COMPARE_DELAY_MS], workers=workers)
        elapsed.append(time.perf_counter() - t0)
        failed = [r["error"] for r in result["runs"] if r["metrics"] is None]
        if failed:
            raise RuntimeError(failed[0])
    per_s = (elapsed[1] - elapsed[0]) / (COMPARE_MOTION_S - 0.1)
    return len(COMPARE_CONTROLLERS) / (elapsed[0] + per_s * (SCALE_TO_S - 0.1))


# a long recording --------------------------------------------------------------------------------------
#: The long-recording rows: a synthetic session this long, written by the real writer as the recorder
#: writes (10-row messages, a chunk every 0.5 s, link reports at 1 Hz), opened in a fresh process.
LONG_S = 20 * 60.0
#: A killed session's file: the same one cut this far into the file (inside a late chunk, no summary).
KILLED_FRACTION = 0.99
OPEN_SCRIPT = """
import json, resource, sys, time
import numpy as np
from console.record import ReplaySource, read_recording
from console.ui.replay import OVERVIEW_POINTS

def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB

base = peak_mb()
t0 = time.perf_counter()
rec = read_recording(sys.argv[1])
t1 = time.perf_counter()
index_mb = peak_mb() - base
source = ReplaySource(rec)
source.snapshot_at(source.duration_s / 2)
t2 = time.perf_counter()
source.series(OVERVIEW_POINTS)
t3 = time.perf_counter()
source.snapshot_at(source.duration_s / 3)  # a scrub into a chunk not decoded yet
t4 = time.perf_counter()
print(json.dumps({"index_s": t1 - t0, "snapshot_s": t2 - t1, "overview_s": t3 - t2, "open_s": t3 - t0,
                  "scrub_ms": 1e3 * (t4 - t3), "peak_mb": peak_mb() - base, "index_mb": index_mb, "n": rec.n,
                  "indexed_from": rec.source.index.indexed_from}))
"""


def write_session(path: Path, duration_s: float) -> None:
    """A moving session of ``duration_s`` through :class:`~console.record.writer.RecordingWriter`: every
    column follows a slow sine of its own (full-precision floats, as a moving operator's do), a config
    change half-way, an event every minute."""
    from console.record.writer import RecordingWriter
    from console.sim.liveconfig import default_config
    from console.sim.samples import WIDTH, offset

    rng = np.random.default_rng(0)
    base, freq_hz = rng.normal(size=WIDTH), rng.uniform(0.05, 2.0, size=WIDTH)
    config = default_config().to_json()
    n = round(duration_s / 1e-3)
    w = RecordingWriter(path, {"dt_s": "0.001"})
    w.write_config(0, 0.0, None, config, 0)
    for start in range(0, n, 10):
        t = np.arange(start + 1, start + 11) * 1e-3
        rows = base + 0.01 * np.sin(2 * np.pi * np.outer(t, freq_hz))
        rows[:, 0] = t
        rows[:, offset("mode_code")] = rows[:, offset("safety_active")] = 0.0
        ns = start * 1_000_000
        if start == n // 2:
            w.write_config(start, t[0], {"scale": 0.5}, {**config, "scale": 0.5}, ns)
        w.write_samples(rows, ns)
        if start % 60_000 == 30_000:
            event = {"time_s": t[0], "kind": "force_bound", "message": "synthetic", "severity": "warning"}
            w.write_event(start, event, ns)
        if start % 1000 == 0:
            w.write_link(
                start, t[0], {"status": "ok", "kind": "sim"}, {"rate_hz": 1000.0, "ticks": start}, ns
            )
        if start % 500 == 490:
            w.flush()
    w.close()


@functools.lru_cache(maxsize=1)
def _long_files() -> dict[str, Path]:
    """The long recording, closed and killed, written once per bench run (removed when it ends)."""
    import atexit
    import shutil

    directory = Path(tempfile.mkdtemp(prefix="console-bench-long-"))
    atexit.register(shutil.rmtree, directory, ignore_errors=True)
    closed, killed = directory / "closed.mcap", directory / "killed.mcap"
    write_session(closed, LONG_S)
    with open(closed, "rb") as src, open(killed, "wb") as dst:
        shutil.copyfileobj(src, dst, 16 * 1024 * 1024)
        dst.truncate(round(KILLED_FRACTION * closed.stat().st_size))
    return {"closed": closed, "killed": killed}


@functools.lru_cache(maxsize=2)
def _open_long(kind: str) -> dict:
    import json
    import subprocess
    import sys

    path = _long_files()[kind]
    out = subprocess.run([sys.executable, "-c", OPEN_SCRIPT, str(path)], capture_output=True, text=True,
                         timeout=600, check=False)  # fmt: skip
    if out.returncode != 0:
        raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "open failed")
    result = json.loads(out.stdout)
    expected = "summary" if kind == "closed" else "scan"
    if result["indexed_from"] != expected or result["n"] < 0.9 * LONG_S / 1e-3:
        raise RuntimeError(f"the {kind} recording read as {result}")
    return result


@row("record: open a 20-minute recording (index, snapshot, overview)", unit="s", op="<=", target=5.0,
     group="record")  # fmt: skip
def open_long_s() -> float:
    """Until the replay panel can show it: the file indexed, a snapshot half-way and the overview plot."""
    return _open_long("closed")["open_s"]


@row("record: open a killed 20-minute recording (no summary)", unit="s", op="<=", target=5.0, group="record")
def open_killed_s() -> float:
    """The same, for a file cut inside a late chunk (no summary: indexed by one sequential pass)."""
    return _open_long("killed")["open_s"]


@row("record: peak memory opening a 20-minute recording", unit="MB", op="<=", target=500.0, group="record")
def open_long_mb() -> float:
    """Growth of the opening process's peak resident memory over the open, snapshot and overview (the
    larger of the closed and the killed file)."""
    return max(_open_long(kind)["peak_mb"] for kind in ("closed", "killed"))


@row("record: scrub a 20-minute recording to a new place", unit="ms", op="<=", target=50.0, group="record")
def scrub_long_ms() -> float:
    """A snapshot in a chunk not decoded yet (decode it, rebuild the joints)."""
    return _open_long("closed")["scrub_ms"]
