"""What the pipeline emits, and where it goes: the event types and the :class:`Sink` protocol.

Every sink (``flutterwatch.service.sinks``: the MCAP log, the rerun overlay, zenoh publishers,
the report, the console) implements :class:`Sink`; *writers* (the MCAP session writer, the rerun
overlay writer) are what sinks write with, and have no ``handle``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from flutterwatch.service import wire
from flutterwatch.service.steps.alarms.decision import NextPointDecision
from flutterwatch.service.steps.identify_step import IdentResult, Spectrum
from flutterwatch.service.steps.match import MatchedMode
from flutterwatch.service.steps.model_update import ModelUpdate
from flutterwatch.service.steps.segment import TestPointEnd, TestPointStart
from flutterwatch.service.stream import Received


@dataclass(frozen=True, slots=True)
class TestPointEvent:
    """A test point started or ended (``segment`` is the segmenter's value)."""

    __test__ = False

    kind: Literal["start", "end"]
    test_point_id: str
    segment: TestPointStart | TestPointEnd


@dataclass(frozen=True, slots=True)
class EstimateEvent:
    """An identification: the wire message and what produced it.

    Attributes
    ----------
    estimate : the message published and logged
    modes : the matched modes, with the predictions at the same EAS
    result : the identification step's result (stabilisation diagram ...)
    spectrum : the window's spectrum, when spectra are wanted (sliding windows only)
    test_point : the segmenter's test point (test-point estimates only)
    """

    estimate: wire.EstimateMsg
    modes: tuple[MatchedMode, ...]
    result: IdentResult
    spectrum: Spectrum | None = None
    test_point: TestPointEnd | None = None


@dataclass(frozen=True, slots=True)
class AlarmEvent:
    """An alarm raised (or escalated) or cleared, from a test point or a sliding window."""

    alarm: wire.AlarmMsg
    action: Literal["raised", "cleared"]
    window: wire.WindowKind


@dataclass(frozen=True, slots=True)
class DecisionEvent:
    """After a test point: go / no-go for the next planned point, the flutter-speed estimates of
    the data and the notes (:mod:`flutterwatch.service.steps.alarms.decision`); ``message`` is its wire form
    (a JSON status message, published on the aircraft's ``decision`` key)."""

    test_point_id: str
    airspeed_eas_m_s: float
    time_ns: int
    decision: NextPointDecision
    message: wire.StatusMsg
    new_notes: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class ModelUpdateEvent:
    """After a test point: the model updated from every matched measurement so far and its
    flutter speed +- sigma per mode (:mod:`flutterwatch.service.steps.model_update`; ``update``
    None when the update is skipped, e.g. no model); ``message`` is its wire form (a JSON status
    message, published on the aircraft's ``model_update`` key)."""

    test_point_id: str
    airspeed_eas_m_s: float
    time_ns: int
    update: ModelUpdate | None
    message: wire.StatusMsg
    new_notes: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class StatusEvent:
    """A health snapshot (every ``status_interval_s`` of data, and a final one)."""

    time_ns: int
    status: Mapping[str, Any]
    final: bool = False


Event = (
    Received
    | TestPointEvent
    | EstimateEvent
    | AlarmEvent
    | DecisionEvent
    | ModelUpdateEvent
    | StatusEvent
)


class Sink(Protocol):
    """Where events go. ``handle`` runs on the pipeline thread: keep it quick."""

    def handle(self, event: Event) -> None: ...

    def close(self) -> None: ...
