"""Open a recording file by indexing its MCAP chunks; decode the rows of a chunk only when asked for them.

Opening (:func:`index_file`) finds every chunk of the file and, in each, the ``/loop/samples`` messages
and their row counts (read from the head of each message, not by decoding it), and keeps the small
channels (``/config``, ``/events``, ``/link``), the schemas, channels and session metadata. A file closed
cleanly is indexed from its MCAP summary (its chunk indexes, checked against the summary's CRC and
statistics); one without a usable summary (a killed session) by one sequential pass over its records, up
to its last whole chunk, exactly as far as a sequential MCAP read gets. Either way each chunk is
decompressed once (zstd, about 1 GB/s) and checked against its CRC, but no row is decoded.

:class:`ChunkRows` then serves the rows: a window or a handful of rows decodes only the chunks (or the
messages) they lie in, through :func:`console.record.rows.decode_rows`, and keeps the decoded chunks in a
:class:`~console.record.rows.RowCache` bounded in bytes.
"""

from __future__ import annotations

import io
import re
import struct
import threading
import weakref
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO, NamedTuple

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import MAGIC_SIZE, CRCValidationError, StreamReader, breakup_chunk, read_magic

from console.record import channels as ch
from console.record.rows import RecordingError, RowCache, decode_rows, loads, row_count
from console.sim.samples import WIDTH

#: A record claiming more than this is corruption, not data (a chunk holds ~0.5 s, under 1 MB).
RECORD_LIMIT_BYTES = 256 * 1024 * 1024
#: Decoded rows kept per open recording: about 4 minutes of a 1 kHz session (264 kB a 0.5 s chunk).
CACHE_BYTES = 128 * 1024 * 1024
#: Opcode, then the record's length: the head of every MCAP record.
RECORD_HEAD_BYTES = 9
#: Footer record (head, summary start, summary offset start, CRC) then the closing magic.
_FOOTER_BYTES = RECORD_HEAD_BYTES + 8 + 8 + 4
_RECORD_HEAD = struct.Struct("<BQ")
_CHANNEL_ID = struct.Struct("<H")
#: A message record's fields before its data: channel id, sequence, log time, publish time.
_MESSAGE_HEAD_BYTES = 2 + 4 + 8 + 8
#: The head of a ``/loop/samples`` message as the writer spells it (JSON without spaces, these keys first).
_SAMPLES_HEAD = re.compile(rb'\{"first_index":\d+,"n":(\d+)[,}]')

Progress = Callable[[float], None]


class FileBytes:
    """A recording's bytes, read by offset: a file kept open for later chunk reads, or bytes in memory.
    ``owned``: closed by :meth:`close` (a caller's own stream is left open)."""

    def __init__(self, stream: IO[bytes], owned: bool):
        self.stream = stream
        self.owned = owned
        self._lock = threading.Lock()
        stream.seek(0, io.SEEK_END)
        self.size = stream.tell()
        stream.seek(0)

    def read_at(self, offset: int, n: int) -> bytes:
        with self._lock:
            self.stream.seek(offset)
            data = self.stream.read(n)
        if len(data) != n:
            raise EndOfFile()
        return data

    def close(self) -> None:
        if self.owned:
            self.stream.close()


