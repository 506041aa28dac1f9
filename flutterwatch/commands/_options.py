"""Options every command shares, and the conventions of the command lines (issue #16).

* help on every option with its default shown (:class:`HelpFormatter`);
* ``--units si|knots|ft/s``: the airspeed unit of what is printed for people
  (:mod:`flutterwatch.service.display`; files keep SI);
* deprecated aliases that still work and say so on stderr (:class:`DeprecatedAlias`): replay's
  ``--speed`` (now ``--speedup``), identify's ``--speed`` (now ``--airspeed``), the pipeline
  configuration's ``--alarm-config`` (now ``--config``);
* progress on long runs (:class:`Progress`): a bar on a terminal, a line every few seconds
  otherwise; driven by a callback, so the numerical core prints nothing.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from flutterwatch.service import display
from flutterwatch.service.progress import Progress  # noqa: F401 - re-exported for the commands


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults shown as ``(default: X)``, except where there is none to show (None, False)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (
            "%(default)" in text
            or action.default in (None, False, argparse.SUPPRESS)
            or "default" in text
        ):
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            text += " (default: %(default)s)"
        return text


class DeprecatedAlias(argparse.Action):
    """An option with a new name and old aliases: the old spelling works and warns once."""

    def __init__(self, option_strings: Sequence[str], dest: str, *, new: str, **kw: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kw)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        if option_string is not None and option_string != self.new:
            print(
                f"{parser.prog}: warning: {option_string} is deprecated, use {self.new}",
                file=sys.stderr,
            )
        setattr(namespace, self.dest, values)


def add_common(p: argparse.ArgumentParser) -> None:
    """The options of every command (after its own): ``--units``."""
    if any("--units" in a.option_strings for a in p._actions):
        return
    p.add_argument(
        "--units",
        choices=display.SPEED_UNITS,
        default="si",
        help="airspeed unit of what is printed for people (si = m/s, knots, ft/s); "
        "files keep SI values",
    )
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
