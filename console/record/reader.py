"""Read a console recording back: every row, config change, event and link report, in order.

The file is read sequentially (MCAP's stream reader), never through its summary, so a session that was
killed (no summary, no footer, a half-written last chunk) reads back up to its last complete chunk; the
cut is reported in :attr:`Recording.truncated` and :attr:`Recording.note`. Rows come back in the current
layout of :mod:`console.sim.samples`: a column group the file does not have is NaN (and named in
:attr:`Recording.missing`), a group only the file has is ignored.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader

from console.config import LOOP_DT_S
from console.record import channels as ch
from console.sim.samples import GROUPS, WIDTH, offset

_MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
#: A record claiming more than this is corruption, not data (a chunk holds ~1 s, about 1 MB).
RECORD_LIMIT_BYTES = 256 * 1024 * 1024


class RecordingError(ValueError):
    """The file is not a readable console recording; the message says why."""


@dataclass
class Recording:
    """A recorded session. ``rows`` is ``(n, WIDTH)`` in the layout of :mod:`console.sim.samples`."""

    rows: np.ndarray
    configs: list[dict]  # {"sample_index", "time_s", "patch", "config"}; the first is the initial config
    events: list[dict]  # console.Event messages, each with its sample_index
    link: list[dict]  # console.Link messages
    session: dict[str, str] = field(default_factory=dict)
    groups: tuple[tuple[str, int], ...] = GROUPS  # the file's own layout
    missing: tuple[str, ...] = ()
    truncated: bool = False
    complete: bool = False  # closed cleanly: summary and footer present
    note: str | None = None
    path: Path | None = None
    dt_s: float = LOOP_DT_S

    @property
    def n(self) -> int:
        return len(self.rows)

    @property
    def duration_s(self) -> float:
        return self.n * self.dt_s

    def column(self, group: str) -> np.ndarray:
        block = self.rows[:, offset(group)]
        return block[:, 0] if block.shape[1] == 1 else block

    def head(self, n: int) -> Recording:
        """The first ``n`` rows with the configs, events and link reports that belong to them."""
        n = max(0, min(int(n), self.n))
        keep = [c for c in self.configs if c["sample_index"] < n] or self.configs[:1]
        return Recording(
            self.rows[:n], keep, [e for e in self.events if e.get("sample_index", 0) < n],
            [m for m in self.link if m.get("sample_index", 0) < n], self.session, self.groups, self.missing,
            self.truncated, self.complete, self.note, self.path, self.dt_s,
        )  # fmt: skip

    def config_index(self) -> np.ndarray:
        """For every row, the index into :attr:`configs` of the config in force."""
        starts = np.array([c["sample_index"] for c in self.configs])
        return np.maximum(np.searchsorted(starts, np.arange(self.n), side="right") - 1, 0)

    def config_at(self, sample_index: int) -> dict:
        starts = [c["sample_index"] for c in self.configs]
        i = max(int(np.searchsorted(starts, sample_index, side="right")) - 1, 0)
        return self.configs[i]["config"]


def _open(source) -> tuple[IO[bytes], Path | None, bool]:
    if isinstance(source, bytes | bytearray | memoryview):
        return io.BytesIO(bytes(source)), None, True
    if isinstance(source, str | Path):
        path = Path(source)
        try:
            return open(path, "rb"), path, True  # closed by read_recording
        except FileNotFoundError:
            raise RecordingError(f"{path}: no such file") from None
        except IsADirectoryError:
            raise RecordingError(f"{path}: is a directory, not a recording") from None
        except OSError as exc:
            raise RecordingError(f"{path}: cannot open: {exc.strerror or exc}") from None
    return source, None, False


def read_recording(source: str | Path | bytes | IO[bytes]) -> Recording:
    """Read a recording from a path, bytes or a binary stream; raises :class:`RecordingError`."""
    stream, path, owned = _open(source)
    name = str(path) if path is not None else "recording"
    try:
        return _read(stream, path, name)
    finally:
        if owned:
            stream.close()


def _read(stream: IO[bytes], path: Path | None, name: str) -> Recording:
    head = stream.read(MAGIC_SIZE)
    if len(head) < MAGIC_SIZE or head != _MAGIC:
        what = "empty" if not head else "not an MCAP file (no MCAP magic at the start)"
        raise RecordingError(f"{name}: {what}")
    stream.seek(0)
    records = StreamReader(stream, validate_crcs=True, record_size_limit=RECORD_LIMIT_BYTES).records
    schemas: dict[int, str] = {}
    topics: dict[int, tuple[str, str, dict]] = {}
    session: dict[str, str] = {}
    samples: list[dict] = []
    configs: list[dict] = []
    events: list[dict] = []
    link: list[dict] = []
    by_topic = {ch.CONFIG: configs, ch.EVENTS: events, ch.LINK: link}
    complete = False
    truncated, note = False, None
    header = None
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except InvalidMagic as exc:  # a bad closing magic: the footer itself is damaged
            truncated, note, complete = True, f"damaged end of file ({exc})", False
            break
        except Exception as exc:
            # A record cut short shows up as whatever its parser trips on: McapError (end of file),
            # struct.error (a cut length), zstandard's ZstdError or a CRC error (a cut chunk).
            # A footer read before the cut (only the closing magic missing) does not make the file whole.
            truncated, note, complete = True, _cut_note(exc), False
            break
        if isinstance(record, Message):
            topic = topics.get(record.channel_id, ("",))[0]
            if topic == ch.SAMPLES:
                samples.append(_loads(record.data, topic, name))
            elif topic in by_topic:
                by_topic[topic].append(_loads(record.data, topic, name))
        elif isinstance(record, Channel):
            topics[record.id] = (record.topic, schemas.get(record.schema_id, ""), dict(record.metadata))
        elif isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Metadata) and record.name == ch.SESSION_METADATA:
            session = dict(record.metadata)
        elif isinstance(record, Header):
            header = record
        elif isinstance(record, Footer):
            complete = True
    if header is None:
        raise RecordingError(f"{name}: an MCAP file cut off before its header")
    sample_channels = [t for t in topics.values() if t[0] == ch.SAMPLES]
    if not sample_channels:
        found = ", ".join(sorted({t[0] for t in topics.values()})) or "none"
        cut = " (the file is cut off early)" if truncated else ""
        raise RecordingError(
            f"{name}: not a console recording: no {ch.SAMPLES} channel (channels: {found}){cut}"
        )
    _, schema_name, metadata = sample_channels[0]
    if schema_name != ch.samples_schema()["title"]:
        raise RecordingError(f"{name}: {ch.SAMPLES} has schema {schema_name!r}, not console.LoopSamples")
    try:
        groups = ch.parse_groups(metadata.get("groups") or session.get("groups") or ch.groups_text())
    except ValueError as exc:
        raise RecordingError(f"{name}: {exc}") from None
    rows, missing = _rows(samples, groups, name)
    configs.sort(key=lambda c: c.get("sample_index", 0))
    if not configs:
        from console.sim.liveconfig import default_config

        configs = [{"sample_index": 0, "time_s": 0.0, "patch": None, "config": default_config().to_json()}]
        note = (note + "; " if note else "") + "no /config message: assuming the default config"
    dt = float(session.get("dt_s", LOOP_DT_S))
    return Recording(
        rows, configs, events, link, session, groups, missing, truncated, complete, note, path, dt
    )


def _cut_note(exc: BaseException) -> str:
    if isinstance(exc, EndOfFile):  # nothing at all where the next field should be: no footer
        return "the file has no footer (the session was not closed cleanly): read up to its last whole chunk"
    text = str(exc) or type(exc).__name__
    return f"the file ends inside a record (not closed cleanly): read up to the last whole chunk [{text}]"


def _loads(data: bytes, topic: str, name: str) -> Any:
    try:
        return json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecordingError(f"{name}: a {topic} message is not valid JSON ({exc})") from None


def _rows(samples: list[dict], groups, name: str) -> tuple[np.ndarray, tuple[str, ...]]:
    """Stack the chunk messages into rows of the current layout."""
    counts = []
    for k, m in enumerate(samples):
        n = m.get("n") if isinstance(m, dict) else None
        if not isinstance(n, int) or n < 1:
            raise RecordingError(f"{name}: {ch.SAMPLES} message {k} has no row count")
        counts.append(n)
    total = sum(counts)
    rows = np.full((total, WIDTH), np.nan)
    file_width = dict(groups)
    missing = []
    for group, width in GROUPS:
        if file_width.get(group) != width:
            missing.append(group)
            continue
        try:
            parts = [m[group] for m in samples]
            if any(len(p) != n for p, n in zip(parts, counts, strict=True)):
                raise ValueError("row counts differ")
            block = np.array(list(chain.from_iterable(parts)), dtype=float)  # null -> NaN
            rows[:, offset(group)] = block.reshape(total, width)
        except (KeyError, TypeError, ValueError) as exc:
            raise RecordingError(f"{name}: column group {group!r} is malformed ({exc})") from None
    return rows, tuple(missing)
