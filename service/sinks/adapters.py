"""Pipeline sinks around the MCAP writer, the rerun sink and the console.

* :class:`McapLogSink`: every received value as received (the payload bytes, its receive log
  time), every estimate and raised alarm (log time: the pipeline clock), on the aircraft's keys
  as topics; the loci as an attachment and the configuration as metadata are written at open by
  the caller (:func:`flutterwatch.service.monitor.open_mcap`), the final ingest health as metadata at close.
* :class:`RerunLogSink`: the overlay through :class:`flutterwatch.service.overlay.writer.RerunWriter`'s
  contract (predictions once, raw signals, estimates, spectrum, stabilisation, alarms, health).
* :class:`ConsoleSink`: one line per test point, test-point estimate and alarm, and a health
  line every status interval.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from flutterwatch.service import display, wire
from flutterwatch.service.errors import RecordingError
from flutterwatch.service.events import (
    AlarmEvent,
    DecisionEvent,
    EstimateEvent,
    Event,
    ModelUpdateEvent,
    StatusEvent,
    TestPointEvent,
)
from flutterwatch.service.recording.writer import SessionWriter, publish_time_of
from flutterwatch.service.sinks.decision_aids import trend_curve
from flutterwatch.service.sinks.foxglove_topics import ALARM_LOG_LEVEL, DECISION_LOG_LEVEL
from flutterwatch.service.stream import Received

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile

LOG_TIME_METADATA = "flutterwatch.log_time"  # present (log_time: data) under the data convention


class McapLogSink:
    """Log the session into an open :class:`SessionWriter` (closed, i.e. finished, at :meth:`close`).

    Parameters
    ----------
    sink : the MCAP writer
    keys : topics for the monitor's own messages (estimate, alarm)
    clock : log time of the monitor's messages [ns] (``log_time="receive"``)
    log_time : ``"receive"`` (default): the receive time (and the clock for the monitor's
        messages). ``"data"`` (simulated sessions; the demo): every message's log time follows its data time, raised by
        1 ns where needed so that it never decreases in the order written (the order the monitor
        received and processed them, which replay and recovery restore): a sped-up simulated
        session spans its flight time in Foxglove, not the seconds it took. ``publish_time`` is
        always the data time. See docs/wire.md.
    loci : the predicted loci, written once to the Foxglove loci topic (or None)
        Under "data" the receive time goes to ``publish_time`` instead (metadata record
        ``flutterwatch.log_time``), which replay reads as the arrival time: the replayed pipeline
        sees the live run's clock, so replay still equals live.
    foxglove : also write the Foxglove topics (:mod:`flutterwatch.service.sinks.foxglove_topics`)
    """

    MAX_AHEAD_NS = 3600 * 10**9  # a data time this far beyond the last log time is not followed

    def __init__(
        self,
        sink: SessionWriter,
        keys: wire.Keys,
        clock: Callable[[], int],
        *,
        log_time: str = "receive",
        loci: Any = None,
        foxglove: bool = True,
    ) -> None:
        if log_time not in ("data", "receive"):
            raise RecordingError(f"log_time = {log_time!r} must be 'data' or 'receive'")
        self.sink, self.keys, self._clock = sink, keys, clock
        self.log_time = log_time
        self._last = -1
        self._health: dict[str, Any] | None = None
        self._loci = loci
        self.fox = None
        if log_time == "data":  # readers (McapSource) take the receive times from publish_time
            sink.add_metadata(LOG_TIME_METADATA, {"log_time": "data", "publish_time": "receive"})
        if foxglove:
            from flutterwatch.service.sinks.foxglove_topics import FoxgloveTopics

            self.fox = FoxgloveTopics(
                sink.write_other, f"{keys.prefix}/{keys.aircraft}/foxglove", self._follow
            )

    def _follow(self, data_ns: int) -> int:
        """The next log time for a message of data time ``data_ns`` (the "data" convention)."""
        t = self._last + 1
        if data_ns > t and (self._last < 0 or data_ns - self._last <= self.MAX_AHEAD_NS):
            t = int(data_ns)
        self._last = t
        return t

    def _lt(self, data_ns: int, other_ns: int) -> int:
        return self._follow(max(data_ns, 0)) if self.log_time == "data" else max(other_ns, 0)

    def _pt(self, data_ns: int, other_ns: int) -> int:
        """publish_time: the data time, or (the "data" convention) the receive/clock time."""
        return max(other_ns, 0) if self.log_time == "data" else data_ns

    def handle(self, event: Event) -> None:
        fox = self.fox
        if isinstance(event, Received):
            v = event.value
            t = max(publish_time_of(v), 0)
            rcv = None if self.log_time == "data" else event.log_time_ns
            if fox is not None and self._loci is not None:
                loci, self._loci = self._loci, None
                fox.loci(loci, t, rcv)
            self.sink.write_encoded(
                event.key,
                wire.schema_name(v),
                event.payload,
                self._lt(t, event.log_time_ns),
                self._pt(t, event.log_time_ns),
            )
            if fox is not None and isinstance(v, wire.AccelBlock):
                fox.accel(v, rcv)
        elif isinstance(event, EstimateEvent):
            t, c = max(event.estimate.time_ns, 0), self._clock()
            self.sink.write(self.keys.estimate, event.estimate, self._lt(t, c), self._pt(t, c))
        elif isinstance(event, AlarmEvent) and event.action == "raised":
            a = event.alarm
            t, c = max(a.time_ns, 0), self._clock()
            self.sink.write(self.keys.alarm, a, self._lt(t, c), self._pt(t, c))
            if fox is not None:
                fox.log(
                    t,
                    ALARM_LOG_LEVEL.get(a.level, "INFO"),
                    f"{a.level.upper()} {a.kind} [{event.window}] {a.message}",
                    "alarm" if a.mode is None else f"alarm/mode{a.mode}",
                    None if self.log_time == "data" else c,
                )
        elif isinstance(event, DecisionEvent):
            t, c = max(event.time_ns, 0), self._clock()
            self.sink.write(self.keys.decision, event.message, self._lt(t, c), self._pt(t, c))
            if fox is not None:
                rcv = None if self.log_time == "data" else c
                for note in event.new_notes:
                    fox.log(t, "INFO", f"note: {note}", "note", rcv)
                fox.log(
                    t,
                    DECISION_LOG_LEVEL.get(event.decision.decision, "INFO"),
                    decision_line(event),
                    "decision",
                    rcv,
                )
        elif isinstance(event, ModelUpdateEvent):
            t, c = max(event.time_ns, 0), self._clock()
            self.sink.write(self.keys.model_update, event.message, self._lt(t, c), self._pt(t, c))
        elif isinstance(event, StatusEvent) and event.final:
            self._health = dict(event.status.get("ingest", {}))

    def close(self) -> None:
        if self._health is not None:
            self.sink.add_metadata(
                "flutterwatch.ingest", {"json": json.dumps(self._health, allow_nan=False)}
            )
        self.sink.close()


def decision_line(event: DecisionEvent) -> str:
    """One line for a person: the verdict on the next point and each watched mode's evidence."""
    d = event.decision
    nxt = "the next point" if d.next_eas_m_s is None else display.speed(d.next_eas_m_s)
    parts = []
    for m in d.modes:
        ev = m.evidence
        z, lo = ev.get("damping_at_check"), ev.get("damping_at_check_lower")
        trend = (
            f", trend ζ {100 * z:.2f} % (2σ low {100 * lo:.2f} %) at "
            f"{display.speed(d.check_eas_m_s, eas=False)}"
            if isinstance(z, float) and isinstance(lo, float)
            else ""
        )
        why = "" if m.decision == "go" else f": {m.reasons[0]}"
        parts.append(f"mode {m.mode} {m.decision.upper()}{trend}{why}")
    return (
        f"after {event.test_point_id} ({display.speed(event.airspeed_eas_m_s)}): "
        f"{d.decision.upper()} for {nxt} (check {display.speed(d.check_eas_m_s, eas=False)})"
        + (" - " + "; ".join(parts) if parts else " - no watched mode identified")
    )


