"""Session recordings: the 1 kHz loop record in MCAP files, read back, replayed, re-run and compared.

- :class:`Recorder`: fed the loop's sample chunks (``LoopClient.add_sample_sink(recorder.sink)``), writes
  one MCAP file per session on its own thread; crash-safe to the last flushed chunk.
- :func:`read_recording` -> :class:`Recording`: every row, config change, event and link report, also from
  a file that was never closed; the rows are decoded chunk by chunk as they are asked for.
- :class:`ReplaySource`: the recording as snapshot dicts over replay time (what the browser console draws).
- :func:`compare`: the recorded operator motion re-run headless through controllers and delays, scored
  with the report's task metrics; :func:`format_table` and :func:`plot_comparison` show the result.

Pure data code: no viser, no FastAPI. The channel layout is in ``CHANNELS.md`` beside this file.
"""

from console.record.metrics import format_table, row_metrics
from console.record.plot import plot_comparison
from console.record.reader import Recording, RecordingError, read_recording
from console.record.recorder import FLUSH_PERIOD_S, Recorder
from console.record.replay import ReplaySource
from console.record.rerun import Motion, RunSpec, compare, operator_motion, rerun, run_one
from console.record.store import (
    BadRecordingId,
    RecordingBusy,
    UnknownRecording,
    delete,
    list_recordings,
    resolve,
)

__all__ = [
    "FLUSH_PERIOD_S",
    "BadRecordingId",
    "Motion",
    "Recorder",
    "Recording",
    "RecordingBusy",
    "RecordingError",
    "ReplaySource",
    "RunSpec",
    "UnknownRecording",
    "compare",
    "delete",
    "format_table",
    "list_recordings",
    "operator_motion",
    "plot_comparison",
    "read_recording",
    "rerun",
    "resolve",
    "row_metrics",
    "run_one",
]