@dataclass
class FileIndex:
    """What opening a recording found: every record but the rows, and where the rows are.

    Rows live in *blocks*: a chunk record, or a message record outside any chunk. Block ``b`` starts at
    byte ``block_offsets[b]``, is ``block_lengths[b]`` bytes long and holds the samples messages numbered
    ``block_messages[b]`` onwards (in file order); message ``m`` holds ``message_rows[m]`` rows.
    """

    name: str
    size_bytes: int
    schemas: dict[int, str] = field(default_factory=dict)
    topics: dict[int, tuple[str, str, dict]] = field(default_factory=dict)  # id -> topic, schema, metadata
    session: dict[str, str] = field(default_factory=dict)
    configs: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    link: list[dict] = field(default_factory=list)
    header: bool = False
    complete: bool = False  # closed cleanly: summary and footer present
    truncated: bool = False
    note: str | None = None
    indexed_from: str = "scan"  # "summary" (the file's chunk indexes) or "scan" (one sequential pass)
    block_offsets: list[int] = field(default_factory=list)
    block_lengths: list[int] = field(default_factory=list)
    block_messages: list[int] = field(default_factory=list)
    message_rows: list[int] = field(default_factory=list)
    #: ``(offset, length)`` of every block holding ``/tactile`` messages (decoded when asked for).
    tactile_blocks: list[tuple[int, int]] = field(default_factory=list)
    messages: int = 0  # every message seen, on any channel

    # filling it ------------------------------------------------------------------------------------
    def add_records(self, offset: int, length: int, records: list[Record]) -> None:
        """The records of one block (a chunk's, or one message): the small channels decoded, the samples
        messages counted."""
        first = len(self.message_rows)
        small = {ch.CONFIG: self.configs, ch.EVENTS: self.events, ch.LINK: self.link}
        tactile_here = False
        for record in records:
            if not isinstance(record, Payload):
                self.add(record)
                continue
            self.messages += 1
            topic = self.topics.get(record.channel_id, ("",))[0]
            if topic == ch.SAMPLES:
                self.message_rows.append(self._rows_in(record.data))
            elif topic in small:
                small[topic].append(loads(record.data, topic, self.name))
            elif topic == ch.TACTILE and not tactile_here:
                tactile_here = True
                self.tactile_blocks.append((offset, length))
        if len(self.message_rows) > first:
            self.block_offsets.append(offset)
            self.block_lengths.append(length)
            self.block_messages.append(first)

    def _rows_in(self, data: memoryview) -> int:
        head = _SAMPLES_HEAD.match(data)
        n = int(head.group(1)) if head else 0
        return (
            n if n >= 1 else row_count(loads(data, ch.SAMPLES, self.name), len(self.message_rows), self.name)
        )

    def add(self, record: McapRecord) -> None:
        """A record other than a message or a chunk."""
        if isinstance(record, Channel):
            self.topics[record.id] = (
                record.topic,
                self.schemas.get(record.schema_id, ""),
                dict(record.metadata),
            )
        elif isinstance(record, Schema):
            self.schemas[record.id] = record.name
        elif isinstance(record, Metadata) and record.name == ch.SESSION_METADATA:
            self.session = dict(record.metadata)
        elif isinstance(record, Header):
            self.header = True

    def cut(self, exc: BaseException) -> None:
        """The read ended at ``exc``: everything before it stands, the file is not whole."""
        self.truncated, self.complete = True, False
        self.note = f"damaged end of file ({exc})" if isinstance(exc, InvalidMagic) else cut_note(exc)


def cut_note(exc: BaseException) -> str:
    if isinstance(exc, EndOfFile):  # nothing at all where the next field should be: no footer
        return "the file has no footer (the session was not closed cleanly): read up to its last whole chunk"
    text = str(exc) or type(exc).__name__
    return f"the file ends inside a record (not closed cleanly): read up to the last whole chunk [{text}]"


class Payload(NamedTuple):
    """A message's channel and data (a view into its chunk's bytes)."""

    channel_id: int
    data: memoryview


Record = Payload | Channel | Schema


def chunk_records(chunk: Chunk) -> list[Record]:
    """The messages, channels and schemas in a chunk, decompressed and checked against its CRC."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "":
        data = chunk.data
    else:  # the console writes zstd; lz4 and others are read by mcap's own reader
        return [
            _record(r)
            for r in breakup_chunk(chunk, validate_crc=True)
            if isinstance(r, Message | Channel | Schema)
        ]
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CRCValidationError(chunk.uncompressed_crc, zlib.crc32(data), chunk)
    return _walk(memoryview(data))


def _record(r: Message | Channel | Schema) -> Record:
    return Payload(r.channel_id, memoryview(r.data)) if isinstance(r, Message) else r


def _walk(data: memoryview) -> list[Record]:
    """The records of a decompressed chunk: a message's head is a fixed layout (channel id, sequence, log
    and publish times), read in place; channels and schemas are parsed by mcap."""
    out: list[Record] = []
    k, end = 0, len(data)
    while k < end:
        opcode, length = _RECORD_HEAD.unpack_from(data, k)
        body, k = k + RECORD_HEAD_BYTES, k + RECORD_HEAD_BYTES + length
        if k > end:
            raise EndOfFile()  # a record cut short inside the chunk
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEAD_BYTES:
                raise ValueError(f"a message record of {length} bytes, shorter than its head")
            out.append(Payload(_CHANNEL_ID.unpack_from(data, body)[0], data[body + _MESSAGE_HEAD_BYTES : k]))
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            stream = ReadDataStream(io.BytesIO(data[body:k]))
            out.append(Channel.read(stream) if opcode == Opcode.CHANNEL else Schema.read(stream))
    return out


def block_records(raw: bytes) -> list[Record]:
    """The records in one block's bytes (a chunk record, or a message record outside any chunk)."""
    data = ReadDataStream(io.BytesIO(raw))
    opcode, length = data.read1(), data.read8()
    if opcode == Opcode.CHUNK:
        return chunk_records(Chunk.read(data))
    if opcode == Opcode.MESSAGE:
        return [_record(Message.read(data, length))]
    raise ValueError(f"no chunk or message record here (opcode {opcode:#x})")


