"""The replay source: a recorded session as the same stream of :class:`Received` values.

Messages come in file order from :class:`flutterwatch.service.recording.reader.SessionReader` (complete or recovered
files): the order a monitor's pipeline received them, which the live run processed them in
(log times are receive times stamped per key on zenoh's threads and may go backwards in that
order). They are decoded and validated exactly as the live source does, and get the same
per-stream sequence checks (a restart or a jump believed only once confirmed: the receive times
are the recorded log times, so the decisions are the live ones), so the pipeline cannot tell a
replay from a live session except by its clock. Damage to the file is in :attr:`McapSource.report`
(and warned about at open).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

from flutterwatch.service import schemas, wire
from flutterwatch.service.errors import ConfigError, WireError
from flutterwatch.service.recording.reader import ReadReport, SessionReader
from flutterwatch.service.stream import Received, SourceStats, StreamChecks, deliverable

STREAM_OF_SCHEMA: dict[str, wire.Stream] = {
    schemas.full_name("AccelBlock"): "accel",
    schemas.full_name("FlightState"): "flight",
    schemas.full_name("Estimate"): "estimate",
    schemas.full_name("Alarm"): "alarm",
    schemas.full_name("Status"): "status",
}

#: the monitor's own JSON status messages (go / no-go, model update): recorded outputs, like its
#: estimates and alarms, never the source's status stream (not fed back, not republished)
MONITOR_OUTPUT_TOPICS = ("decision", "model_update")


class McapSource:
    """Iterate :class:`Received` values of some streams of a session file.

    Parameters
    ----------
    session : a path or an open :class:`SessionReader`
    streams : which streams to deliver (by schema, whatever the recorded topic prefix)
    start_ns, end_ns : log-time range ``start <= t < end`` [ns]; None for unbounded
    drop_disordered : drop duplicate, late and stale values (counted), as the live source does
    order : ``"file"`` (the order received live, the default) or ``"log_time"``
    """

    def __init__(
        self,
        session: str | Path | SessionReader,
        streams: tuple[wire.Stream, ...] = ("accel", "flight"),
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
        drop_disordered: bool = True,
        order: Literal["file", "log_time"] = "file",
    ) -> None:
        bad = [s for s in streams if s not in wire.STREAMS]
        if bad or not streams:
            raise ConfigError(
                f"streams {list(streams)} must be a non-empty subset of {wire.STREAMS}"
            )
        self.reader = session if isinstance(session, SessionReader) else SessionReader(session)
        self.streams = tuple(streams)
        self._range = (start_ns, end_ns)
        self._drop = drop_disordered
        if order not in ("file", "log_time"):
            raise ConfigError(f"order must be 'file' or 'log_time', got {order!r}")
        self._order: Literal["file", "log_time"] = order
        self._checks = StreamChecks(self.streams)
        self._received: Counter[str] = Counter()
        self._errors: Counter[tuple[str, str]] = Counter()
        self._last_error = ""

    @property
    def report(self) -> ReadReport:
        return self.reader.report

    def __iter__(self) -> Iterator[Received]:
        topics = [
            t
            for t, s in self.reader.topics.items()
            if STREAM_OF_SCHEMA.get(s) in self.streams
            and t.rpartition("/")[2] not in MONITOR_OUTPUT_TOPICS
        ]
        # a session logged with log times at data time keeps its receive times in publish_time
        # (McapLogSink log_time="data", docs/wire.md): they are the live run's arrival clock
        by_data = self.reader.metadata.get("flutterwatch.log_time", {}).get("log_time") == "data"
        for m in self.reader.messages(topics, *self._range, order=self._order):
            stream = STREAM_OF_SCHEMA[m.schema]
            try:
                value = m.decode()
            except WireError as exc:
                self._errors[(stream, exc.kind)] += 1  # type: ignore[attr-defined]
                self._last_error = f"{stream} at log time {m.log_time_ns} ns: {exc}"
                continue
            self._received[stream] += 1
            arrival = m.publish_time_ns if by_data else m.log_time_ns
            for r in self._checks.admit(stream, m.topic, value, arrival, m.data):
                if deliverable(r) or not self._drop:
                    yield r
        for r in self._checks.flush():  # the end of the file: what nothing contradicted
            if deliverable(r) or not self._drop:
                yield r

    def stats(self) -> SourceStats:
        return SourceStats(
            received=dict(self._received),
            queue_drops={},
            decode_errors=dict(self._errors),
            sequence=self._checks.sequence(),
            zenoh_missed=0,
            last_decode_error=self._last_error,
            queue_depth=0,
            guard=self._checks.guard(),
        )
