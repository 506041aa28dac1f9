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
from typing import Literal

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