# opening -----------------------------------------------------------------------------------------------
def index_file(data: FileBytes, name: str, progress: Progress | None = None) -> FileIndex:
    """Index a recording: from its summary when it has a usable one, else by one sequential pass."""
    index = _from_summary(data, name, progress)
    if index is None:
        index = FileIndex(name, data.size)
        _scan(data, index, progress)
    if progress is not None:
        progress(1.0)
    return index


def _summary(data: FileBytes) -> list[McapRecord] | None:
    """The summary section's records, or None when the file has no intact one (no footer, a damaged end,
    a CRC that does not match)."""
    if data.size < MAGIC_SIZE + _FOOTER_BYTES + MAGIC_SIZE:
        return None
    tail = data.read_at(data.size - _FOOTER_BYTES - MAGIC_SIZE, _FOOTER_BYTES + MAGIC_SIZE)
    stream = ReadDataStream(io.BytesIO(tail))
    if stream.read1() != Opcode.FOOTER or stream.read8() != _FOOTER_BYTES - RECORD_HEAD_BYTES:
        return None
    footer = Footer.read(stream)
    read_magic(stream)
    end = data.size - MAGIC_SIZE - 4  # the CRC covers the summary and the footer up to the CRC itself
    if not 0 < footer.summary_start < end or end - footer.summary_start > RECORD_LIMIT_BYTES:
        return None
    section = data.read_at(footer.summary_start, data.size - footer.summary_start)
    if footer.summary_crc != 0 and zlib.crc32(section[: end - footer.summary_start]) != footer.summary_crc:
        return None
    records = [
        r
        for r in StreamReader(
            io.BytesIO(section), skip_magic=True, record_size_limit=RECORD_LIMIT_BYTES
        ).records
        if r is not None
    ]
    return records


def _from_summary(data: FileBytes, name: str, progress: Progress | None) -> FileIndex | None:
    """The index read through the summary's chunk indexes; None when the file has no usable summary or
    its messages are not all in the indexed chunks (then a sequential pass reads it)."""
    try:
        records = _summary(data)
        found = None if records is None else _summary_index(data, name, records)
    except Exception:  # a footer or summary that does not parse: not usable
        return None
    if found is None:
        return None
    index, chunks, stats = found
    for c in chunks:
        try:
            if c.chunk_length > RECORD_LIMIT_BYTES:
                raise RecordLengthLimitExceeded(Opcode.CHUNK, c.chunk_length, RECORD_LIMIT_BYTES)
            raw = data.read_at(c.chunk_start_offset, c.chunk_length)
            index.add_records(c.chunk_start_offset, c.chunk_length, block_records(raw))
        except RecordingError:
            raise
        except Exception as exc:  # a damaged chunk: read up to it, as a sequential read would
            index.truncated = True
            index.note = f"a damaged chunk at byte {c.chunk_start_offset}: read up to it [{exc}]"
            break
        if progress is not None:
            progress((c.chunk_start_offset + c.chunk_length) / data.size)
    if not index.truncated and index.messages != stats.message_count:
        return None  # messages outside the chunks: only a sequential pass finds them all
    index.complete = not index.truncated
    return index


def _summary_index(
    data: FileBytes, name: str, records: list[McapRecord]
) -> tuple[FileIndex, list[ChunkIndex], Statistics] | None:
    """An index holding the summary's schemas, channels and session metadata, with the chunk indexes and
    statistics to read the chunks by; None when the summary has no chunk indexes for every chunk."""
    chunks = sorted((r for r in records if isinstance(r, ChunkIndex)), key=lambda c: c.chunk_start_offset)
    stats = next((r for r in records if isinstance(r, Statistics)), None)
    if stats is None or not chunks or stats.chunk_count != len(chunks):
        return None
    index = FileIndex(name, data.size, indexed_from="summary")
    head = ReadDataStream(io.BytesIO(data.read_at(MAGIC_SIZE, RECORD_HEAD_BYTES)))
    index.header = head.read1() == Opcode.HEADER
    for r in sorted(records, key=lambda r: not isinstance(r, Schema)):  # schemas before their channels
        if isinstance(r, Schema | Channel):
            index.add(r)
        elif isinstance(r, MetadataIndex) and r.name == ch.SESSION_METADATA:
            index.add(_record_at(data, r.offset, r.length))
    return index, chunks, stats


