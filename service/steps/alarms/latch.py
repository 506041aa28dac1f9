"""De-duplication of alarms: each (kind, mode) is raised once until it is cleared.

States per key: *clear* -> (alarm) -> *active*; *active* -> (alarm of a higher level) -> *active*
again, re-raised (escalation); *active* -> (``clear_after`` consecutive assessments without an
alarm) -> *clear*, reported as cleared. An alarm of the same or a lower level while active is not
re-raised (the latched level stays). A key that was not assessed (e.g. the mode was not identified
at this test point) keeps its state.

Keys are ``(kind, mode)``. Unmatched modes (no predicted mode) are told apart by frequency: an
unmatched assessment takes the key of the known unmatched mode of its kind within
``unmatched_tolerance`` (relative frequency; the nearest), else a key of its own named by its
frequency, so one unmatched mode's clear never cancels another's alarm.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass

from flutterwatch.service.errors import ConfigError
from flutterwatch.service.steps.alarms.types import (
    LEVEL_RANK,
    Alarm,
    AlarmKey,
    AlarmKind,
    Assessment,
    ModeRef,
    alarm_key,
)

Key = AlarmKey


@dataclass(frozen=True, slots=True)
class LatchUpdate:
    """What changed: alarms newly raised (or escalated), and alarms cleared."""

    raised: tuple[Alarm, ...] = ()
    cleared: tuple[Alarm, ...] = ()


class AlarmLatch:
    """The de-duplicating state machine (see the module docstring).

    Parameters
    ----------
    clear_after : consecutive assessments without the alarm that clear it, >= 1
    unmatched_tolerance : relative frequency within which an unmatched mode is the same one
    """

    def __init__(self, clear_after: int = 1, unmatched_tolerance: float = 0.10) -> None:
        if isinstance(clear_after, bool) or not isinstance(clear_after, int) or clear_after < 1:
            raise ConfigError(f"clear_after must be an integer >= 1, got {clear_after!r}")
        self.clear_after = clear_after
        self.unmatched_tolerance = unmatched_tolerance
        self._active: dict[Key, Alarm] = {}
        self._quiet: dict[Key, int] = {}
        self._unmatched: dict[str, list[float]] = {}  # kind -> frequencies naming unmatched modes

    @property
    def active(self) -> tuple[Alarm, ...]:
        """The latched alarms, most severe first."""
        return tuple(sorted(self._active.values(), key=lambda a: -LEVEL_RANK[a.level]))

    def _named(self, a: Assessment) -> Assessment:
        """An unmatched assessment under the frequency of the unmatched mode it is."""
        if a.mode is not None or a.unmatched_hz is None:
            return a
        f = float(a.unmatched_hz)
        known = self._unmatched.setdefault(a.kind, [])
        near = [g for g in known if abs(f - g) <= self.unmatched_tolerance * g]
        if near:
            name = min(near, key=lambda g: abs(f - g))
        else:
            name = f
            known.append(f)
        alarm = None if a.alarm is None else dataclasses.replace(a.alarm, unmatched_hz=name)
        return dataclasses.replace(a, alarm=alarm, unmatched_hz=name)

    def update(self, assessments: Iterable[Assessment]) -> LatchUpdate:
        """Apply one evaluation's assessments; return what was raised and cleared."""
        raised: list[Alarm] = []
        cleared: list[Alarm] = []
        for a in map(self._named, assessments):
            key = a.key
            current = self._active.get(key)
            if a.alarm is not None:
                self._quiet[key] = 0
                if current is None or LEVEL_RANK[a.alarm.level] > LEVEL_RANK[current.level]:
                    self._active[key] = a.alarm
                    raised.append(a.alarm)
            elif current is not None:
                n = self._quiet.get(key, 0) + 1
                self._quiet[key] = n
                if n >= self.clear_after:
                    cleared.append(self._active.pop(key))
                    del self._quiet[key]
        return LatchUpdate(tuple(raised), tuple(cleared))

    def clear(
        self, kind: AlarmKind, mode: ModeRef, unmatched_hz: float | None = None
    ) -> Alarm | None:
        """Clear one alarm by hand (an engineer's acknowledgement); return it if it was active."""
        key = alarm_key(kind, mode, unmatched_hz)
        self._quiet.pop(key, None)
        return self._active.pop(key, None)

    def reset(self) -> None:
        """Forget every alarm (e.g. a new flight)."""
        self._active.clear()
        self._quiet.clear()
        self._unmatched.clear()
