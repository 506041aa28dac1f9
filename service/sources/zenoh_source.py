"""The live source: zenoh subscribers whose callbacks only decode and enqueue.

zenoh runs subscriber callbacks on its own threads, and a slow callback backpressures the link,
so the callback here does the least possible: take the receive time, decode and validate the
payload, and put the value on a bounded queue. A payload that fails validation is counted by
error kind and dropped (never fatal). A full queue either drops the value and counts it
(``on_full="drop"``, the default: zenoh's thread never waits on the pipeline) or waits for room
(``on_full="block"``: backpressure reaches the publisher, which blocks too).

Another thread iterates the source; sequence checks (:mod:`flutterwatch.service.sources.sequence`) run there,
on exactly the values the pipeline gets, so a queue drop shows up as a gap as well. The
accelerometer and flight-state streams go through a :class:`StreamGuard`: a new run id, a
sequence jump or a time jump is believed only once a consistent stream confirms it, so one
forged message cannot take a stream over.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from typing import Any, Literal, Self

import zenoh

from flutterwatch.service import wire
from flutterwatch.service.errors import ConfigError, TransportError, WireError
from flutterwatch.service.stream import Received, SourceStats, StreamChecks, deliverable

OnFull = Literal["drop", "block"]
_DECODERS: dict[str, Callable[[bytes], wire.WireValue]] = {
    "accel": wire.decode_accel,
    "flight": wire.decode_flight,
    "estimate": wire.decode_estimate,
    "alarm": wire.decode_alarm,
    "status": wire.decode_status,
}


class ZenohSource:
    """Subscribe to some streams of one aircraft and iterate :class:`Received` values.

    Parameters
    ----------
    session : an open zenoh session
    keys : the aircraft's key expressions
    streams : which streams to subscribe to
    maxsize : queue capacity [values]; 4096 accel blocks of 64 samples is 8 min at 512 Hz
    on_full : ``"drop"`` (count and drop the new value) or ``"block"`` (wait for room)
    history : subscribe with ``zenoh.ext`` advanced subscribers that fetch the cache of advanced
        publishers (late join) and report zenoh-level misses; requires publishers with a cache
    clock : receive-time clock [ns]; default ``time.time_ns``
    drop_disordered : drop duplicate, late and stale values (counted) instead of delivering them
    max_message_bytes : a payload larger than this is rejected before it is decoded (counted as
        ``(stream, "oversize")``) [bytes]; default 16 MiB (a 256-channel, 4 kHz, 1 s block is
        4 MiB)
    auth : a :class:`flutterwatch.service.auth.MessageAuth`: values without its valid tag are dropped before
        decoding (counted as ``(stream, "unauthenticated")``); None: not checked
    max_queue_bytes : the ingest queue holds at most this many payload bytes as well as
        ``maxsize`` values; beyond it a value is dropped or waits like a full queue [bytes];
        default 512 MiB
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: wire.Keys,
        streams: tuple[wire.Stream, ...] = ("accel", "flight"),
        *,
        maxsize: int = 4096,
        on_full: OnFull = "drop",
        history: bool = False,
        history_samples: int = 1024,
        clock: Callable[[], int] = time.time_ns,
        drop_disordered: bool = True,
        max_message_bytes: int = 16 << 20,
        max_queue_bytes: int = 512 << 20,
        auth: Any = None,
    ) -> None:
        if on_full not in ("drop", "block"):
            raise ConfigError(f"on_full = {on_full!r} must be 'drop' or 'block'")
        if isinstance(maxsize, bool) or not isinstance(maxsize, int) or maxsize < 1:
            raise ConfigError(f"queue maxsize = {maxsize!r} must be a positive integer")
        bad = [s for s in streams if s not in _DECODERS]
        if bad or not streams:
            raise ConfigError(
                f"streams {list(streams)} must be a non-empty subset of {wire.STREAMS}"
            )
        for name, v in (
            ("max_message_bytes", max_message_bytes),
            ("max_queue_bytes", max_queue_bytes),
        ):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name} = {v!r} must be a positive integer [bytes]")
        self.keys = keys
        self._clock = clock
        self._max_message = max_message_bytes
        self._auth = auth
        self._max_bytes = max_queue_bytes
        self._queued_bytes = 0  # payload bytes in the queue (under the lock)
        self._block = on_full == "block"
        self._drop_disordered = drop_disordered
        self._q: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize)
        self._lock = threading.Lock()
        self._received: Counter[str] = Counter()
        self._drops: Counter[str] = Counter()
        self._errors: Counter[tuple[str, str]] = Counter()
        self._last_error = ""
        self._latest: dict[str, tuple[str, int]] = {}
        self._missed = 0
        self._checks = StreamChecks(streams)
        self._ready: deque[Received] = deque()
        self._closed = threading.Event()
        self._subs: list[Any] = []
        self._listeners: list[Any] = []
        try:
            for stream in streams:
                key = keys.key(stream)
                cb = self._callback(stream)
                if history:
                    from zenoh import ext

                    sub: Any = ext.declare_advanced_subscriber(
                        session,
                        key,
                        cb,
                        history=ext.HistoryConfig(
                            detect_late_publishers=True, max_samples=history_samples
                        ),
                        recovery=ext.RecoveryConfig(periodic_queries=None, heartbeat=True),
                        subscriber_detection=True,
                    )
                    self._listeners.append(sub.sample_miss_listener(self._on_miss))
                else:
                    sub = session.declare_subscriber(key, cb)
                self._subs.append(sub)
        except zenoh.ZError as exc:
            self.close()
            raise TransportError(f"cannot subscribe to {keys.all!r}: {exc}") from None

    # --- zenoh's threads -------------------------------------------------------------------
    def _callback(self, stream: str) -> Callable[[zenoh.Sample], None]:
        decoder = _DECODERS[stream]

        def on_sample(sample: zenoh.Sample) -> None:
            t = self._clock()
            size = len(sample.payload)
            if size > self._max_message:  # refused before it is copied or decoded
                with self._lock:
                    self._errors[(stream, "oversize")] += 1
                    self._last_error = (
                        f"{stream}: a {size}-byte payload is over the "
                        f"{self._max_message}-byte limit"
                    )
                return
            payload = sample.payload.to_bytes()
            if self._auth is not None:
                att = sample.attachment
                if not self._auth.verify(
                    str(sample.key_expr), payload, None if att is None else att.to_bytes()
                ):
                    with self._lock:
                        self._errors[(stream, "unauthenticated")] += 1
                        self._last_error = f"{stream}: a message without a valid HMAC"
                    return
            try:
                value = decoder(payload)
            except WireError as exc:
                with self._lock:
                    self._errors[(stream, exc.kind)] += 1  # type: ignore[attr-defined]
                    self._last_error = f"{stream}: {exc}"
                return
            item = (stream, str(sample.key_expr), value, t, payload)
            with self._lock:
                self._received[stream] += 1
            if self._block:
                while not self._closed.is_set():
                    if self._reserve(size):
                        try:
                            self._q.put(item, timeout=0.1)
                        except queue.Full:
                            self._release(size)
                            continue
                        self._taken(stream, value)
                        return
                    else:
                        self._closed.wait(0.01)
                return
            if not self._reserve(size):
                with self._lock:
                    self._drops[stream] += 1
                return
            try:
                self._q.put_nowait(item)
            except queue.Full:
                self._release(size)
                with self._lock:
                    self._drops[stream] += 1
                return
            self._taken(stream, value)

        return on_sample

    def _taken(self, stream: str, value: wire.WireValue) -> None:
        with self._lock:
            self._latest[stream] = (value.run_id, value.seq)

    def _reserve(self, size: int) -> bool:
        """Count ``size`` payload bytes into the queue if they fit the byte bound."""
        with self._lock:
            if self._queued_bytes and self._queued_bytes + size > self._max_bytes:
                return False
            self._queued_bytes += size
            return True

    def _release(self, size: int) -> None:
        with self._lock:
            self._queued_bytes -= size

    def _on_miss(self, miss: Any) -> None:
        with self._lock:
            self._missed += int(miss.nb)

    # --- the consumer thread ---------------------------------------------------------------
    def get(self, timeout: float | None = None) -> Received | None:
        """The next delivered value, or None after ``timeout`` seconds (None: wait forever)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            if self._ready:
                return self._ready.popleft()
            try:
                stream, key, value, t, payload = self._q.get(timeout=remaining)
                self._release(len(payload))
            except queue.Empty:
                self._ready.extend(
                    r
                    for r in self._checks.poll(self._clock())
                    if deliverable(r) or not self._drop_disordered
                )
                return self._ready.popleft() if self._ready else None
            for r in self._checks.admit(stream, key, value, t, payload):
                if deliverable(r) or not self._drop_disordered:
                    self._ready.append(r)

    def __iter__(self) -> Iterator[Received]:
        """Values until :meth:`close` is called and the queue is drained."""
        while True:
            item = self.get(timeout=0.05)
            if item is not None:
                yield item
            elif self._closed.is_set() and self._q.empty():
                return

    def flush(self) -> list[Received]:
        """Values still held by the stream checks (unconfirmed, uncontradicted), at the end."""
        held = [r for r in self._checks.flush() if deliverable(r) or not self._drop_disordered]
        out = list(self._ready) + held
        self._ready.clear()
        return out

    def stats(self) -> SourceStats:
        with self._lock:
            return SourceStats(
                received=dict(self._received),
                queue_drops=dict(self._drops),
                decode_errors=dict(self._errors),
                sequence=self._checks.sequence(),
                zenoh_missed=self._missed,
                last_decode_error=self._last_error,
                queue_depth=self._q.qsize(),
                guard=self._checks.guard(),
                queue_bytes=self._queued_bytes,
                latest=dict(self._latest),
            )

    def close(self) -> None:
        """Undeclare the subscribers; iteration ends once the queue is drained."""
        self._closed.set()
        for obj in self._listeners + self._subs:
            try:
                obj.undeclare()
            except zenoh.ZError:
                pass  # session already closed
        self._listeners.clear()
        self._subs.clear()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