def _record_at(data: FileBytes, offset: int, length: int) -> McapRecord:
    raw = data.read_at(offset, length)
    stream = ReadDataStream(io.BytesIO(raw))
    opcode, _ = stream.read1(), stream.read8()
    if opcode != Opcode.METADATA:
        raise ValueError(f"no metadata record at byte {offset}")
    return Metadata.read(stream)


def _scan(data: FileBytes, index: FileIndex, progress: Progress | None) -> None:
    """One sequential pass over the file's records, chunk by chunk, up to the end or the first record that
    is cut short or damaged (the data section's CRC is checked as a sequential MCAP read does)."""
    data.stream.seek(0)
    stream = ReadDataStream(data.stream, calculate_crc=True)
    try:
        read_magic(stream)
        while True:
            before = stream.checksum()
            offset = stream.count
            opcode, length = stream.read1(), stream.read8()
            if length > RECORD_LIMIT_BYTES:
                raise RecordLengthLimitExceeded(opcode, length, RECORD_LIMIT_BYTES)
            body = stream.count
            _scan_record(stream, index, opcode, (offset, length, before))
            padding = length - (stream.count - body)
            if padding > 0:
                stream.read(padding)
            if opcode == Opcode.FOOTER:
                read_magic(stream)
                index.complete = True
                return
            if progress is not None and opcode == Opcode.CHUNK:
                progress(stream.count / max(data.size, 1))
    except RecordingError:
        raise
    except Exception as exc:
        # A record cut short shows up as whatever its parser trips on: EndOfFile, struct.error (a cut
        # length), zstandard's ZstdError or a CRC error (a cut chunk), InvalidMagic (a damaged end).
        index.cut(exc)


def _scan_record(stream: ReadDataStream, index: FileIndex, opcode: int, where: tuple[int, int, int]) -> None:
    offset, length, crc_before = where
    if opcode == Opcode.CHUNK:
        index.add_records(offset, RECORD_HEAD_BYTES + length, chunk_records(Chunk.read(stream)))
    elif opcode == Opcode.MESSAGE:
        index.add_records(offset, RECORD_HEAD_BYTES + length, [_record(Message.read(stream, length))])
    elif opcode == Opcode.CHANNEL:
        index.add(Channel.read(stream))
    elif opcode == Opcode.SCHEMA:
        index.add(Schema.read(stream))
    elif opcode == Opcode.METADATA:
        index.add(Metadata.read(stream))
    elif opcode == Opcode.HEADER:
        index.add(Header.read(stream))
    elif opcode == Opcode.DATA_END:
        end = DataEnd.read(stream)
        if end.data_section_crc not in (0, crc_before):
            raise CRCValidationError(end.data_section_crc, crc_before, end)
    elif opcode == Opcode.FOOTER:
        Footer.read(stream)
    else:  # indexes, statistics, attachments: not needed to read the file
        stream.read(length)


