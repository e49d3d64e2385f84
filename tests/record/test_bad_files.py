"""Bad files and bad places: a clear error each, and a recorder that cannot write never stops the loop."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from mcap.writer import Writer

from console.cli import main
from console.record import Recorder, RecordingError, read_recording
from console.sim.samples import WIDTH


def foreign_mcap(path, topic="/camera/info", schema_name="foo.Info") -> None:
    """A valid MCAP file of someone else's (JSON messages on a topic the console does not write)."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(schema_name, "jsonschema", b'{"type": "object"}')
        cid = w.register_channel(topic, "json", sid)
        w.add_message(cid, 1, json.dumps({"n": 1}).encode(), 1)
        w.finish()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "empty"),
        (b"time_s,force_n\n0.0,1.0\n", "not an MCAP file"),
        (b"\x89MCAP0\r\n", "cut off before its header"),
    ],
)
def test_not_mcap_files_are_named_as_such(tmp_path, content, message):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=message) as exc:
        read_recording(path)
    assert str(path) in str(exc.value)


def test_a_foreign_mcap_file_is_not_a_console_recording(tmp_path):
    foreign_mcap(tmp_path / "other.mcap")
    with pytest.raises(
        RecordingError, match=r"not a console recording: no /loop/samples channel.*/camera/info"
    ):
        read_recording(tmp_path / "other.mcap")


def test_a_samples_channel_of_another_schema_is_refused(tmp_path):
    foreign_mcap(tmp_path / "other.mcap", topic="/loop/samples", schema_name="their.Samples")
    with pytest.raises(RecordingError, match=r"not console\.LoopSamples"):
        read_recording(tmp_path / "other.mcap")


def test_missing_files_and_directories(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "nope.mcap")
    with pytest.raises(RecordingError, match="is a directory"):
        read_recording(tmp_path)


def test_truncated_recording_reads_with_a_note(session):
    data = session.path.read_bytes()
    rec = read_recording(data[: len(data) * 2 // 3])
    assert rec.truncated and not rec.complete and "not closed cleanly" in rec.note
    assert 0 < rec.n < len(session.rows)


@pytest.mark.parametrize("kind", ["not-mcap", "foreign", "missing"])
def test_cli_bad_recordings_exit_2(tmp_path, capsys, kind):
    path = tmp_path / "bad.mcap"
    if kind == "not-mcap":
        path.write_text("hello")
    elif kind == "foreign":
        foreign_mcap(path)
    assert main(["compare", str(path), "--controllers", "pd"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err


# the recorder's own failures ---------------------------------------------------------------------------
def _chunk(start: int) -> dict:
    rows = np.zeros((10, WIDTH))
    rows[:, 0] = (np.arange(10) + start + 1) * 1e-3
    return {"rows": rows, "events": [], "config_changes": []}


def test_an_unwritable_directory_is_a_clear_error_not_a_crash(tmp_path):
    blocker = tmp_path / "recordings"
    blocker.write_text("a file where the directory should be")
    r = Recorder(blocker, config={}).start()
    assert r.error is not None and str(blocker) in r.error and not r.active
    for k in range(5):
        r.sink(_chunk(10 * k))  # the loop's reader thread keeps calling: nothing raises, nothing blocks
    r.close()
    assert r.dropped_rows == 50 and r.status()["error"] == r.error


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_stops_recording_with_the_reason():
    r = Recorder(path="/dev/full", config={}).start()  # every write fails with ENOSPC
    for k in range(20):
        r.sink(_chunk(10 * k))
    r.close()
    assert r.error is not None and "No space left on device" in r.error
    assert not r.active


def test_closing_twice_and_sinking_after_close_are_harmless(tmp_path):
    r = Recorder(path=tmp_path / "a.mcap", config={}).start()
    r.sink(_chunk(0))
    r.close()
    r.close()
    r.sink(_chunk(10))
    assert read_recording(tmp_path / "a.mcap").n == 10


def test_odd_event_values_and_a_missing_snapshot_do_not_stop_recording(tmp_path):
    def no_snapshot():
        raise RuntimeError("the loop has not published a snapshot yet")

    r = Recorder(path=tmp_path / "odd.mcap", config={}, snapshot=no_snapshot).start()
    chunk = _chunk(0)
    chunk["events"] = [{"time_s": 0.001, "kind": "estop", "message": "x", "values": {"obj": object()},
                        "severity": "critical"}]  # fmt: skip
    r.sink(chunk)
    r.close()
    assert r.error is None
    rec = read_recording(tmp_path / "odd.mcap")
    assert rec.n == 10 and rec.events[0]["values"]["obj"].startswith("<object")
