"""Options every command shares, and the conventions of the command lines (issue #16).

* help on every option with its default shown (:class:`HelpFormatter`);
* ``--units si|knots|ft/s``: the airspeed unit of what is printed for people
  (:mod:`service.display`; files keep SI);
* deprecated aliases that still work and say so on stderr (:class:`DeprecatedAlias`): replay's
  ``--speed`` (now ``--speedup``), identify's ``--speed`` (now ``--airspeed``), the pipeline
  configuration's ``--alarm-config`` (now ``--config``);
* progress on long runs (:class:`Progress`): a bar on a terminal, a line every few seconds
  otherwise; driven by a callback, so the numerical core prints nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Any, TextIO

from service import display


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults shown as ``(default: X)``, except where there is none to show (None, False)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "%(default)" in text or action.default in (None, False, argparse.SUPPRESS) \
                or "default" in text:
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            text += " (default: %(default)s)"
        return text


class DeprecatedAlias(argparse.Action):
    """An option with a new name and old aliases: the old spelling works and warns once."""

    def __init__(self, option_strings: Sequence[str], dest: str, *, new: str, kind: Any = None,
                 **kw: Any) -> None:
        self.new, self.kind = new, kind
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        if option_string is not None and option_string != self.new:
            print(f"{parser.prog}: warning: {option_string} is deprecated, use {self.new}",
                  file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_common(p: argparse.ArgumentParser) -> None:
    """The options of every command (after its own): ``--units``."""
    if any("--units" in a.option_strings for a in p._actions):
        return
    p.add_argument("--units", choices=display.SPEED_UNITS, default="si",
                   help="airspeed unit of what is printed for people (si = m/s, knots, ft/s); "
                        "files keep SI values")
    p.formatter_class = HelpFormatter


def apply_common(args: argparse.Namespace) -> None:
    """Act on the shared options (before the command runs)."""
    display.set_speed_unit(getattr(args, "units", "si") or "si")


ALARM_RANK = {"advisory": 1, "caution": 2, "warning": 3}


def fail_on_code(alarms: Sequence[dict[str, Any]], level: str | None) -> int:
    """``--fail-on LEVEL``: 1 when an alarm raised had ``LEVEL`` or a higher one, else 0."""
    if level is None:
        return 0
    worst = max((ALARM_RANK.get(str(a.get("level")), 0) for a in alarms), default=0)
    return 1 if worst >= ALARM_RANK[level] else 0


class Progress:
    """Progress of a long run: ``update(done, total)`` from the work's callback.

    On a terminal a bar redrawn in place (at most 10 times a second); otherwise a line every
    ``every_s`` seconds; nothing for runs shorter than ``after_s``. Writes to stderr, so the
    results on stdout (tables, JSON) stay clean.
    """

    def __init__(self, what: str, unit: str = "", *, stream: TextIO | None = None,
                 every_s: float = 5.0, after_s: float = 2.0,
                 clock: Any = time.monotonic) -> None:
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