def model_update_line(up: Any) -> str:
    """One line: the updated flutter speed +- sigma per mode and the corrections."""
    fl = "; ".join(
        f"mode {f.mode} {f.flutter_speed_eas_m_s:.1f} ± {f.flutter_speed_std_eas_m_s:.1f} m/s EAS"
        + (
            ""
            if f.pretest_flutter_speed_eas_m_s is None
            else f" (pre-test {f.pretest_flutter_speed_eas_m_s:.1f})"
        )
        for f in up.flutter
    )
    p, s = up.parameters, up.std
    held = [k for k, ok in up.identifiable.items() if not ok]
    return (
        f"model update after {up.test_point_id} ({up.test_points} test points): flutter "
        f"{fl or 'none on the search grid'}; stiffness x{p['stiffness_scale']:.4f} ± "
        f"{s['stiffness_scale']:.4f}, added damping {100 * p['added_damping_ratio']:.3f} ± "
        f"{100 * s['added_damping_ratio']:.3f} %"
        + (f" (held at prior: {', '.join(held)})" if held else "")
    )


def _suspicious(src: dict[str, Any], ing: dict[str, Any]) -> str:
    """The health line's tail when values were held back or not believed (else "")."""
    guard = src.get("guard", {})
    held = sum(g.get("held", 0) for g in guard.values())
    refused = sum(g.get("unconfirmed", 0) for g in guard.values())
    suspect = sum(g.get("suspect", 0) for g in guard.values())
    eos = ing.get("end_of_stream", {})
    silences = sum(ing.get("order", {}).get("silences", {}).values())
    parts = [
        f"{n} {what}"
        for n, what in (
            (held, "held unconfirmed"),
            (refused, "not believed"),
            (suspect, "suspect runs"),
            (eos.get("inconsistent", 0), "contradicted ends"),
            (silences, "stream timeouts"),
        )
        if n
    ]
    return ("; " + ", ".join(parts)) if parts else ""


