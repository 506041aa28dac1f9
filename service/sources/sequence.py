"""Per-stream sequence checking: gaps, duplicates, out-of-order values and publisher restarts.

Every published stream carries ``(run_id, seq)``: a run id new at each publisher start and a
sequence number consecutive from 0 within it. :class:`SequenceTracker` classifies each arriving
pair against the last one seen:

========== ================================================ ===========
verdict    condition                                        delivered?
========== ================================================ ===========
first      first value of the stream                        yes
ok         same run, ``seq == last + 1``                    yes
gap        same run, ``seq > last + 1`` (``missing`` = hole) yes
restart    a run id not seen before (publisher restarted)   yes
duplicate  same run, ``seq == last``                        no
late       same run, ``seq < last`` (out of order)          no
stale      a run id retired by a restart                    no
========== ================================================ ===========

The counters are plain integers; the tracker is not thread-safe (one consumer thread owns it).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Literal, TypeVar

T = TypeVar("T")

Verdict = Literal["first", "ok", "gap", "restart", "duplicate", "late", "stale"]
DELIVERED: frozenset[str] = frozenset({"first", "ok", "gap", "restart"})


@dataclass(frozen=True, slots=True)
class SeqCheck:
    """The verdict on one value; ``missing`` is the number of values skipped by a gap."""

    verdict: Verdict
    missing: int = 0

    @property
    def delivered(self) -> bool:
        return self.verdict in DELIVERED


@dataclass(frozen=True, slots=True)
class SequenceStats:
    """Counters of one stream (see the module table)."""

    seen: int = 0
    gaps: int = 0
    missing: int = 0
    duplicates: int = 0
    late: int = 0
    restarts: int = 0
    stale: int = 0
    run_id: str = ""
    last_seq: int = -1


class SequenceTracker:
    """Classify ``(run_id, seq)`` pairs of one stream; keeps the last ``retired_runs`` run ids."""

    def __init__(self, retired_runs: int = 16) -> None:
        self.run_id: str | None = None
        self.last_seq = -1
        self._retired: deque[str] = deque(maxlen=retired_runs)
        self._counts = dict.fromkeys(
            ("seen", "gaps", "missing", "duplicates", "late", "restarts", "stale"), 0
        )

    def check(self, run_id: str, seq: int) -> SeqCheck:
        c = self._counts
        c["seen"] += 1
        if run_id != self.run_id:
            if run_id in self._retired:
                c["stale"] += 1
                return SeqCheck("stale")
            first = self.run_id is None
            if not first:
                self._retired.append(self.run_id)  # type: ignore[arg-type]
                c["restarts"] += 1
            self.run_id, self.last_seq = run_id, seq
            return SeqCheck("first" if first else "restart")
        if seq == self.last_seq + 1:
            self.last_seq = seq
            return SeqCheck("ok")
        if seq > self.last_seq:
            missing = seq - self.last_seq - 1
            c["gaps"] += 1
            c["missing"] += missing
            self.last_seq = seq
            return SeqCheck("gap", missing)
        if seq == self.last_seq:
            c["duplicates"] += 1
            return SeqCheck("duplicate")
        c["late"] += 1
        return SeqCheck("late")

    def stats(self) -> SequenceStats:
        return SequenceStats(**self._counts, run_id=self.run_id or "", last_seq=self.last_seq)


# --------------------------------------------------------------------------- the guard
@dataclass(slots=True)
class _Chain:
    """Values that do not continue the current stream: a new run, or the current run after a
    jump; held until confirmed."""

    run_id: str
    items: list[tuple[int, int, int, object]]  # (seq, time_ns, receive_ns, item)
    since_ns: int  # receive time from which the chain has been uninterrupted
    interrupted: bool = False
    fresh: int = 1  # values received since then

    @property
    def last(self) -> tuple[int, int, int, object]:
        return self.items[-1]


@dataclass(frozen=True, slots=True)
class GuardStats:
    """What :class:`StreamGuard` held back or refused beyond the sequence counters.

    Attributes
    ----------
    held : values held now in unconfirmed chains
    confirmed_restarts, confirmed_jumps : chains believed (a new run; a jump in the current run)
    unconfirmed : values discarded from chains never confirmed (overtaken by the current stream,
        or pushed out by the bounds)
    suspect : chains that the current stream interrupted (values of two publishers at once)
    """

    held: int = 0
    confirmed_restarts: int = 0
    confirmed_jumps: int = 0
    unconfirmed: int = 0
    suspect: int = 0


class StreamGuard:
    """Admit the values of one stream, believing no restart or jump on one message.

    A value *continues* the current stream when it has its run id, the next sequence number and
    a data time from the previous value's on to ``max_step_ns`` after its end. Anything else
    that is not a duplicate, late or stale value (see :class:`SequenceTracker`) starts or extends
    a *chain*: values of one run with consecutive sequence numbers and non-decreasing times. A
    chain is held, not delivered, until it is **confirmed**: no value of the current stream
    received for ``confirm_intervals`` times the current stream's usual interval between values
    (receive time; ``default_window_ns`` before that is known), and at least ``confirm_values``
    values of the chain received in that time (values from before an interruption by the
    current stream do not count). Then the current run is retired (a new run: verdict ``restart``) or moved on (a jump
    in the current run: verdict ``gap``) and the chain is delivered in order. So a forged
    message with a new run id, a sequence number far ahead or an absurd time, or a forged stream
    interleaved with the real one, cuts nothing off: the real values keep coming, the forged
    ones stay held (never longer than the real stream keeps coming) and are dropped once
    overtaken or over the bounds (counted). A real restart or gap is believed a few intervals
    later and delivered whole. :meth:`poll` confirms on the clock when nothing arrives;
    :meth:`flush` (the end of the data) delivers the chains the current stream never
    interrupted.

    Parameters
    ----------
    confirm_values, confirm_intervals, default_window_ns : what confirms a chain
    max_step_ns : largest data-time step that still continues the stream [ns]
    max_chains, max_held : bounds on the chains and on the values held per chain
    retired_runs : run ids remembered as retired
    """

    def __init__(
        self,
        *,
        confirm_values: int = 3,
        confirm_intervals: float = 4.0,
        default_window_ns: int = 500_000_000,
        max_step_ns: int = 5_000_000_000,
        max_chains: int = 8,
        max_held: int = 4096,
        retired_runs: int = 16,
    ) -> None:
        self.tracker = SequenceTracker(retired_runs)
        self.confirm_values, self.confirm_intervals = confirm_values, confirm_intervals
        self.default_window_ns = default_window_ns
        self.max_step_ns = max_step_ns
        self.max_chains, self.max_held = max_chains, max_held
        self._chains: list[_Chain] = []
        self._last_t: int | None = None  # data time of the current stream's last value
        self._last_span = 0
        self._last_rx: int | None = None  # its receive time
        self._interval: float | None = None  # the usual receive interval (EWMA) [ns]
        self._counts = dict.fromkeys(
            ("confirmed_restarts", "confirmed_jumps", "unconfirmed", "suspect"), 0
        )

    # ------------------------------------------------------------------ public
    def admit(
        self, run_id: str, seq: int, time_ns: int, receive_ns: int, item: T, span_ns: int = 0
    ) -> list[tuple[T, SeqCheck]]:
        """One value received (data time ``time_ns``, covering ``span_ns`` [ns]; receive time
        ``receive_ns``); return the values now delivered with their verdicts (possibly none,
        possibly held ones)."""
        tr = self.tracker
        if tr.run_id is None:
            return [(item, self._take(run_id, seq, time_ns, span_ns, receive_ns))]
        if run_id == tr.run_id and seq <= tr.last_seq:
            return [(item, tr.check(run_id, seq))]  # duplicate or late
        if run_id != tr.run_id and run_id in tr._retired:
            return [(item, tr.check(run_id, seq))]  # stale
        if self._continues(run_id, seq, time_ns):
            out: list[tuple[T, SeqCheck]] = [
                (item, self._take(run_id, seq, time_ns, span_ns, receive_ns))
            ]
            out += self._rejoin()
            self._interrupt(receive_ns)
            return out
        self._hold(run_id, seq, time_ns, receive_ns, item, span_ns)
        return self._confirm(receive_ns)

    def poll(self, now_ns: int) -> list[tuple[T, SeqCheck]]:
        """Nothing arrived: the chains confirmed by ``now_ns`` (receive clock) [ns]."""
        return self._confirm(now_ns)

    def flush(self) -> list[tuple[T, SeqCheck]]:
        """The end of the data: deliver the chains the current stream never interrupted."""
        out: list[tuple[T, SeqCheck]] = []
        for c in list(self._chains):
            if c in self._chains and not c.interrupted:
                out += self._deliver(c)
        self._counts["unconfirmed"] += sum(len(c.items) for c in self._chains)
        self._chains = []
        return out

    def stats(self) -> GuardStats:
        return GuardStats(sum(len(c.items) for c in self._chains), **self._counts)

    # ------------------------------------------------------------------ internals
    def _continues(self, run_id: str, seq: int, time_ns: int) -> bool:
        tr = self.tracker
        return (
            run_id == tr.run_id
            and seq == tr.last_seq + 1
            and self._last_t is not None
            and self._last_t <= time_ns <= self._last_t + self._last_span + self.max_step_ns
        )

    def _rejoin(self) -> list[tuple[T, SeqCheck]]:
        """Chains that continue the current stream now (a late value closed their gap)."""
        out: list[tuple[T, SeqCheck]] = []
        again = True
        while again:
            again = False
            for c in self._chains:
                seq, t, _, _ = c.items[0]
                if self._continues(c.run_id, seq, t):
                    self._chains.remove(c)
                    for s, ti, rx, (item, span) in c.items:  # type: ignore[misc]
                        out.append((item, self._take(c.run_id, s, ti, span, rx)))
                    again = True
                    break
        return out

    def _take(self, run_id: str, seq: int, time_ns: int, span_ns: int, receive_ns: int) -> SeqCheck:
        check = self.tracker.check(run_id, seq)
        self._last_t, self._last_span = time_ns, span_ns
        if self._last_rx is not None and receive_ns > self._last_rx:
            d = float(receive_ns - self._last_rx)
            self._interval = d if self._interval is None else 0.9 * self._interval + 0.1 * d
        self._last_rx = receive_ns if self._last_rx is None else max(self._last_rx, receive_ns)
        return check

    def _interrupt(self, receive_ns: int) -> None:
        """A value of the current stream: every chain waits anew; overtaken ones go."""
        tr = self.tracker
        keep = []
        for c in self._chains:
            if c.run_id == tr.run_id and c.items[0][0] <= tr.last_seq:
                self._counts["unconfirmed"] += len(c.items)
                continue
            if not c.interrupted:
                c.interrupted = True
                self._counts["suspect"] += 1
            c.since_ns, c.fresh = receive_ns, 0
            keep.append(c)
        self._chains = keep

    def _hold(
        self, run_id: str, seq: int, time_ns: int, receive_ns: int, item: object, span_ns: int
    ) -> None:
        for c in self._chains:
            s, t, _, _ = c.last
            if c.run_id == run_id and seq == s + 1 and time_ns >= t:
                if len(c.items) >= self.max_held:
                    self._counts["unconfirmed"] += 1
                    c.items.pop(0)
                c.items.append((seq, time_ns, receive_ns, (item, span_ns)))
                c.fresh += 1
                return
        if len(self._chains) >= self.max_chains:
            old = self._chains.pop(0)
            self._counts["unconfirmed"] += len(old.items)
        self._chains.append(
            _Chain(run_id, [(seq, time_ns, receive_ns, (item, span_ns))], receive_ns)
        )

    def _window(self) -> float:
        if self._interval is None:
            return float(self.default_window_ns)
        return self.confirm_intervals * self._interval

    def _confirm(self, now_ns: int) -> list[tuple[T, SeqCheck]]:
        out: list[tuple[T, SeqCheck]] = []
        while True:
            w = self._window()
            ready = [
                c
                for c in self._chains
                if c.fresh >= self.confirm_values and now_ns - c.since_ns >= w
            ]
            if not ready:
                return out
            out += self._deliver(ready[0])

    def _deliver(self, c: _Chain) -> list[tuple[T, SeqCheck]]:
        self._chains.remove(c)
        tr = self.tracker
        self._counts["confirmed_restarts" if c.run_id != tr.run_id else "confirmed_jumps"] += 1
        out = []
        for seq, t, rx, (item, span) in c.items:  # type: ignore[misc]
            out.append((item, self._take(c.run_id, seq, t, span, rx)))
        # chains of the retired run or behind the new position are obsolete
        for other in list(self._chains):
            if (
                other.run_id != tr.run_id
                and other.run_id in tr._retired
                or (other.run_id == tr.run_id and other.items[0][0] <= tr.last_seq)
            ):
                self._chains.remove(other)
                self._counts["unconfirmed"] += len(other.items)
        return out
