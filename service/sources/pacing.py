"""Pacing: release values at N x the rate of their own time stamps (the one pacer).

Used by ``flutterwatch simulate`` (values due on the sample clock) and by replay (values at
their recorded log times). ``now`` and ``sleep`` are injectable (monotonic seconds) for tests;
with a ``stop`` event the waits end as soon as it is set, and iteration stops.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Generic, TypeVar

from flutterwatch.service.errors import ConfigError

T = TypeVar("T")


class Pacer(Generic[T]):
    """Yield ``items`` no earlier than ``start + (stamp(item) - origin) / speedup``.

    Parameters
    ----------
    items : the values, in order
    speedup : x real time; None: as fast as possible (no clock read at all)
    stamp : an item's time [ns] (default: its ``log_time_ns``)
    origin_ns : the stamp released at the start (None: the first item's stamp)
    stop : an event that ends the waits and the iteration

    Attributes
    ----------
    slept_s : total time waited [s]
    max_late_s : the largest lateness of a released item behind its due instant [s]
    stopped : iteration ended because ``stop`` was set (not because the items ran out)
    """

    def __init__(
        self,
        items: Iterable[T],
        speedup: float | None,
        *,
        stamp: Callable[[T], int] = lambda r: r.log_time_ns,  # type: ignore[attr-defined]
        origin_ns: int | None = None,
        stop: threading.Event | None = None,
        now: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ) -> None:
        if speedup is not None and not (math.isfinite(speedup) and speedup > 0):
            raise ConfigError(f"--speedup must be a number > 0 (x real time), got {speedup!r}")
        self.items, self.speedup, self.stamp = items, speedup, stamp
        self.origin_ns, self.stop = origin_ns, stop
        self._now = now
        self._sleep = (
            sleep if sleep is not None else (stop.wait if stop is not None else time.sleep)
        )
        self.slept_s = 0.0
        self.max_late_s = 0.0
        self.stopped = False

    def _stopped(self) -> bool:
        self.stopped = self.stop is not None and self.stop.is_set()
        return self.stopped

    def __iter__(self) -> Iterator[T]:
        if self.speedup is None:
            for item in self.items:
                if self._stopped():
                    return
                yield item
            return
        origin = self.origin_ns
        w0: float | None = None
        for item in self.items:
            t = self.stamp(item)
            if w0 is None:
                w0 = self._now()
                origin = t if origin is None else origin
            due = w0 + (t - origin) * 1e-9 / self.speedup
            while (ahead := due - self._now()) > 0 and not self._stopped():
                self._sleep(ahead)
                self.slept_s += ahead
            if self._stopped():
                return
            self.max_late_s = max(self.max_late_s, self._now() - due)
            yield item
