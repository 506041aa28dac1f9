"""Processing order from the data: the same values give the same order, whatever their arrival.

Accelerometer blocks and flight states travel on different keys, so they arrive with jitter
between them (multiplied by the speed-up of a fast simulation or a replay), and a zenoh session,
a queue and an MCAP file may each interleave them differently. :class:`DataTimeOrder` holds the
values back and releases them in one canonical order that depends on the data only:

* every value has a **key** ``(t, rank, n)``: ``t`` its data time (an accelerometer block: the end
  of its span, ``t0 + n/fs``; a flight state: its time), made non-decreasing within its stream
  (a value earlier than its predecessor, e.g. after a publisher restart, takes the
  predecessor's time); ``rank`` the stream's place in ``streams`` (accelerometer blocks before
  flight states at the same instant: a block ``[t0, t)`` holds samples before ``t``); ``n`` the
  value's number within its stream;
* a value is **released** once no value still to come can have a smaller key: for every other
  stream, its *watermark* (the largest ``t`` received) has reached ``t`` (strictly, when that
  stream ranks before this one), or the stream has **ended** (:meth:`end`: its end-of-stream
  sequence number was received), or it is **silent**: nothing arrived from it for more than
  ``timeout_ns`` of *arrival* time (the values' receive times) while the others delivered.

So an accelerometer block is processed only once the flight state covers its span, and the
pipeline after this step sees the same sequence of values whatever the interleaving on the wire,
however far (in data time) one stream runs ahead of the other. Only a silence makes the order
depend on arrival: it is a wall-clock matter (delivery jitter between keys is a fraction of a
second at any speed-up, while 0.2 s of jitter at 50x real time is 10 s of data), and it is
decided on the receive times the values carry, which a session file records with the values in
arrival order, so a replay takes the same decision. Every silence is counted in ``silences`` and
every value that arrives behind values already released in ``late``.

Pure: no I/O, no clock; time from the data and the values' receive times.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Generic, TypeVar

from flutterwatch.service.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class OrderCounts:
    """What the ordering step did, per stream.

    Attributes
    ----------
    held : values held now (waiting for the other streams)
    silences : times another stream's data went on without this one for more than the silence
        allowance (its values were no longer waited for)
    late : values that arrived behind values already released (after a silence)
    """

    held: dict[str, int]
    silences: dict[str, int]
    late: dict[str, int]


class DataTimeOrder(Generic[T]):
    """Release values of several streams in data-time order (see the module docstring).

    Parameters
    ----------
    streams : the streams ordered, in tie-break rank order
    timeout_ns : receive time a stream may stay silent while others deliver before it is no
        longer waited for [ns], >= 0
    """

    def __init__(self, streams: tuple[str, ...], timeout_ns: int) -> None:
        if len(set(streams)) != len(streams) or not streams:
            raise ConfigError(f"streams {streams!r} must be distinct and not empty")
        if isinstance(timeout_ns, bool) or not isinstance(timeout_ns, int) or timeout_ns < 0:
            raise ConfigError(f"timeout_ns = {timeout_ns!r} must be an integer >= 0")
        self.streams = tuple(streams)
        self._rank = {s: i for i, s in enumerate(streams)}
        self._timeout = timeout_ns
        self._arrival: dict[str, int | None] = dict.fromkeys(streams)  # last receive time
        self._heap: list[tuple[int, int, int, T]] = []
        self._wm: dict[str, int | None] = dict.fromkeys(streams)
        self._n = dict.fromkeys(streams, 0)
        self._ended = dict.fromkeys(streams, False)
        self._silent = dict.fromkeys(streams, False)
        self._held = dict.fromkeys(streams, 0)
        self._silences = dict.fromkeys(streams, 0)
        self._late = dict.fromkeys(streams, 0)
        self._released: tuple[int, int] | None = None  # (t, rank) of the last value released
        self._origin: int | None = None  # the first receive time
        self._latest: int | None = None  # the latest receive time

    # ------------------------------------------------------------------ public
    def push(
        self, stream: str, time_ns: int, arrival_ns: int, value: T, *, restart: bool = False
    ) -> list[T]:
        """A value of ``stream`` with data time ``time_ns`` arrived at receive time
        ``arrival_ns``; return the values now due, in order (possibly including this one).
        ``restart``: the value begins a new run of its stream, whose time may be earlier than
        the old run's (it is not made non-decreasing across the restart)."""
        rank = self._rank.get(stream)
        if rank is None:
            raise ConfigError(f"stream {stream!r} is not one of {self.streams}")
        wm = self._wm[stream]
        t = int(time_ns) if wm is None or restart else max(int(time_ns), wm)
        self._wm[stream] = t
        a = int(arrival_ns)
        self._arrival[stream] = a
        if self._origin is None:
            self._origin = a
        self._latest = a if self._latest is None else max(self._latest, a)
        self._silent[stream] = False
        if self._released is not None and (t, rank) < self._released:
            self._late[stream] += 1
        n = self._n[stream]
        self._n[stream] = n + 1
        heapq.heappush(self._heap, (t, rank, n, value))
        self._held[stream] += 1
        return self._release()

    def end(self, stream: str) -> list[T]:
        """``stream`` has ended (nothing more will come from it); return the values now due."""
        if stream not in self._rank:
            raise ConfigError(f"stream {stream!r} is not one of {self.streams}")
        self._ended[stream] = True
        return self._release()

    def reopen(self, stream: str) -> None:
        """``stream`` has started again after :meth:`end` (a new run): wait for it again."""
        self._ended[stream] = False

    def flush(self) -> list[T]:
        """Every value held, in order (the end of all the data)."""
        out = []
        while self._heap:
            out.append(self._pop())
        return out

    def ended(self, stream: str) -> bool:
        return self._ended[stream]

    def watermark(self, stream: str) -> int | None:
        """The largest data time received on ``stream`` [ns], or None."""
        return self._wm[stream]

    @property
    def held(self) -> int:
        return len(self._heap)

    @property
    def counts(self) -> OrderCounts:
        return OrderCounts(dict(self._held), dict(self._silences), dict(self._late))

    # ------------------------------------------------------------------ internals
    def _pop(self) -> T:
        t, rank, _, value = heapq.heappop(self._heap)
        self._held[self.streams[rank]] -= 1
        if self._released is None or (t, rank) > self._released:
            self._released = (t, rank)
        return value

    def _waits_for(self, other: str, t: int, rank: int) -> bool:
        """Whether a value at ``(t, rank)`` must still wait for stream ``other``."""
        if self._ended[other] or self._silent[other]:
            return False
        wm = self._wm[other]
        if wm is not None and (wm > t or (wm == t and self._rank[other] > rank)):
            return False
        last = self._arrival[other]
        since = self._origin if last is None else last  # never heard from: since the start
        if self._latest is not None and since is not None and self._latest - since > self._timeout:
            self._silent[other] = True
            self._silences[other] += 1
            return False
        return True

    def _release(self) -> list[T]:
        out: list[T] = []
        while self._heap:
            t, rank, _, _ = self._heap[0]
            mine = self.streams[rank]
            if any(self._waits_for(s, t, rank) for s in self.streams if s != mine):
                break
            out.append(self._pop())
        return out
