"""De-duplication of alarms: each (kind, mode) is raised once until it is cleared.

States per key: *clear* -> (alarm) -> *active*; *active* -> (alarm of a higher level) -> *active*
again, re-raised (escalation); *active* -> (``clear_after`` consecutive assessments without an
alarm) -> *clear*, reported as cleared. An alarm of the same or a lower level while active is not
re-raised (the latched level stays). A key that was not assessed (e.g. the mode was not identified
at this test point) keeps its state.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from service.errors import ConfigError
from service.steps.alarms.types import LEVEL_RANK, Alarm, AlarmKind, Assessment, ModeRef

Key = tuple[AlarmKind, ModeRef]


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
    """

    def __init__(self, clear_after: int = 1) -> None:
        if isinstance(clear_after, bool) or not isinstance(clear_after, int) or clear_after < 1:
            raise ConfigError(f"clear_after must be an integer >= 1, got {clear_after!r}")
        self.clear_after = clear_after
        self._active: dict[Key, Alarm] = {}
        self._quiet: dict[Key, int] = {}

    @property
    def active(self) -> tuple[Alarm, ...]:
        """The latched alarms, most severe first."""
        return tuple(sorted(self._active.values(), key=lambda a: -LEVEL_RANK[a.level]))

    def update(self, assessments: Iterable[Assessment]) -> LatchUpdate:
        """Apply one evaluation's assessments; return what was raised and cleared."""
        raised: list[Alarm] = []
        cleared: list[Alarm] = []
        for a in assessments:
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

    def clear(self, kind: AlarmKind, mode: ModeRef) -> Alarm | None:
        """Clear one alarm by hand (an engineer's acknowledgement); return it if it was active."""
        self._quiet.pop((kind, mode), None)
        return self._active.pop((kind, mode), None)

    def reset(self) -> None:
        """Forget every alarm (e.g. a new flight)."""
        self._active.clear()
        self._quiet.clear()
