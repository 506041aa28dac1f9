"""The monitor's zenoh outputs: estimates and alarms published, status answered on query.

Estimates go to ``<prefix>/<aircraft>/estimate``, raised alarms to ``.../alarm`` and the go /
no-go after each test point to ``.../decision`` and the updated flutter speed to
``.../model_update`` (JSON status messages), as protobuf wire
messages, through :class:`flutterwatch.service.transport.Publisher` (blocking congestion
control: nothing is dropped silently). With ``cache_samples > 0`` the publishers are advanced
ones that keep the latest values for late-joining advanced subscribers (a display started
mid-session still gets the alarms). The status queryable (``.../status``) is opened next to them
by :class:`StatusService`; it answers from the pipeline's snapshot, never computing on zenoh's
thread.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import zenoh

from flutterwatch.service import wire
from flutterwatch.service.events import (
    AlarmEvent,
    DecisionEvent,
    EstimateEvent,
    Event,
    ModelUpdateEvent,
)
from flutterwatch.service.transport import Publisher, StatusQueryable


class ZenohSink:
    """Publish every estimate and every raised alarm.

    Parameters
    ----------
    session : an open zenoh session
    keys : the aircraft's key expressions
    cache_samples : history kept per stream for late joiners (0: plain publishers)
    """

    def __init__(
        self, session: zenoh.Session, keys: wire.Keys, *, cache_samples: int = 256, auth: Any = None
    ) -> None:
        self.keys = keys
        self._estimates = Publisher(
            session, keys.estimate, wire.EstimateMsg, cache_samples=cache_samples, auth=auth
        )
        self._alarms = Publisher(
            session, keys.alarm, wire.AlarmMsg, cache_samples=cache_samples, auth=auth
        )
        self._decisions = Publisher(
            session, keys.decision, wire.StatusMsg, cache_samples=cache_samples, auth=auth
        )
        self._updates = Publisher(
            session, keys.model_update, wire.StatusMsg, cache_samples=cache_samples, auth=auth
        )

    @property
    def published(self) -> dict[str, int]:
        return {
            "estimate": self._estimates.published,
            "alarm": self._alarms.published,
            "decision": self._decisions.published,
            "model_update": self._updates.published,
        }

    def handle(self, event: Event) -> None:
        if isinstance(event, EstimateEvent):
            self._estimates.put(event.estimate)
        elif isinstance(event, AlarmEvent) and event.action == "raised":
            self._alarms.put(event.alarm)
        elif isinstance(event, DecisionEvent):
            self._decisions.put(event.message)
        elif isinstance(event, ModelUpdateEvent):
            self._updates.put(event.message)

    def close(self) -> None:
        self._estimates.close()
        self._alarms.close()
        self._decisions.close()
        self._updates.close()


class StatusService:
    """The status queryable on ``keys.status``: ``provider()`` as JSON (see docs/monitor.md)."""

    def __init__(
        self, session: zenoh.Session, keys: wire.Keys, provider: Callable[[], Mapping[str, Any]]
    ) -> None:
        self._q = StatusQueryable(session, keys.status, provider)

    @property
    def replies(self) -> int:
        return self._q.replies

    def handle(self, event: Event) -> None:
        pass  # answers queries; sees no events

    def close(self) -> None:
        self._q.close()
