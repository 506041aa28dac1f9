"""Progress of long runs for people: a bar on a terminal, a line every few seconds otherwise.

Driven by a callback (``update(done, total)``) from the work's loop, so the numerical core prints
nothing; writes to stderr, so results on stdout (tables, JSON) stay clean.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class Progress:
    """Progress of a long run: ``update(done, total)`` from the work's callback.

    On a terminal a bar redrawn in place (at most 10 times a second); otherwise a line every
    ``every_s`` seconds; nothing for runs shorter than ``after_s``. Writes to stderr, so the
    results on stdout (tables, JSON) stay clean.
    """

    def __init__(
        self,
        what: str,
        unit: str = "",
        *,
        stream: TextIO | None = None,
        every_s: float = 5.0,
        after_s: float = 2.0,
        clock: Any = time.monotonic,
    ) -> None:
        self.what, self.unit = what, unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = 0.1 if self.tty else every_s
        self.after_s, self.clock = after_s, clock
        self.t0 = clock()
        self._last = self.t0
        self._shown = False
        self.lines = 0

    def update(self, done: float, total: float) -> None:
        now = self.clock()
        if now - self.t0 < self.after_s or now - self._last < self.every_s:
            return
        self._last = now
        self._draw(done, total, now)

    def _draw(self, done: float, total: float, now: float) -> None:
        frac = 0.0 if total <= 0 else min(max(done / total, 0.0), 1.0)
        el = now - self.t0
        eta = f", {el / frac - el:.0f} s left" if 0 < frac < 1 else ""
        amount = f"{done:g}/{total:g}{' ' + self.unit if self.unit else ''}"
        if self.tty:
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            self.stream.write(f"\r{self.what} [{bar}] {100 * frac:3.0f} % {amount}{eta}  ")
        else:
            self.stream.write(f"{self.what}: {100 * frac:.0f} % ({amount}), {el:.0f} s{eta}\n")
        self.stream.flush()
        self._shown = True
        self.lines += 1

    def close(self) -> None:
        if self._shown and self.tty:
            self.stream.write("\n")
            self.stream.flush()
