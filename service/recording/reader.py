"""Read a FlutterWatch MCAP session, complete or damaged, and say exactly what was lost.

Two ways in, chosen at open:

* **indexed** (the file has its footer and summary): every chunk listed in the chunk index is
  read at its offset, decompressed and CRC-checked at open. A chunk that fails is skipped and
  reported as a :class:`Loss` with its byte range, log-time range and message count (from its
  message index); the others are read normally.
* **stream** (no usable summary: a writer killed or still running, a truncated or damaged tail):
  records are read from the start with ``StreamReader(validate_crcs=True)`` up to the first
  record that fails; every complete chunk before it is recovered and the rest of the file (from
  the end of the last good record) is reported as a :class:`Loss`.

Messages come out in log-time order (ties in file order), or in file order: the order they were
written, which for a monitor's session is the order its pipeline received them (replay uses it,
so that it sees the values exactly as the live pipeline did). Damage never passes silently: it is in
:attr:`SessionReader.report`, and opening a damaged file emits a :class:`RecordingWarning` that
quotes :meth:`ReadReport.describe`. ``on_damage="raise"`` turns it into a ``RecordingError``.
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    ChunkIndex,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import (
    CRCValidationError,
    StreamReader,
    breakup_chunk,
    get_chunk_data_stream,
)

from flutterwatch.service import wire
from flutterwatch.service.errors import RecordingError, WireError

MAGIC = b"\x89MCAP0\r\n"
# what a damaged file can raise from the mcap library, struct, zstandard or lz4
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, record length, summary start, summary offset start, CRC
_DAMAGE = (
    McapError,
    ValueError,
    struct.error,
    EOFError,
    IndexError,
    KeyError,
    RuntimeError,
    OverflowError,
    MemoryError,
    zstandard.ZstdError,
)


def _why(exc: BaseException) -> str:
    if isinstance(exc, (struct.error, EndOfFile)):
        return "the file ends inside a record (truncated: writer killed or still writing)"
    if isinstance(exc, CRCValidationError):
        return f"CRC mismatch (corrupted data): {exc}"
    return f"{type(exc).__name__}: {exc}"


class RecordingWarning(UserWarning):
    """A session file was damaged; the message says what was recovered and what was lost."""


@dataclass(frozen=True, slots=True)
class Loss:
    """A damaged region of the file.

    Attributes
    ----------
    offset, length : byte range that could not be read [bytes]
    reason : what failed (exception text)
    messages : number of messages in it when known (indexed mode), else None
    start_ns, end_ns : their log-time range when known [ns], else None
    """

    offset: int
    length: int
    reason: str
    messages: int | None = None
    start_ns: int | None = None
    end_ns: int | None = None


@dataclass(frozen=True, slots=True)
class ReadReport:
    """What a reader found: the recovery warning value.

    Attributes
    ----------
    path : the file
    mode : ``"indexed"`` or ``"stream"``
    complete : True when the file is finished (summary and footer) and nothing was lost
    file_bytes : size of the file [bytes]
    chunks : chunks read successfully
    messages : messages readable
    last_log_time_ns : log time of the last readable message [ns], or None
    losses : damaged regions
    undecodable : messages whose bytes did not decode as their schema (counted while iterating
        ``values``; 0 until then)
    """

    path: str
    mode: Literal["indexed", "stream"]
    complete: bool
    file_bytes: int
    chunks: int
    messages: int
    last_log_time_ns: int | None
    losses: tuple[Loss, ...] = ()
    undecodable: int = 0

    @property
    def bytes_lost(self) -> int:
        return sum(x.length for x in self.losses)

    @property
    def messages_lost(self) -> int | None:
        """Messages known to be lost, or None when a loss has an unknown count."""
        counts = [x.messages for x in self.losses]
        return None if None in counts else sum(c for c in counts if c is not None)

    def describe(self) -> str:
        head = (
            f"{self.path}: {self.messages} messages in {self.chunks} chunks "
            f"({self.mode} read, {self.file_bytes} bytes)"
        )
        if self.complete and not self.undecodable:
            return head + ", complete"
        parts = [head]
        for x in self.losses:
            n = "unknown number of" if x.messages is None else str(x.messages)
            when = "" if x.start_ns is None else f", log time {x.start_ns}..{x.end_ns} ns"
            parts.append(
                f"LOST {x.length} bytes at offset {x.offset} ({n} messages{when}): {x.reason}"
            )
        if not self.losses and not self.complete:
            parts.append("file is unfinished (no summary) but every record read cleanly")
        if self.undecodable:
            parts.append(f"{self.undecodable} messages did not decode and were skipped")
        return "; ".join(parts)


@dataclass(frozen=True, slots=True)
class SessionMessage:
    """One recorded message (raw bytes; decode with :meth:`decode`)."""

    topic: str
    schema: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes = field(repr=False)

    def decode(self) -> wire.WireValue:
        return wire.decode(self.schema, self.data)


@dataclass(frozen=True, slots=True)
class AttachmentRecord:
    name: str
    media_type: str
    log_time_ns: int
    data: bytes = field(repr=False)


class SessionReader:
    """A session file opened for reading; see the module docstring.

    Parameters
    ----------
    path : the MCAP file
    on_damage : ``"recover"`` (read what is intact, warn) or ``"raise"`` (RecordingError)
    """

    def __init__(
        self, path: str | Path, *, on_damage: Literal["recover", "raise"] = "recover"
    ) -> None:
        self.path = Path(path)
        try:
            self._size = os.path.getsize(self.path)
            with open(self.path, "rb") as f:
                magic = f.read(len(MAGIC))
        except OSError as exc:
            raise RecordingError(f"cannot open session {self.path}: {exc}") from None
        if magic != MAGIC:
            raise RecordingError(f"{self.path} is not an MCAP file (bad magic {magic[:8]!r})")
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[AttachmentRecord] = []
        self._losses: list[Loss] = []
        self._chunks: list[ChunkIndex] = []  # indexed mode: the good chunks
        self._messages: list[SessionMessage] | None = None  # stream mode: all, file order
        self._by_time: list[SessionMessage] | None = None  # ... and sorted by log time
        self._undecodable = 0
        if not self._open_indexed():
            self._open_stream()
        n = len(self._messages) if self._messages is not None else self._indexed_count
        last = self._last_time()
        self._base = ReadReport(
            str(self.path),
            self.mode,
            self.mode == "indexed" and not self._losses,
            self._size,
            self._chunk_count,
            n,
            last,
            tuple(self._losses),
        )
        if self._losses or not self._base.complete:
            if on_damage == "raise":
                raise RecordingError(self._base.describe())
            warnings.warn(self._base.describe(), RecordingWarning, stacklevel=2)

    # --- opening -------------------------------------------------------------------------------
    def _open_indexed(self) -> bool:
        if self._size < 2 * len(MAGIC) + _FOOTER_BYTES:  # no room for a footer: not finished
            return False  # (mcap would seek before the start of the file)
        with open(self.path, "rb") as f:
            try:
                reader = SeekingReader(f, validate_crcs=True, record_size_limit=self._size)
                summary = reader.get_summary()
            except _DAMAGE:
                return False
            if summary is None or not summary.schemas or not summary.channels:
                return False
            self.mode: Literal["indexed", "stream"] = "indexed"
            self.schemas, self.channels = dict(summary.schemas), dict(summary.channels)
            try:
                for m in reader.iter_metadata():
                    self.metadata[m.name] = dict(m.metadata)
                for a in reader.iter_attachments():
                    self.attachments.append(
                        AttachmentRecord(a.name, a.media_type, a.log_time, bytes(a.data))
                    )
            except _DAMAGE as exc:
                self._losses.append(Loss(0, 0, f"metadata or attachment unreadable: {exc}"))
            self._indexed_count = 0
            for ci in sorted(summary.chunk_indexes, key=lambda c: c.message_start_time):
                try:
                    chunk = self._read_chunk(f, ci)
                    get_chunk_data_stream(chunk, validate_crc=True)  # decompress + CRC
                except _DAMAGE as exc:
                    self._losses.append(
                        Loss(
                            ci.chunk_start_offset,
                            ci.chunk_length,
                            f"chunk unreadable: {_why(exc)}",
                            self._indexed_messages(f, ci),
                            ci.message_start_time,
                            ci.message_end_time,
                        )
                    )
                    continue
                self._chunks.append(ci)
                self._indexed_count += self._indexed_messages(f, ci) or 0
            self._chunk_count = len(self._chunks)
            return True

    def _read_chunk(self, f: io.BufferedReader, ci: ChunkIndex) -> Chunk:
        if not 0 < ci.chunk_start_offset <= self._size - ci.chunk_length:
            raise RecordingError(f"chunk index points outside the file ({ci.chunk_start_offset})")
        f.seek(ci.chunk_start_offset)
        raw = f.read(ci.chunk_length)
        if len(raw) != ci.chunk_length or raw[0] != Opcode.CHUNK:
            raise RecordingError("no chunk record at the indexed offset")
        return Chunk.read(ReadDataStream(io.BytesIO(raw[9:])))

    def _indexed_messages(self, f: io.BufferedReader, ci: ChunkIndex) -> int | None:
        """Messages in a chunk, from its message index records (None if unreadable)."""
        total = 0
        try:
            for offset in ci.message_index_offsets.values():
                f.seek(offset)
                rec = next(StreamReader(f, skip_magic=True, record_size_limit=self._size).records)
                if not isinstance(rec, MessageIndex):
                    return None
                total += len(rec.records)
        except (*_DAMAGE, StopIteration):
            return None
        return total

    def _open_stream(self) -> None:
        self.mode = "stream"
        self.schemas, self.channels, self.metadata, self.attachments = {}, {}, {}, []
        self._losses, self._chunk_count = [], 0
        messages: list[SessionMessage] = []
        pending: list[Message] = []
        with open(self.path, "rb") as f:
            stream = StreamReader(
                f, emit_chunks=True, validate_crcs=True, record_size_limit=self._size
            )
            good_end = len(MAGIC)
            try:
                for rec in stream.records:
                    if isinstance(rec, Chunk):
                        inner = breakup_chunk(rec, validate_crc=True)
                        self._chunk_count += 1
                        records: Iterable[object] = inner
                    else:
                        records = (rec,)
                    for r in records:
                        self._take(r, pending)
                    good_end = f.tell()
            except _DAMAGE as exc:
                if not (isinstance(exc, EndOfFile) and good_end == self._size):
                    self._losses.append(Loss(good_end, self._size - good_end, _why(exc)))
        for m in pending:
            sm = self._session_message(m)
            if sm is not None:
                messages.append(sm)
        self._messages = messages

    def _take(self, r: object, pending: list[Message]) -> None:
        if isinstance(r, Schema):
            self.schemas[r.id] = r
        elif isinstance(r, Channel):
            self.channels[r.id] = r
        elif isinstance(r, Message):
            pending.append(r)
        elif isinstance(r, Metadata):
            self.metadata[r.name] = dict(r.metadata)
        elif isinstance(r, Attachment):
            self.attachments.append(AttachmentRecord(r.name, r.media_type, r.log_time, r.data))

    def _session_message(self, m: Message) -> SessionMessage | None:
        ch = self.channels.get(m.channel_id)
        if ch is None:
            return None
        schema = self.schemas.get(ch.schema_id)
        name = schema.name if schema is not None else ""
        return SessionMessage(ch.topic, name, m.log_time, m.publish_time, m.sequence, bytes(m.data))

    def _last_time(self) -> int | None:
        if self._messages is not None:
            return max((m.log_time_ns for m in self._messages), default=None)
        return max((c.message_end_time for c in self._chunks), default=None)

    # --- reading -------------------------------------------------------------------------------
    @property
    def report(self) -> ReadReport:
        """The read report, with the decode failures counted so far."""
        b = self._base
        return ReadReport(
            b.path,
            b.mode,
            b.complete,
            b.file_bytes,
            b.chunks,
            b.messages,
            b.last_log_time_ns,
            b.losses,
            self._undecodable,
        )

    @property
    def topics(self) -> dict[str, str]:
        """Topic -> schema name."""
        out = {}
        for ch in self.channels.values():
            s = self.schemas.get(ch.schema_id)
            out[ch.topic] = s.name if s is not None else ""
        return out

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        order: Literal["log_time", "file"] = "log_time",
    ) -> Iterator[SessionMessage]:
        """Raw messages, optionally only ``topics`` and ``start <= log time < end``, in log-time
        order (ties in file order) or in ``order="file"``: the order they were written."""
        if order not in ("log_time", "file"):
            raise ValueError(f"order must be 'log_time' or 'file', got {order!r}")
        wanted = None if topics is None else set(topics)

        def keep(m: SessionMessage) -> bool:
            return (
                (wanted is None or m.topic in wanted)
                and (start_ns is None or m.log_time_ns >= start_ns)
                and (end_ns is None or m.log_time_ns < end_ns)
            )

        if self._messages is not None:
            if order == "file":
                yield from (m for m in self._messages if keep(m))
                return
            if self._by_time is None:  # stable: ties keep file order
                self._by_time = sorted(self._messages, key=lambda m: m.log_time_ns)
            yield from (m for m in self._by_time if keep(m))
            return
        if order == "file":
            yield from (m for m in self._file_chunks(start_ns, end_ns) if keep(m))
            return
        yield from (m for m in self._merge_chunks(start_ns, end_ns) if keep(m))

    def _chunk_messages(self, f: io.BufferedReader, ci: ChunkIndex) -> Iterator[SessionMessage]:
        for r in breakup_chunk(self._read_chunk(f, ci), validate_crc=True):
            if isinstance(r, Message):
                sm = self._session_message(r)
                if sm is not None:
                    yield sm

    def _file_chunks(self, start_ns: int | None, end_ns: int | None) -> Iterator[SessionMessage]:
        with open(self.path, "rb") as f:
            for ci in sorted(self._chunks, key=lambda c: c.chunk_start_offset):
                if end_ns is not None and ci.message_start_time >= end_ns:
                    continue
                if start_ns is not None and ci.message_end_time < start_ns:
                    continue
                yield from self._chunk_messages(f, ci)

    def _merge_chunks(self, start_ns: int | None, end_ns: int | None) -> Iterator[SessionMessage]:
        # chunks sorted by start time; a message is emitted once no later chunk can precede it
        heap: list[tuple[int, int, SessionMessage]] = []
        counter = 0
        with open(self.path, "rb") as f:
            for ci in self._chunks:
                if end_ns is not None and ci.message_start_time >= end_ns:
                    break
                if start_ns is not None and ci.message_end_time < start_ns:
                    continue
                while heap and heap[0][0] < ci.message_start_time:
                    yield heapq.heappop(heap)[2]
                for sm in self._chunk_messages(f, ci):
                    heapq.heappush(heap, (sm.log_time_ns, counter, sm))
                    counter += 1
            while heap:
                yield heapq.heappop(heap)[2]

    def values(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[tuple[SessionMessage, wire.WireValue]]:
        """Decoded ``(message, value)`` pairs in log-time order.

        A message that does not decode as its schema is counted in ``report.undecodable``,
        warned about, and skipped. Without ``topics``: every topic of a wire schema (the
        Foxglove topics beside them, docs/wire.md, are not wire values).
        """
        if topics is None:
            topics = [t for t, schema in self.topics.items() if schema in wire.DECODERS]
        for m in self.messages(topics, start_ns, end_ns):
            try:
                value = m.decode()
            except WireError as exc:
                self._undecodable += 1
                warnings.warn(
                    f"{self.path}: message on {m.topic} at log time {m.log_time_ns} ns "
                    f"did not decode: {exc}",
                    RecordingWarning,
                    stacklevel=2,
                )
                continue
            yield m, value


def read_session(
    path: str | Path, *, on_damage: Literal["recover", "raise"] = "recover"
) -> SessionReader:
    """Open a session file (see :class:`SessionReader`)."""
    return SessionReader(path, on_damage=on_damage)
