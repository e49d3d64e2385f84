"""Lazy reading: a window, a few rows or all of them read back from the chunks exactly as written.

Files are written by the console's own writer (:class:`~console.record.writer.RecordingWriter`) with
messages of uneven length, NaNs, and many small chunks, then read back closed cleanly (indexed from the
summary), killed (no summary: indexed by a sequential pass) and cut inside a chunk.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.record import Recording, RecordingError, ReplaySource, read_recording
from console.record import channels as ch
from console.record.chunks import ChunkRows
from console.record.rows import ArrayRows, RowCache
from console.record.writer import RecordingWriter
from console.sim.samples import WIDTH
from console.ui.replay import loading_text

#: Rows of the test file, in messages of 5 to 14 rows, a chunk every 6 messages (about 60 chunks).
ROWS = 3000
MESSAGES_PER_CHUNK = 6
CONFIG = {"controller": "pd", "gains": {}, "delay_ms": {"forward": 0, "backward": 0}}


def write_file(path, rows: np.ndarray, close: bool = True, bad_message_at: int | None = None) -> None:
    """``rows`` through the real writer, with a config change, events and link reports on the way;
    ``close=False`` leaves it as a killed session does (every chunk flushed, no summary, no footer).
    ``bad_message_at``: that samples message has a malformed column group."""
    rng = np.random.default_rng(1)
    w = RecordingWriter(path, {"dt_s": "0.001"})
    w.write_config(0, 0.0, None, CONFIG, 0)
    k = start = 0
    while start < len(rows):
        chunk = rows[start : start + int(rng.integers(5, 15))]
        if k == bad_message_at:
            message = json.loads(ch.encode_samples(chunk, start))
            message["slave_position_m"] = message["slave_position_m"][:-1]  # one row short
            w._add(ch.SAMPLES, json.dumps(message).encode(), start)
            w.rows_written += len(chunk)
        else:
            w.write_samples(chunk, start)
        if k % 17 == 3:
            w.write_event(start, {"time_s": start * 1e-3, "kind": "force_bound", "message": "x"}, start)
        if k % 10 == 0:
            w.write_link(start, start * 1e-3, {"status": "ok", "kind": "sim"}, {"ticks": start}, start)
        if k == 40:
            w.write_config(start, start * 1e-3, {"scale": 0.5}, {**CONFIG, "scale": 0.5}, start)
        start += len(chunk)
        k += 1
        if k % MESSAGES_PER_CHUNK == 0:
            w.flush()
    w.flush()
    if close:
        w.close()
    else:
        w.abort()


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The rows written, and the file closed, killed, and cut inside a chunk."""
    d = tmp_path_factory.mktemp("lazy")
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(ROWS, WIDTH)) * 10.0 ** rng.integers(-9, 3, size=(ROWS, WIDTH))
    rows[rng.random((ROWS, WIDTH)) < 0.01] = np.nan
    rows[:, 0] = np.arange(1, ROWS + 1) * 1e-3
    write_file(d / "closed.mcap", rows)
    write_file(d / "killed.mcap", rows, close=False)
    data = (d / "killed.mcap").read_bytes()
    (d / "cut.mcap").write_bytes(data[: len(data) * 3 // 5])
    return {"rows": rows, **{name: d / f"{name}.mcap" for name in ("closed", "killed", "cut")}}


@pytest.fixture(scope="module")
def opened(files):
    return {name: read_recording(files[name]) for name in ("closed", "killed", "cut")}


def test_each_kind_of_file_is_indexed_the_way_it_can_be(opened):
    closed, killed, cut = opened["closed"], opened["killed"], opened["cut"]
    assert isinstance(closed.source, ChunkRows) and closed.source.blocks > 40
    assert closed.source.index.indexed_from == "summary" and closed.complete and not closed.truncated
    assert killed.source.index.indexed_from == "scan" and not killed.complete and killed.n == ROWS
    assert "no footer" in killed.note
    assert cut.source.index.indexed_from == "scan" and cut.truncated and 0 < cut.n < ROWS
    for rec in opened.values():
        assert [c["patch"] for c in rec.configs] == [None, {"scale": 0.5}]
        assert rec.events and rec.link


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(["closed", "killed", "cut"]),
    a=st.integers(-10, ROWS + 10),
    b=st.integers(-10, ROWS + 10),
)
def test_any_window_reads_back_the_rows_written_to_the_bit(files, opened, kind, a, b):
    rec = opened[kind]
    lo, hi = min(a, b), max(a, b)
    expected = files["rows"][: rec.n][max(lo, 0) : max(hi, 0)]
    assert same_bits(rec.window(lo, hi), expected)


@settings(max_examples=30, deadline=None)
@given(kind=st.sampled_from(["closed", "killed", "cut"]), seed=st.integers(0, 2**32 - 1))
def test_rows_taken_anywhere_are_the_rows_written(files, opened, kind, seed):
    rec = opened[kind]
    indices = np.random.default_rng(seed).integers(0, rec.n, size=25)
    assert same_bits(rec.take(indices), files["rows"][indices])


@pytest.mark.parametrize("kind", ["closed", "killed", "cut"])
def test_all_rows_at_once_equal_the_windows_and_the_rows_written(files, kind):
    rec = read_recording(files[kind])  # a fresh one: rows decodes the whole file
    n = rec.n
    pieces = np.concatenate([rec.window(s, s + 997) for s in range(0, n, 997)])
    assert same_bits(rec.rows, files["rows"][:n]) and same_bits(pieces, rec.rows)
    assert same_bits(rec.window(10, 20), files["rows"][10:20])  # served from the array now


def test_the_cache_of_decoded_chunks_stays_within_its_bound(files):
    probe = read_recording(files["closed"])
    chunk_bytes = probe.source.block(1).nbytes
    bound = 3 * chunk_bytes + chunk_bytes // 2
    rec = read_recording(files["closed"], cache_bytes=bound)
    cache = rec.source.cache
    for start in list(range(0, ROWS, 123)) + list(range(ROWS - 1, 0, -377)):
        assert same_bits(rec.window(start, start + 80), files["rows"][start : start + 80])
        assert cache.nbytes <= bound and len(cache) <= 4
    assert len(cache) >= 3  # it does keep what fits
    nothing = read_recording(files["closed"], cache_bytes=0)
    assert same_bits(nothing.window(500, 1500), files["rows"][500:1500]) and len(nothing.source.cache) == 0


def test_the_cache_drops_the_least_recently_used_first():
    cache = RowCache(3 * 80)
    for key in "abc":
        cache.put(key, np.zeros(10))
    cache.get("a")
    cache.put("d", np.zeros(10))  # b is the oldest now
    assert cache.get("b") is None and all(cache.get(k) is not None for k in "acd")
    cache.put("huge", np.zeros(100))  # larger than the bound: handed back by its reader, never kept
    assert cache.get("huge") is None and cache.nbytes == 240
    with pytest.raises(ValueError, match="max_bytes"):
        RowCache(-1)


@pytest.mark.parametrize("kind", ["closed", "killed"])
def test_opening_reports_its_progress_through_the_file(files, kind):
    seen: list[float] = []
    read_recording(files[kind], progress=seen.append)
    assert len(seen) > 10 and seen == sorted(seen) and seen[-1] == 1.0 and 0.0 <= seen[0] < 0.2
    assert loading_text("a.mcap", 0.374) == "*opening a.mcap: 37 % indexed…*"


def test_bytes_read_lazily_and_a_callers_stream_whole(files):
    data = files["closed"].read_bytes()
    assert isinstance(read_recording(data).source, ChunkRows)
    with open(files["closed"], "rb") as f:
        rec = read_recording(f)
        assert not f.closed  # the caller's stream is the caller's
    assert isinstance(rec.source, ArrayRows) and same_bits(rec.window(100, 200), files["rows"][100:200])


def test_a_closed_recording_keeps_what_it_decoded_and_says_why_it_cannot_read_more(files):
    rec = read_recording(files["closed"])
    first = rec.window(0, 10)
    rec.close()
    rec.close()
    assert same_bits(rec.window(0, 10), first)  # the first chunk is in the cache
    with pytest.raises(RecordingError, match="cannot read the chunk at byte"):
        rec.window(ROWS - 10, ROWS)


# bad files -------------------------------------------------------------------------------------------
def test_a_malformed_message_is_a_clear_error_where_it_is_read(files, tmp_path):
    path = tmp_path / "bad.mcap"
    write_file(path, files["rows"], bad_message_at=200)
    rec = read_recording(path)  # the first chunks are fine: it opens
    assert same_bits(rec.window(0, 100), files["rows"][:100])
    with pytest.raises(RecordingError, match=r"column group 'slave_position_m' is malformed in messages? \d"):
        rec.window(0, ROWS)
    with pytest.raises(RecordingError, match="malformed"):
        _ = read_recording(path).rows


def test_a_malformed_first_message_refuses_the_file_at_once(files, tmp_path):
    path = tmp_path / "bad0.mcap"
    write_file(path, files["rows"], bad_message_at=0)
    with pytest.raises(RecordingError, match=rf"{path}: column group 'slave_position_m' is malformed"):
        read_recording(path)


def test_a_damaged_chunk_of_a_closed_file_ends_the_read_there(files):
    data = bytearray(files["closed"].read_bytes())
    rec = read_recording(files["closed"])
    middle = rec.source.index.block_offsets[rec.source.blocks // 2]
    data[middle + 200] ^= 0xFF  # inside the chunk's compressed data
    damaged = read_recording(bytes(data))
    assert damaged.source.index.indexed_from == "summary"
    assert damaged.truncated and not damaged.complete and "damaged chunk" in damaged.note
    assert 0 < damaged.n < ROWS and same_bits(damaged.rows, files["rows"][: damaged.n])


def test_a_damaged_summary_is_not_trusted(files):
    data = bytearray(files["closed"].read_bytes())
    data[-100] ^= 0xFF  # inside the summary section: its CRC no longer matches
    rec = read_recording(bytes(data))
    assert rec.source.index.indexed_from == "scan" and rec.n == ROWS
    assert same_bits(rec.rows, files["rows"])


# replay ---------------------------------------------------------------------------------------------
def test_replay_of_a_lazy_recording_gives_the_snapshots_of_one_in_memory(session):
    lazy_rec = read_recording(session.path)
    rows = read_recording(session.path).rows
    memory_rec = Recording(rows, lazy_rec.configs, lazy_rec.events, lazy_rec.link, lazy_rec.session)
    lazy, memory = ReplaySource(lazy_rec, name="s"), ReplaySource(memory_rec, name="s")
    assert isinstance(lazy_rec.source, ChunkRows)
    for i in (0, 1, 99, 100, 101, 249, 250, 333, len(rows) - 1, 10**6):
        a, b = lazy.snapshot(i), memory.snapshot(i)
        assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    for points in (7, 800):
        sa, sb = lazy.series(points), memory.series(points)
        assert sa.keys() == sb.keys() and all(same_bits(sa[k], sb[k]) for k in sa)