# reading rows ------------------------------------------------------------------------------------------
class ChunkRows:
    """The rows of an indexed recording file, decoded on demand (a :class:`~console.record.rows.RowSource`).

    A window decodes the blocks it spans and keeps them in :attr:`cache`; :meth:`take` (a few rows spread
    over the file, as for an overview) decodes only the messages holding them; :meth:`array` decodes every
    block once into one array and keeps it. Thread-safe; :meth:`close` closes the file.
    """

    def __init__(
        self,
        data: FileBytes,
        index: FileIndex,
        groups: tuple[tuple[str, int], ...],
        cache_bytes: int = CACHE_BYTES,
    ):
        self.index = index
        self.groups = groups
        self.cache = RowCache(cache_bytes)
        self._data = data
        self._finalizer = weakref.finalize(self, data.close)
        self._ids = frozenset(i for i, t in index.topics.items() if t[0] == ch.SAMPLES)
        rows = np.asarray(index.message_rows, dtype=np.int64)
        self._message_first = np.concatenate([[0], np.cumsum(rows)])  # first row of every message, then n
        self._block_message = np.asarray([*index.block_messages, len(rows)], dtype=np.int64)
        self._block_first = self._message_first[self._block_message]  # first row of every block, then n
        self._all: np.ndarray | None = None
        self._lock = threading.Lock()

    @property
    def n(self) -> int:
        return int(self._message_first[-1])

    @property
    def blocks(self) -> int:
        return len(self._block_message) - 1

    def close(self) -> None:
        self._finalizer()

    # the RowSource interface -----------------------------------------------------------------------
    def window(self, start: int, stop: int) -> np.ndarray:
        start, stop = min(max(start, 0), self.n), min(max(stop, 0), self.n)
        if self._all is not None:
            return self._all[start:stop].copy()
        if stop <= start:
            return np.empty((0, WIDTH))
        first = int(np.searchsorted(self._block_first, start, side="right")) - 1
        last = int(np.searchsorted(self._block_first, stop - 1, side="right")) - 1
        parts = []
        for b in range(first, last + 1):
            rows, b0 = self.block(b), int(self._block_first[b])
            parts.append(rows[max(start - b0, 0) : stop - b0])
        return np.concatenate(parts) if len(parts) > 1 else parts[0].copy()

    def take(self, indices: np.ndarray) -> np.ndarray:
        indices = np.asarray(indices, dtype=np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= self.n):
            raise IndexError(f"row indices must lie in [0, {self.n})")
        if self._all is not None:
            return self._all[indices]
        out = np.empty((len(indices), WIDTH))
        messages = np.searchsorted(self._message_first, indices, side="right") - 1
        blocks = np.searchsorted(self._block_message, messages, side="right") - 1
        for b in np.unique(blocks):
            here = np.flatnonzero(blocks == b)
            wanted = np.unique(messages[here])
            rows = self.cache.get(int(b))
            if rows is None and 2 * len(wanted) >= self._block_message[b + 1] - self._block_message[b]:
                rows = self.block(int(b))  # most of the block: decode it whole, and keep it
            if rows is not None:
                out[here] = rows[indices[here] - self._block_first[b]]
                continue
            payloads = self._payloads(int(b))
            for m in wanted:
                rows = self._decode([payloads[int(m - self._block_message[b])]], int(m))
                at = here[messages[here] == m]
                out[at] = rows[indices[at] - self._message_first[m]]
        return out

    def array(self) -> np.ndarray:
        with self._lock:
            if self._all is None:
                out = np.empty((self.n, WIDTH))
                for b in range(self.blocks):
                    rows = self.cache.get(b)
                    out[self._block_first[b] : self._block_first[b + 1]] = (
                        rows if rows is not None else self._block_rows(b)
                    )
                self._all = out
                self.cache.clear()  # every row is in the array now
            return self._all

    def tactile_messages(self) -> list:
        """Every ``/tactile`` message, decoded, in file order (read from the blocks that hold them)."""
        ids = frozenset(i for i, t in self.index.topics.items() if t[0] == ch.TACTILE)
        out = []
        for offset, length in self.index.tactile_blocks:
            records = self._records_at(offset, length)
            out += [loads(r.data, ch.TACTILE, self.index.name) for r in records
                    if isinstance(r, Payload) and r.channel_id in ids]  # fmt: skip
        return out

    # blocks ----------------------------------------------------------------------------------------
    def block(self, b: int) -> np.ndarray:
        """The rows of block ``b``, from the cache or decoded (and cached)."""
        rows = self.cache.get(b)
        if rows is None:
            rows = self._block_rows(b)
            self.cache.put(b, rows)
        return rows

    def _block_rows(self, b: int) -> np.ndarray:
        return self._decode(self._payloads(b), int(self._block_message[b]))

    def _records_at(self, offset: int, length: int) -> list:
        """The records of the chunk at ``offset``, read again from the file (RecordingError if it changed
        or went away since it was indexed)."""
        try:
            return block_records(self._data.read_at(offset, length))
        except Exception as exc:
            raise RecordingError(
                f"{self.index.name}: cannot read the chunk at byte {offset} again ({exc})"
            ) from None

    def _payloads(self, b: int) -> list[memoryview]:
        """The samples messages' bytes in block ``b``."""
        offset, length = self.index.block_offsets[b], self.index.block_lengths[b]
        records = self._records_at(offset, length)
        payloads = [r.data for r in records if isinstance(r, Payload) and r.channel_id in self._ids]
        if len(payloads) != self._block_message[b + 1] - self._block_message[b]:
            raise RecordingError(f"{self.index.name}: the chunk at byte {offset} changed since it was opened")
        return payloads

    def _decode(self, payloads: list[memoryview], first: int) -> np.ndarray:
        """Rows of ``payloads``, the samples messages numbered ``first`` onwards."""
        name = self.index.name
        rows = decode_rows([loads(p, ch.SAMPLES, name) for p in payloads], self.groups, name, first)
        expected = int(self._message_first[first + len(payloads)] - self._message_first[first])
        if len(rows) != expected:
            raise RecordingError(f"{name}: {ch.SAMPLES} messages {first}-{first + len(payloads) - 1} "
                                 f"hold {len(rows)} rows, their heads say {expected}")  # fmt: skip
        return rows
