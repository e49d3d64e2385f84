"""Read a console recording back: its rows, config changes, events and link reports, in order.

Opening a file indexes its chunks (:mod:`console.record.chunks`) and keeps everything but the rows; the
rows are decoded when asked for: :meth:`Recording.window`, :meth:`Recording.row` and :meth:`Recording.take`
decode only the chunks (or messages) they need, so a long recording opens in seconds and in little memory,
and :attr:`Recording.rows` decodes all of them once, on first use, into one ``(n, WIDTH)`` array.

A file closed cleanly is indexed from its summary; one that never got it (a killed session: no summary,
no footer, a half-written last chunk) is read sequentially up to its last complete chunk, and the cut is
reported in :attr:`Recording.truncated` and :attr:`Recording.note`. Rows come back in the current layout
of :mod:`console.sim.samples`: a column group the file does not have is NaN (and named in
:attr:`Recording.missing`), a group only the file has is ignored.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from console.config import LOOP_DT_S
from console.record import channels as ch
from console.record import tactile as tac
from console.record.chunks import (
    CACHE_BYTES,
    MAGIC_SIZE,
    RECORD_LIMIT_BYTES,
    ChunkRows,
    FileBytes,
    Progress,
    index_file,
)
from console.record.rows import ArrayRows, RecordingError, RowSource, missing_groups
from console.sim.samples import GROUPS, offset

__all__ = ["CACHE_BYTES", "RECORD_LIMIT_BYTES", "Recording", "RecordingError", "read_recording"]

_MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))


@dataclass
class Recording:
    """A recorded session. ``rows`` is ``(n, WIDTH)`` in the layout of :mod:`console.sim.samples`.

    ``samples`` is the rows themselves (an array) or where to read them from (a
    :class:`~console.record.rows.RowSource`, e.g. an opened file's chunks).
    """

    samples: np.ndarray | RowSource = field(repr=False, compare=False)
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
    #: Where the ``/tactile`` frames come from (None: the recording has none).
    tactile_source: Callable[[], tac.TactileFrames] | None = field(default=None, repr=False, compare=False)
    source: RowSource = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        s = self.samples
        self.source = s if isinstance(s, RowSource) else ArrayRows(np.asarray(s, dtype=float))
        self._tactile: tac.TactileFrames | None = None

    def tactile(self) -> tac.TactileFrames:
        """The taxel frames the master received (``/tactile``; none without a palpation scene), read from
        the file on first use."""
        if self._tactile is None:
            src = self.tactile_source
            self._tactile = tac.TactileFrames.empty() if src is None else src()
        return self._tactile

    @property
    def rows(self) -> np.ndarray:
        """Every row, ``(n, WIDTH)``; read from the file on first use (all of it: prefer :meth:`window`)."""
        return self.source.array()

    @property
    def n(self) -> int:
        return self.source.n

    @property
    def duration_s(self) -> float:
        return self.n * self.dt_s

    def window(self, start: int, stop: int) -> np.ndarray:
        """Rows ``start:stop`` (clamped to the recording), decoding only the chunks they lie in."""
        return self.source.window(int(start), int(stop))

    def row(self, i: int) -> np.ndarray:
        """Row ``i`` (``0 <= i < n``)."""
        if not 0 <= i < self.n:
            raise IndexError(f"row {i} is outside the recording's {self.n} rows")
        return self.window(i, i + 1)[0]

    def take(self, indices) -> np.ndarray:
        """The rows at ``indices`` (each in ``[0, n)``): a few rows spread over a long recording (an
        overview) decode only the messages holding them."""
        return self.source.take(np.asarray(indices, dtype=int))

    def close(self) -> None:
        """Close the file the rows are read from (rows already decoded stay usable); idempotent."""
        close = getattr(self.source, "close", None)
        if close is not None:
            close()

    def column(self, group: str) -> np.ndarray:
        block = self.rows[:, offset(group)]
        return block[:, 0] if block.shape[1] == 1 else block

    def head(self, n: int) -> Recording:
        """The first ``n`` rows (in memory) with the configs, events, link reports and tactile frames that
        belong to them."""
        n = max(0, min(int(n), self.n))
        keep = [c for c in self.configs if c["sample_index"] < n] or self.configs[:1]
        rows = self.window(0, n)
        out = Recording(
            rows, keep, [e for e in self.events if e.get("sample_index", 0) < n],
            [m for m in self.link if m.get("sample_index", 0) < n], self.session, self.groups, self.missing,
            self.truncated, self.complete, self.note, self.path, self.dt_s,
        )  # fmt: skip
        if self.tactile_source is not None:
            end_s = float(rows[-1, 0]) if n else -np.inf
            out.tactile_source = lambda: self.tactile().received_by(end_s)
        return out

    def config_index(self) -> np.ndarray:
        """For every row, the index into :attr:`configs` of the config in force."""
        starts = np.array([c["sample_index"] for c in self.configs])
        return np.maximum(np.searchsorted(starts, np.arange(self.n), side="right") - 1, 0)

    def config_at(self, sample_index: int) -> dict:
        starts = [c["sample_index"] for c in self.configs]
        i = max(int(np.searchsorted(starts, sample_index, side="right")) - 1, 0)
        return self.configs[i]["config"]


def _open(source) -> tuple[FileBytes, Path | None, bool]:
    """The source's bytes, its path (if it has one) and whether the recording owns them."""
    if isinstance(source, bytes | bytearray | memoryview):
        return FileBytes(io.BytesIO(bytes(source)), owned=True), None, True
    if isinstance(source, str | Path):
        path = Path(source)
        try:
            return FileBytes(open(path, "rb"), owned=True), path, True  # closed with the recording
        except FileNotFoundError:
            raise RecordingError(f"{path}: no such file") from None
        except IsADirectoryError:
            raise RecordingError(f"{path}: is a directory, not a recording") from None
        except OSError as exc:
            raise RecordingError(f"{path}: cannot open: {exc.strerror or exc}") from None
    return FileBytes(source, owned=False), None, False


def read_recording(
    source: str | Path | bytes | IO[bytes],
    progress: Progress | None = None,
    cache_bytes: int = CACHE_BYTES,
) -> Recording:
    """Open a recording from a path, bytes or a binary stream; raises :class:`RecordingError`.

    A path or bytes give a lazy recording (rows decoded on demand, at most ``cache_bytes`` of decoded
    chunks kept; a path's file stays open until :meth:`Recording.close` or the recording is dropped). A
    stream the caller owns is read whole at once, so the recording does not depend on it staying open.
    ``progress(fraction)`` is called as the file is indexed (the fraction of its bytes), ending with 1.0.
    """
    data, path, owned = _open(source)
    name = str(path) if path is not None else "recording"
    try:
        rec = _read(data, path, name, progress, cache_bytes)
        if not owned:
            frames = rec.tactile()  # read now: the caller's stream may close
            rec = Recording(rec.rows, *_fields(rec))
            rec.tactile_source = lambda: frames
    except BaseException:
        data.close()
        raise
    if not owned:
        data.close()  # FileBytes leaves a caller's stream open
    return rec


def _fields(rec: Recording) -> tuple:
    """Everything of a recording but its rows, in the constructor's order."""
    return (rec.configs, rec.events, rec.link, rec.session, rec.groups, rec.missing, rec.truncated,
            rec.complete, rec.note, rec.path, rec.dt_s)  # fmt: skip


def _read(data: FileBytes, path: Path | None, name: str, progress: Progress | None, cache_bytes: int):
    head = data.read_at(0, min(MAGIC_SIZE, data.size))
    if len(head) < MAGIC_SIZE or head != _MAGIC:
        what = "empty" if not head else "not an MCAP file (no MCAP magic at the start)"
        raise RecordingError(f"{name}: {what}")
    index = index_file(data, name, progress)
    if not index.header:
        raise RecordingError(f"{name}: an MCAP file cut off before its header")
    topics = index.topics
    sample_channels = [t for t in topics.values() if t[0] == ch.SAMPLES]
    if not sample_channels:
        found = ", ".join(sorted({t[0] for t in topics.values()})) or "none"
        cut = " (the file is cut off early)" if index.truncated else ""
        raise RecordingError(
            f"{name}: not a console recording: no {ch.SAMPLES} channel (channels: {found}){cut}"
        )
    _, schema_name, metadata = sample_channels[0]
    if schema_name != ch.samples_schema()["title"]:
        raise RecordingError(f"{name}: {ch.SAMPLES} has schema {schema_name!r}, not console.LoopSamples")
    session = index.session
    try:
        groups = ch.parse_groups(metadata.get("groups") or session.get("groups") or ch.groups_text())
    except ValueError as exc:
        raise RecordingError(f"{name}: {exc}") from None
    rows = ChunkRows(data, index, groups, cache_bytes)
    rows.window(0, 1)  # the first chunk decoded now: rows not in the console's layout are refused at once
    configs = sorted(index.configs, key=lambda c: c.get("sample_index", 0))
    note = index.note
    if not configs:
        from console.sim.liveconfig import default_config

        configs = [{"sample_index": 0, "time_s": 0.0, "patch": None, "config": default_config().to_json()}]
        note = (note + "; " if note else "") + "no /config message: assuming the default config"
    dt = float(session.get("dt_s", LOOP_DT_S))
    frames = (lambda: tac.decode(rows.tactile_messages(), name)) if index.tactile_blocks else None
    return Recording(
        rows, configs, index.events, index.link, session, groups, missing_groups(groups), index.truncated,
        index.complete, note, path, dt, frames,
    )  # fmt: skip
