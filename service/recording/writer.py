"""The MCAP session log: every wire value as received, chunked, zstd-compressed and indexed.

Layout (see ``docs/wire.md``): one schema per wire type (encoding ``"protobuf"``, data the
serialized ``FileDescriptorSet`` of ``service/schemas``), one channel per topic (message encoding
``"protobuf"``; topics are the zenoh key expressions), registered once, on first use. Each message
carries ``log_time`` (receive time [ns]) and ``publish_time`` (the value's own time [ns]: an accel
block's ``t0_ns``, otherwise ``time_ns``), and a per-channel ``sequence`` counting from 0.

A writer that is killed loses the chunk in progress (MCAP chunks are only readable once closed),
so the sink closes the chunk (``Writer.flush``) at least every ``flush_interval_s``: on the write
path when a write finds the last flush too old, and from a timer thread when writes stop. A
SIGKILLed recorder therefore loses at most about ``flush_interval_s`` of data; ``flutterwatch.service.recording.reader``
recovers the rest. :meth:`SessionWriter.close` writes the summary and index (``finish``).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Literal, Self

from mcap.writer import CompressionType, Writer

from flutterwatch.service import schemas, wire
from flutterwatch.service.errors import ConfigError, RecordingError

Compression = Literal["zstd", "lz4", "none"]
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
PROFILE = ""  # no well-known profile applies; schemas are self-describing protobuf
LIBRARY = "flutterwatch"
UINT64_MAX = (1 << 64) - 1


def publish_time_of(value: wire.WireValue) -> int:
    """The value's own time [ns]: ``t0_ns`` of an accel block, ``time_ns`` otherwise."""
    return value.t0_ns if isinstance(value, wire.AccelBlock) else value.time_ns