def _flat_counters(ingest: dict[str, Any]) -> dict[str, float]:
    """The numeric leaves of the health dict, dotted names (for rerun's status plots)."""
    out: dict[str, float] = {}

    def walk(prefix: str, v: Any) -> None:
        if isinstance(v, dict):
            for k, x in v.items():
                walk(f"{prefix}.{k}" if prefix else str(k), x)
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v):
            out[prefix] = float(v)

    walk("", ingest)
    return out


class RerunLogSink:
    """Drive a ``RerunWriter`` (``log_*`` contract) from pipeline events.

    Parameters
    ----------
    rerun : a :class:`flutterwatch.service.overlay.writer.RerunWriter` (or anything with its methods)
    loci : logged once as the predicted lines, or None
    damping_threshold : the threshold alarm's minimum damping ratio, drawn as a line
    band_hz : the identification band [Hz]: only predicted modes inside it are drawn (all if None;
        the others are named in a note)
    plan_eas_m_s : the planned test points [m/s EAS], marked on the damping plot
    trend_z : sigmas of the drawn trend band (the trend alarm's ``z``)
    """

    def __init__(
        self,
        rerun: Any,
        loci: LociFile | None = None,
        damping_threshold: float | None = None,
        band_hz: tuple[float, float] | None = None,
        plan_eas_m_s: tuple[float, ...] = (),
        trend_z: float = 2.0,
    ) -> None:
        self.rerun = rerun
        self.trend_z = float(trend_z)
        if loci is not None:
            modes = None
            left_out: list[tuple[int, float, float]] = []
            if band_hz is not None:  # only the predicted modes the identification can see
                lo, hi = band_hz
                modes = []
                for m in loci.modes:  # type: ignore[attr-defined]
                    f = np.asarray(m.frequency_rad_s, float) / (2 * np.pi)
                    if np.any((f >= lo) & (f <= hi)):
                        modes.append(m.mode)
                    elif np.isfinite(f).any():
                        left_out.append((m.mode, float(np.nanmin(f)), float(np.nanmax(f))))
                modes = modes or None
            if modes:
                rerun.log_predictions(loci, modes=modes)
            else:
                rerun.log_predictions(loci)
            if left_out and modes and hasattr(rerun, "log_out_of_band"):
                rerun.log_out_of_band(left_out, band_hz)
        if plan_eas_m_s and hasattr(rerun, "log_plan"):
            rerun.log_plan(plan_eas_m_s)
        if loci is not None:
            if damping_threshold is not None and hasattr(rerun, "log_damping_threshold"):
                rerun.log_damping_threshold(damping_threshold)

    def handle(self, event: Event) -> None:
        r = self.rerun
        if isinstance(event, Received):
            if event.stream == "accel":
                r.log_accel(event.value)
            elif event.stream == "flight":
                r.log_flight(event.value)
        elif isinstance(event, EstimateEvent):
            r.log_estimate(event.estimate)
            if event.spectrum is not None and len(event.spectrum.frequency_hz) >= 2:
                s = event.spectrum
                r.log_spectrum(s.time_ns, s.frequency_hz, s.psd, s.channels)
            ident = event.result.identification
            if ident is not None:
                orders, freqs, stable = [], [], []
                for row in ident.diagram.rows:
                    orders.append(np.full(len(row.frequency_hz), row.order))
                    freqs.append(row.frequency_hz)
                    stable.append(row.stable_frequency & row.stable_damping & row.stable_shape)
                if orders and sum(len(o) for o in orders):
                    r.log_stabilisation(
                        event.estimate.time_ns,
                        np.concatenate(orders),
                        np.concatenate(freqs),
                        np.concatenate(stable),
                    )
        elif isinstance(event, AlarmEvent):
            if event.action == "raised":
                r.log_alarm(event.alarm)
            elif hasattr(r, "clear_alarm"):
                r.clear_alarm(event.alarm.time_ns, event.alarm.mode, event.alarm.airspeed_eas_m_s)
        elif isinstance(event, DecisionEvent) and hasattr(r, "log_decision"):
            r.log_decision(
                event.time_ns, event.airspeed_eas_m_s, decision_line(event), event.decision.decision
            )
            for note in event.new_notes:
                r.log_decision(event.time_ns, event.airspeed_eas_m_s, note, "note")
            if hasattr(r, "log_trend"):
                d = event.decision
                for m in d.modes:
                    curve = trend_curve(m.mode, m.evidence, d.check_eas_m_s, self.trend_z)
                    if curve is not None:
                        r.log_trend(curve, event.test_point_id, d.next_eas_m_s, d.check_eas_m_s)
        elif isinstance(event, ModelUpdateEvent) and hasattr(r, "log_model_update"):
            if event.update is not None and not event.update.error:
                r.log_model_update(event.update)
        elif isinstance(event, StatusEvent):
            t = event.status.get("data_time_ns") or event.time_ns
            r.log_status(int(t), _flat_counters(dict(event.status.get("ingest", {}))))

    def close(self) -> None:
        self.rerun.close()
        problem = getattr(self.rerun, "viewer_error", "")
        if problem:  # the viewer missed data; the session itself is unharmed
            raise RecordingError(problem)


