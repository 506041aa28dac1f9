"""The stream contract: what every source delivers and how it counts.

A source (``flutterwatch.service.sources``: zenoh, an MCAP session, the in-process simulator)
is an iterable of :class:`Received` values with :meth:`Source.stats`; the pipeline
(:mod:`flutterwatch.service.pipeline`) consumes exactly that and imports no transport. The
sequence checks every source applies (:class:`StreamChecks`) live here too, so a zenoh source
and an MCAP source deliver the same values from the same messages.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from flutterwatch.service import wire
from flutterwatch.service.sources.sequence import (
    GuardStats,
    SeqCheck,
    SequenceStats,
    SequenceTracker,
    StreamGuard,
)


@dataclass(frozen=True, slots=True)
class Received:
    """One value as received.

    Attributes
    ----------
    stream : ``"accel"``, ``"flight"``, ...
    key : the concrete key expression it arrived on
    value : the decoded, validated wire value
    log_time_ns : receive time on the source's clock [ns] (MCAP ``log_time``)
    payload : the bytes as received (logged to MCAP without re-encoding)
    check : the sequence verdict of this value within its stream
    """

    stream: wire.Stream
    key: str
    value: wire.WireValue
    log_time_ns: int
    payload: bytes = field(repr=False)
    check: SeqCheck


@dataclass(frozen=True, slots=True)
class SourceStats:
    """Counters of a source: per stream, and decode failures per ``(stream, kind)``."""

    received: Mapping[str, int]
    queue_drops: Mapping[str, int]
    decode_errors: Mapping[tuple[str, str], int]
    sequence: Mapping[str, SequenceStats]
    zenoh_missed: int
    last_decode_error: str
    queue_depth: int
    guard: Mapping[str, GuardStats] = field(default_factory=dict)
    queue_bytes: int = 0
    #: per stream, the run id and sequence number of the latest value taken into the source
    #: (a publisher waits for its last values here before it closes: ``transport.wait_delivered``)
    latest: Mapping[str, tuple[str, int]] = field(default_factory=dict)

    @property
    def decode_error_total(self) -> int:
        return sum(self.decode_errors.values())


def deliverable(r: Received) -> bool:
    """Whether a checked value goes on to the pipeline: a delivered verdict, or any status
    message (a source's notices are judged by their content, the end-of-stream by the sequence
    numbers it names: a forged notice with the real run id and seq must not make the real one
    a "duplicate")."""
    return r.check.delivered or r.stream == "status"


class StreamChecks:
    """The sequence checks of a source's streams: a :class:`StreamGuard` for the accelerometer
    and flight-state streams, a plain :class:`SequenceTracker` for the others (status notices,
    e.g. an end-of-stream, are one per run: there is nothing to confirm them with)."""

    GUARDED = ("accel", "flight")

    def __init__(self, streams: tuple[str, ...]) -> None:
        self._guards = {s: StreamGuard() for s in streams if s in self.GUARDED}
        self._trackers = {s: SequenceTracker() for s in streams if s not in self.GUARDED}

    def admit(
        self, stream: wire.Stream, key: str, value: Any, receive_ns: int, payload: bytes
    ) -> list[Received]:
        """The values delivered now (this one, held ones, or none)."""
        guard = self._guards.get(stream)
        if guard is None:
            check = self._trackers[stream].check(value.run_id, value.seq)
            return [Received(stream, key, value, receive_ns, payload, check)]
        if isinstance(value, wire.AccelBlock):
            t, span = value.t0_ns, value.end_ns - value.t0_ns
        else:
            t, span = value.time_ns, 0
        out = guard.admit(
            value.run_id, value.seq, t, receive_ns, (key, value, receive_ns, payload), span
        )
        return [Received(stream, k, v, rx, p, check) for (k, v, rx, p), check in out]

    def poll(self, receive_ns: int) -> list[Received]:
        """Held values confirmed by the receive clock now (nothing arrived)."""
        return [
            Received(stream, k, v, rx, p, check)  # type: ignore[arg-type]
            for stream, g in self._guards.items()
            for (k, v, rx, p), check in g.poll(receive_ns)
        ]

    def flush(self) -> list[Received]:
        """The end of the data: held values that nothing contradicted."""
        return [
            Received(stream, k, v, rx, p, check)  # type: ignore[arg-type]
            for stream, g in self._guards.items()
            for (k, v, rx, p), check in g.flush()
        ]

    def sequence(self) -> dict[str, SequenceStats]:
        out = {s: g.tracker.stats() for s, g in self._guards.items()}
        out.update({s: t.stats() for s, t in self._trackers.items()})
        return out

    def guard(self) -> dict[str, GuardStats]:
        return {s: g.stats() for s, g in self._guards.items()}


@runtime_checkable
class Source(Protocol):
    """What the pipeline reads from: :class:`Received` values in arrival order, and counters."""

    def __iter__(self) -> Iterator[Received]: ...

    def stats(self) -> SourceStats: ...
