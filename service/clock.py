"""Clocks injected into the steps that need the time (integer nanoseconds).

The live monitor uses :class:`WallClock`; replay uses :class:`VirtualClock`, advanced by the data's
own timestamps, so a replayed session takes the same decisions at the same (data) times as the live
one did. After getsentry/arroyo ``arroyo/utils/clock.py`` (``SystemClock`` / ``MockedClock``).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

from flutterwatch.service.errors import ConfigError


@runtime_checkable
class Clock(Protocol):
    """Anything that tells the current time in integer nanoseconds since the Unix epoch."""

    def now_ns(self) -> int:
        """Current time [ns]."""
        ...

    def observe(self, log_time_ns: int) -> None:
        """A value stamped ``log_time_ns`` is being processed: a wall clock ignores it, a
        virtual clock (replay) moves to it. The pipeline's loop calls this for every value."""
        ...


class WallClock:
    """The system's wall clock (``time.time_ns``)."""

    __slots__ = ()

    def now_ns(self) -> int:
        return time.time_ns()

    def observe(self, log_time_ns: int) -> None:
        """Live: the wall clock runs by itself."""


class VirtualClock:
    """A clock that only moves when told to: by the data's timestamps (replay) or by a test.

    It never goes backwards: :meth:`advance_to` with an earlier time is ignored (an out-of-order
    message does not rewind the clock) and returns False.

    Parameters
    ----------
    start_ns : initial time [ns], >= 0
    """

    __slots__ = ("_now_ns",)

    def __init__(self, start_ns: int = 0) -> None:
        if not isinstance(start_ns, int) or isinstance(start_ns, bool) or start_ns < 0:
            raise ConfigError(f"start_ns must be an integer >= 0, got {start_ns!r}")
        self._now_ns = start_ns

    def now_ns(self) -> int:
        return self._now_ns

    def observe(self, log_time_ns: int) -> None:
        """Replay: the clock follows the recorded log times (:meth:`advance_to`)."""
        self.advance_to(log_time_ns)

    def advance_to(self, time_ns: int) -> bool:
        """Move to ``time_ns`` if it is later than now; return whether the clock moved."""
        t = int(time_ns)
        if t > self._now_ns:
            self._now_ns = t
            return True
        return False

    def advance_by(self, duration_ns: int) -> None:
        """Move forward by ``duration_ns`` >= 0 (the analogue of arroyo's ``MockedClock.sleep``)."""
        d = int(duration_ns)
        if d < 0:
            raise ConfigError(f"duration_ns must be >= 0, got {duration_ns!r}")
        self._now_ns += d

    def __repr__(self) -> str:
        return f"VirtualClock(now_ns={self._now_ns})"
