"""The replayed stream: a data-time range of the recorded values, paced on the recorded log times.

Both are plain iterator stages between :class:`~flutterwatch.service.sources.mcap_source.McapSource` and
:func:`flutterwatch.service.pipeline.run_pipeline`, so the pipeline is the live one, unchanged:

* :class:`DataRange` keeps the values whose *data* time lies in ``[start, end)`` (an accel block
  when it overlaps the range). Data time, not log time: a recording sped up 50x has a log-time
  axis 50x shorter than its data. Status messages (end-of-stream notices) are kept only when no
  range is given. What is left out is counted, never dropped silently.
* :class:`~flutterwatch.service.sources.pacing.Pacer` (the one pacer, shared with
  ``flutterwatch simulate``) holds each value back until the wall clock has advanced
  ``(log_time - first log_time) / speed`` since the first one: ``speed=1`` is real time, ``None``
  as fast as possible.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Iterator

from flutterwatch.service import wire
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.sources.pacing import Pacer
from flutterwatch.service.stream import Received


class DataRange:
    """Keep the values in a data-time range ``[start_ns, end_ns)``.

    Parameters
    ----------
    source : the recorded values in log-time order
    start_ns, end_ns : bounds [ns] (None: unbounded)
    stop_after_ns : stop reading once both the accel and flight streams are this far past
        ``end_ns`` [ns] (their values interleave with some jitter; later ones cannot be in range)
    """

    def __init__(
        self,
        source: Iterable[Received],
        start_ns: int | None = None,
        end_ns: int | None = None,
        *,
        stop_after_ns: int = 60_000_000_000,
    ) -> None:
        if start_ns is not None and end_ns is not None and end_ns <= start_ns:
            raise ConfigError(
                f"the replay range must end after it starts, got [{start_ns}, {end_ns}) ns"
            )
        self.source = source
        self.start_ns, self.end_ns = start_ns, end_ns
        self.stop_after_ns = stop_after_ns
        self.skipped: Counter[str] = Counter()
        self.passed: Counter[str] = Counter()
        self.stopped_early = False

    @property
    def bounded(self) -> bool:
        return self.start_ns is not None or self.end_ns is not None

    def _inside(self, r: Received) -> bool:
        v = r.value
        lo = -math.inf if self.start_ns is None else self.start_ns
        hi = math.inf if self.end_ns is None else self.end_ns
        if isinstance(v, wire.AccelBlock):
            return v.end_ns > lo and v.t0_ns < hi
        if isinstance(v, wire.FlightState):
            return lo <= v.time_ns < hi
        return not self.bounded

    def __iter__(self) -> Iterator[Received]:
        beyond: set[str] = set()
        for r in self.source:
            if self._inside(r):
                self.passed[r.stream] += 1
                yield r
                continue
            self.skipped[r.stream] += 1
            if self.end_ns is not None and r.stream in ("accel", "flight"):
                t = r.value.t0_ns if isinstance(r.value, wire.AccelBlock) else r.value.time_ns  # type: ignore[union-attr]
                if t >= self.end_ns + self.stop_after_ns:
                    beyond.add(r.stream)
                    if beyond == {"accel", "flight"}:
                        self.stopped_early = True
                        return


__all__ = ["DataRange", "Pacer"]