class SessionWriter:
    """Write a session to an MCAP file.

    Parameters
    ----------
    path : file to create (overwritten)
    chunk_size : uncompressed bytes per chunk before it is closed [bytes]
    compression : ``"zstd"`` (default), ``"lz4"`` or ``"none"``
    flush_interval_s : longest time a written message stays in an unclosed chunk [s]; > 0
    metadata : name -> {key: value} string maps written as metadata records at start
    attachments : name -> (media type, bytes) written as attachments at start
    clock : wall clock [ns] for attachment times; default ``time.time_ns``

    Thread-safe: ``write`` may be called from several threads.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 1 << 20,
        compression: Compression = "zstd",
        flush_interval_s: float = 1.0,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        attachments: Mapping[str, tuple[str, bytes]] | None = None,
        clock: Callable[[], int] = time.time_ns,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ConfigError(f"compression {compression!r} must be one of {list(_COMPRESSION)}")
        if not (isinstance(chunk_size, int) and chunk_size >= 1024):
            raise ConfigError(f"chunk_size = {chunk_size!r} must be an integer >= 1024 bytes")
        if not flush_interval_s > 0:
            raise ConfigError(f"flush_interval_s = {flush_interval_s!r} must be > 0")
        self.path = Path(path)
        self.flush_interval_s = float(flush_interval_s)
        self._clock = clock
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"cannot create MCAP file {self.path}: {exc}") from None
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression]
        )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._lock = threading.Lock()
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, schema name)
        self._sequence: dict[int, int] = {}
        self._unflushed = 0
        self._last_flush = time.monotonic()
        self.messages_written = 0
        self.flushes = 0
        self.failure: str | None = None  # why writing failed (e.g. no space left); then refused
        self._closed = False
        try:
            for name, data in (metadata or {}).items():
                self.add_metadata(name, data)
            for name, (media_type, blob) in (attachments or {}).items():
                self.add_attachment(name, blob, media_type)
        except OSError as exc:  # e.g. the disk is full already: nothing to record to
            with contextlib.suppress(OSError):  # closing flushes, and fails the same way
                self._file.close()
            raise RecordingError(
                f"cannot write MCAP file {self.path}: {exc.strerror or exc}"
            ) from None
        self._stop = threading.Event()
        self._timer = threading.Thread(target=self._flush_loop, name="mcap-flush", daemon=True)
        self._timer.start()

    # --- registration --------------------------------------------------------------------------
    def _channel(self, topic: str, schema: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != schema:
                raise RecordingError(
                    f"topic {topic!r} carries {known[1]}; cannot also log {schema} on it"
                )
            return known[0]
        if schema not in wire.DECODERS:
            raise RecordingError(f"unknown schema {schema!r}; known: {sorted(wire.DECODERS)}")
        if not isinstance(topic, str) or not topic:
            raise RecordingError(f"topic must be a non-empty string, got {topic!r}")
        schema_id = self._schema_ids.get(schema)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                schema, "protobuf", schemas.file_descriptor_set()
            )
            self._schema_ids[schema] = schema_id
        channel_id = self._writer.register_channel(
            topic, "protobuf", schema_id, {"schema_version": str(wire.SCHEMA_VERSION)}
        )
        self._channels[topic] = (channel_id, schema)
        self._sequence[channel_id] = 0
        return channel_id

    # --- writing -------------------------------------------------------------------------------
    def write(
        self,
        topic: str,
        value: wire.WireValue,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Encode and log ``value`` on ``topic`` at receive time ``log_time_ns`` [ns]."""
        publish = publish_time_of(value) if publish_time_ns is None else publish_time_ns
        self.write_encoded(topic, wire.schema_name(value), wire.encode(value), log_time_ns, publish)

    def write_encoded(
        self, topic: str, schema: str, data: bytes, log_time_ns: int, publish_time_ns: int
    ) -> None:
        """Log already-encoded bytes (e.g. a zenoh payload as received) of schema ``schema``."""
        for name, t in (("log_time_ns", log_time_ns), ("publish_time_ns", publish_time_ns)):
            if isinstance(t, bool) or not isinstance(t, int) or not 0 <= t <= UINT64_MAX:
                raise RecordingError(f"{name} = {t!r} must be an integer in [0, 2**64) ns")
        with self._lock:
            if self._closed:
                raise RecordingError(f"MCAP sink {self.path} is closed")
            self._raise_if_failed()
            channel_id = self._channel(topic, schema)
            seq = self._sequence[channel_id]
            self._sequence[channel_id] = seq + 1
            try:
                self._writer.add_message(
                    channel_id,
                    log_time=log_time_ns,
                    data=bytes(data),
                    publish_time=publish_time_ns,
                    sequence=seq & 0xFFFFFFFF,
                )
            except OSError as exc:  # a full chunk went to a full disk: broken from here on
                self.failure = exc.strerror or str(exc)
                raise
            self.messages_written += 1
            self._unflushed += 1
            if time.monotonic() - self._last_flush >= self.flush_interval_s:
                self._flush_locked()

    def write_other(
        self,
        topic: str,
        schema: str,
        schema_data: bytes,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int,
    ) -> None:
        """Log a protobuf message of a schema outside the wire's (e.g. ``foxglove.Log``), whose
        ``FileDescriptorSet`` is ``schema_data``; registered on first use like the others."""
        with self._lock:
            if topic not in self._channels and not self._closed:
                schema_id = self._schema_ids.get(schema)
                if schema_id is None:
                    schema_id = self._writer.register_schema(schema, "protobuf", schema_data)
                    self._schema_ids[schema] = schema_id
                channel_id = self._writer.register_channel(topic, "protobuf", schema_id, {})
                self._channels[topic] = (channel_id, schema)
                self._sequence[channel_id] = 0
        self.write_encoded(topic, schema, data, log_time_ns, publish_time_ns)

    def _raise_if_failed(self) -> None:
        if self.failure is not None:
            raise RecordingError(f"MCAP file {self.path} failed: {self.failure}")

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record: ``name`` and a string -> string map (e.g. the configuration)."""
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise RecordingError(f"metadata {name!r} must map strings to strings")
        with self._lock:
            self._writer.add_metadata(name, dict(data))

    def add_attachment(
        self,
        name: str,
        data: bytes,
        media_type: str = "application/json",
        time_ns: int | None = None,
    ) -> None:
        """An attachment (e.g. ``loci.json``) stamped with ``time_ns`` (default: now)."""
        t = self._clock() if time_ns is None else time_ns
        with self._lock:
            self._writer.add_attachment(
                create_time=t, log_time=t, name=name, media_type=media_type, data=bytes(data)
            )

    # --- flushing ------------------------------------------------------------------------------
    def _flush_locked(self) -> None:
        if self._unflushed:
            try:
                self._writer.flush()  # closes the chunk and flushes the file object to the OS
            except OSError as exc:  # e.g. ENOSPC: the file is broken from here on
                self.failure = exc.strerror or str(exc)
                raise
            self.flushes += 1
            self._unflushed = 0
        self._last_flush = time.monotonic()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS now."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_loop(self) -> None:
        period = self.flush_interval_s / 4
        while not self._stop.wait(period):
            with self._lock:
                if self._closed:
                    return
                if self._unflushed and time.monotonic() - self._last_flush >= self.flush_interval_s:
                    try:
                        self._flush_locked()
                    except OSError:  # recorded in self.failure: the next write raises it
                        return

    def close(self) -> None:
        """Write the summary and index (``finish``) and close the file; idempotent."""
        self._stop.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                if self.failure is None:
                    self._writer.finish()
            finally:
                self._file.close()
        if self._timer is not threading.current_thread():
            self._timer.join(timeout=5)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