def _sizing_flags(quality: tuple[str, ...]) -> str:
    """`` [short_lags, cut_band]``: the identification's sizing flags of a mode, or ""."""
    from flutterwatch.identify.result import SIZING_FLAGS

    flags = [q for q in quality if q in SIZING_FLAGS]
    return f" [{', '.join(flags)}]" if flags else ""


class ConsoleSink:
    """Progress for the test engineer: test points, estimates, alarms, health."""

    def __init__(self, stream: TextIO | None = None, *, sliding: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self.sliding = sliding
        self._t0: int | None = None
        self._disabled: set[str] = set()

    def _t(self, t_ns: int) -> str:
        if self._t0 is None:
            self._t0 = t_ns
        return f"{(t_ns - self._t0) * 1e-9:9.1f} s"

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def handle(self, event: Event) -> None:
        if isinstance(event, TestPointEvent):
            seg = event.segment
            t = seg.start_ns if event.kind == "start" else seg.end_ns  # type: ignore[union-attr]
            self._print(
                f"{self._t(t)}  test point {event.test_point_id} {event.kind}s at "
                f"{display.speed(seg.airspeed_eas_m_s)}"
            )
        elif isinstance(event, EstimateEvent):
            e = event.estimate
            if e.window == "sliding" and not self.sliding:
                return
            modes = (
                "; ".join(
                    f"{m.estimate.frequency_hz:.2f} Hz ζ "
                    f"{display.pct_pm(m.estimate.damping_ratio, m.estimate.damping_ratio_std)}"
                    + (
                        f" (mode {m.estimate.predicted_mode}, pred. ζ {display.pct(m.predicted_damping_ratio)})"
                        if m.estimate.predicted_mode is not None
                        and m.predicted_damping_ratio is not None
                        else ""
                    )
                    + _sizing_flags(m.estimate.quality)
                    for m in event.modes
                )
                or "no modes identified"
            )
            what = f"test point {e.test_point_id}" if e.window == "test_point" else "window"
            self._print(
                f"{self._t(e.time_ns)}  estimate {what} "
                f"{display.speed(e.airspeed_eas_m_s, eas=False)}: "
                f"{modes}"
            )
        elif isinstance(event, AlarmEvent):
            a = event.alarm
            verb = "ALARM" if event.action == "raised" else "cleared"
            self._print(
                f"{self._t(a.time_ns)}  {verb} {a.level.upper()} {a.kind} "
                f"[{event.window}] {a.message}"
            )
        elif isinstance(event, DecisionEvent):
            for note in event.new_notes:
                self._print(f"{self._t(event.time_ns)}  note: {note}")
            self._print(f"{self._t(event.time_ns)}  {decision_line(event)}")
        elif isinstance(event, ModelUpdateEvent):
            for note in event.new_notes:
                self._print(f"{self._t(event.time_ns)}  note: {note}")
            if event.update is not None and not event.update.error:
                self._print(f"{self._t(event.time_ns)}  {model_update_line(event.update)}")
        elif isinstance(event, StatusEvent):
            ing = event.status.get("ingest", {})
            src = ing.get("source", {})
            seq = src.get("sequence", {}).get("accel", {})
            self._print(
                f"{'':>11}  health: blocks {ing.get('accel_blocks', 0)}, gaps {seq.get('gaps', 0)}"
                f" ({seq.get('missing', 0)} missing), dup {seq.get('duplicates', 0)}, late "
                f"{seq.get('late', 0)}, restarts {seq.get('restarts', 0)}, malformed "
                f"{src.get('malformed_total', 0)}, queue drops "
                f"{sum(src.get('queue_drops', {}).values())}, dropouts "
                f"{sum(ing.get('dropouts', {}).values())}, channel changes "
                f"{ing.get('channel_set_changes', 0)}, sink errors {ing.get('sink_errors', 0)}"
                + _suspicious(src, ing)
            )
            for name, h in ing.get("sinks", {}).items():  # once per sink, when it is disabled
                if h.get("disabled") and name not in self._disabled:
                    self._disabled.add(name)
                    self._print(
                        f"{'':>11}  sink {name} disabled after {h.get('errors')} "
                        f"errors ({h.get('last_error')}); monitoring goes on"
                    )

    def close(self) -> None:
        pass
