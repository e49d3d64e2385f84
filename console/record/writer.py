"""One recording file: an MCAP stream with the console's channels, written message by message.

MCAP groups messages in compressed chunks; a chunk reaches the file only when it is finished. The owner
calls :meth:`RecordingWriter.flush` at least every :data:`~console.record.recorder.FLUSH_PERIOD_S`, which
ends the chunk and hands it to the operating system: a process killed afterwards (even by SIGKILL) leaves
every flushed chunk on disk, and the sequential reader recovers a file that never got its summary.
:meth:`close` writes the summary and footer, so a cleanly stopped session is an indexed MCAP file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import IO

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from console.record import channels as ch
from console.record import tactile
from console.sim.samples import GROUPS, offset

#: Chunks end on flush, not on size: make the size bound loose enough never to cut a flush period short
#: (1 s of samples is ~1.2 MB of JSON before compression).
CHUNK_SIZE_BYTES = 8 * 1024 * 1024


class RecordingWriter:
    """Write one session to ``output`` (a path or a binary stream). Not thread-safe: one writer thread.

    ``groups`` is the row layout written (default: the loop's own, :data:`console.sim.samples.GROUPS`); the
    rows handed to :meth:`write_samples` are laid out as it says.
    """

    def __init__(
        self,
        output: str | Path | IO[bytes],
        session: dict[str, str] | None = None,
        groups: tuple[tuple[str, int], ...] = GROUPS,
    ):
        if isinstance(output, str | Path):
            self._file: IO[bytes] = open(output, "wb")  # closed in close() or abort()
            self.path: Path | None = Path(output)
        else:
            self._file, self.path = output, None
        self.groups = tuple(groups)
        self._mcap = Writer(self._file, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
        self._mcap.start(profile=ch.PROFILE, library="telesurgery-console")
        meta = {"groups": ch.groups_text(self.groups), **(session or {})}
        self._mcap.add_metadata(ch.SESSION_METADATA, {k: str(v) for k, v in meta.items()})
        self._channels: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic, schema in ch.schemas(self.groups).items():
            title = schema["title"]
            if title not in schema_ids:
                data = json.dumps(schema, separators=(",", ":")).encode()
                schema_ids[title] = self._mcap.register_schema(title, SchemaEncoding.JSONSchema, data)
            metadata = {"groups": meta["groups"]} if topic == ch.SAMPLES else {}
            self._channels[topic] = self._mcap.register_channel(
                topic, MessageEncoding.JSON, schema_ids[title], metadata
            )
        self.rows_written = 0
        self.messages_written = 0
        self._closed = False

    # messages ---------------------------------------------------------------------------------------
    def _add(self, topic: str, data: bytes, log_time_ns: int) -> None:
        self._mcap.add_message(self._channels[topic], log_time_ns, data, log_time_ns, self.messages_written)
        self.messages_written += 1

    def write_samples(self, rows: np.ndarray, log_time_ns: int) -> int:
        """Append rows ``(n, WIDTH)``; returns the index of their first row in the recording."""
        first = self.rows_written
        self._add(ch.SAMPLES, ch.encode_samples(rows, first, self.groups), log_time_ns)
        self.rows_written += len(rows)
        last = rows[-1]
        for topic, frame, p, q in (
            (ch.MASTER_POSE, ch.MASTER_FRAME, "master_position_m", "master_wxyz"),
            (ch.SLAVE_POSE, ch.SLAVE_FRAME, "slave_position_m", "slave_wxyz"),
        ):
            pose = np.concatenate([last[offset(p)], last[offset(q)]])
            if np.isfinite(pose).all():  # the Foxglove schema has no room for null
                self._add(topic, ch.encode_pose(log_time_ns, frame, pose[:3], pose[3:]), log_time_ns)
        return first

    def write_tactile(self, sample_index: int, chunk: dict, log_time_ns: int) -> None:
        """Taxel frames the master received (a drained chunk's ``tactile``); the ``/tactile`` channel is
        registered with its first frames, so a session without palpation has none."""
        if tactile.TOPIC not in self._channels:
            data = json.dumps(tactile.SCHEMA, separators=(",", ":")).encode()
            schema = self._mcap.register_schema(tactile.TITLE, SchemaEncoding.JSONSchema, data)
            self._channels[tactile.TOPIC] = self._mcap.register_channel(
                tactile.TOPIC, MessageEncoding.JSON, schema, {}
            )
        self._add(tactile.TOPIC, tactile.encode(sample_index, chunk), log_time_ns)

    def write_config(self, sample_index: int, time_s: float, patch, config: dict, log_time_ns: int) -> None:
        self._add(ch.CONFIG, ch.encode_config(sample_index, time_s, patch, config), log_time_ns)

    def write_event(self, sample_index: int, event: dict, log_time_ns: int) -> None:
        self._add(ch.EVENTS, ch.encode_event(sample_index, event), log_time_ns)

    def write_link(self, sample_index: int, time_s: float, link: dict, loop: dict, log_time_ns: int) -> None:
        self._add(ch.LINK, ch.encode_link(sample_index, time_s, link, loop), log_time_ns)

    # durability -------------------------------------------------------------------------------------
    def flush(self, fsync: bool = False) -> None:
        """End the open chunk and hand it to the OS (``fsync``: to the disk, for power loss too)."""
        self._mcap.flush()
        if fsync:
            os.fsync(self._file.fileno())

    @property
    def bytes_written(self) -> int:
        return self._file.tell()

    def close(self) -> None:
        """Write the summary (indexes, statistics) and the footer, then close the file."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        finally:
            if self.path is not None:
                self._file.close()

    def abort(self) -> None:
        """Close the file without a summary (after a write error: the summary would fail too)."""
        if self._closed:
            return
        self._closed = True
        if self.path is not None:
            try:
                self._file.close()
            except OSError:
                pass
