"""The monitoring pipeline: received values in, estimates, alarms and health out to sinks.

One chain of small steps, run on the caller's thread (a sliding window's identification may run
in a worker process: :mod:`flutterwatch.service.steps.window_jobs`; its result is applied here, in
order)::

    Received ──► validate (steps/decode) ──► buffer + segment (steps/segment) ──► identify
    (steps/identify_step) ──► match (steps/match) ──► alarms (steps/alarms) ──► sinks

Sources (:mod:`flutterwatch.service.sources`: zenoh live, MCAP replay) deliver :class:`Received` values; the
pipeline turns them into :data:`Event` values handed to every :class:`Sink` (MCAP log, rerun,
zenoh publishers, report, console). The live monitor and the replay differ only in their source
and their clock.

**Deterministic.** Accelerometer blocks and flight states are first put in one canonical order
by their data times (:mod:`flutterwatch.service.steps.order`: a block is held until the flight state covers
its span), and every later decision uses data times only: which samples a test point or a window
holds, when it is identified, and the ``time_ns`` of estimates and alarms (the end of their
data). The injected clock only stamps the log time of what the pipeline produces. The same
received values therefore give the same estimates and alarms, whatever the interleaving of the
accelerometer and flight-state streams on the wire or in the file; only a stream silent for more
than ``monitor.order_timeout_s`` of receive time is no longer waited for (counted in the health
report under ``order``; replay reproduces it from the recorded receive times). A source's
end-of-stream notice ends its streams by sequence number
(:mod:`flutterwatch.service.steps.end_of_stream`), not where it happens to arrive.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

from flutterwatch.service import wire
from flutterwatch.service.clock import Clock, WallClock
from flutterwatch.service.config import PipelineConfig
from flutterwatch.service.events import (
    AlarmEvent,
    DecisionEvent,
    EstimateEvent,
    Event,
    ModelUpdateEvent,
    Sink,
    StatusEvent,
    TestPointEvent,
)
from flutterwatch.service.health import SinkHealth
from flutterwatch.service.messages import (
    MAX_QUALITY,
    alarm_to_dict,
    estimate_to_dict,
    json_safe,
    mode_msg,
    source_counters,
)
from flutterwatch.service.steps.alarms import (
    LEVEL_RANK,
    Alarm,
    AlarmMonitor,
    Condition,
    MonitorUpdate,
    predicted_flutter_eas,
)
from flutterwatch.service.steps.alarms.decision import (
    decide_next_point,
    decision_to_dict,
)
from flutterwatch.service.steps.alarms.types import mode_points
from flutterwatch.service.steps.decode import IngestValidator
from flutterwatch.service.steps.end_of_stream import StreamEnd, is_end_of_stream, stream_ends
from flutterwatch.service.steps.excitation_step import Excitation, cross_check, preferred
from flutterwatch.service.steps.identify_step import (
    IdentResult,
    SampleBuffer,
    Spectrum,
    TestPointAccumulator,
    window_job,
)
from flutterwatch.service.steps.match import MatchedMode, Matcher
from flutterwatch.service.steps.model_update import (
    SKIPPED_NOTE,
    ModelUpdate,
    ModelUpdater,
    model_update_to_dict,
)
from flutterwatch.service.steps.order import DataTimeOrder
from flutterwatch.service.steps.segment import (
    Segmenter,
    TestPointEnd,
    TestPointStart,
    Window,
    WindowSchedule,
    dynamic_pressure_pa,
)
from flutterwatch.service.steps.window_jobs import WindowJobs
from flutterwatch.service.stream import Received, SourceStats

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile

ORDERED: tuple[wire.Stream, ...] = ("accel", "flight")  # the streams put in data-time order
#: sliding windows submitted and not yet applied, at most: beyond it the pipeline waits for the
#: oldest (memory stays bounded, and ingest is held back as inline, when the workers cannot keep
#: up); replay's lag of one window length keeps ~5 in flight with the default schedule
MAX_WINDOWS_IN_FLIGHT = 16


# --------------------------------------------------------------------------- the pipeline
class Pipeline:
    """The chain of steps (see the module docstring).

    Parameters
    ----------
    config : segmentation, alarms, identification, matching, plan, options
    loci : a :class:`flutterwatch.predictor.locifile.LociFile` to match against (None: no matching, no
        deviation alarm)
    sinks : where events go
    clock : stamps the log times of what the pipeline produces; a :class:`VirtualClock` in
        replay (advanced by :func:`run_pipeline`)
    run_id : the monitor's run id for its messages (default: a new one)
    source_stats : the source's counters, merged into the health report
    want_spectrum : compute the spectrum of every sliding window (for display sinks)
    flag_late_join : flag ``partial_start`` the first test point of a run whose first flight
        state received is not its first (a late join); off for a replay of a chosen range
    model : the pre-test :class:`flutterwatch.predictor.model.Model` the loci were predicted from: updated
        after every test point (:mod:`flutterwatch.service.steps.model_update`); None: skipped, with a note
    window_workers : identify sliding windows in up to this many worker processes (None: the
        CPU count; 0: inline) (:mod:`flutterwatch.service.steps.window_jobs`; the estimates and
        alarms are the same)
    window_lag_s : with workers, apply a window's result once the data reach its end plus this
        [s] (replay: reproducible event times); None: as soon as it is ready (live)
    """

    def __init__(
        self,
        config: PipelineConfig | None = None,
        loci: LociFile | None = None,
        *,
        sinks: Iterable[Sink] = (),
        clock: Clock | None = None,
        run_id: str | None = None,
        source_stats: Callable[[], SourceStats] | None = None,
        want_spectrum: bool = False,
        flag_late_join: bool = True,
        model: object | None = None,
        window_workers: int | None = 0,
        window_lag_s: float | None = None,
    ) -> None:
        self.config = config if config is not None else PipelineConfig()
        self.loci = loci
        self.sinks = list(sinks)
        self.clock = clock if clock is not None else WallClock()
        self.run_id = run_id if run_id is not None else wire.new_run_id()
        self.source_stats = source_stats
        self.want_spectrum = want_spectrum
        self.flag_late_join = flag_late_join
        seg = self.config.steps.segment
        opts = self.config.monitor
        self.validator = IngestValidator()
        self.segmenter = Segmenter(seg)
        self.schedule = WindowSchedule.from_config(seg)
        keep = opts.buffer_s or (
            max(seg.window_length_s, seg.min_dwell_s) + opts.flight_lag_s + 10.0
        )
        self.buffer = SampleBuffer(keep)
        self.excitation = Excitation(keep, loci)  # exciter inputs, issue 19
        self._keep_ns = round(keep * 1e9)
        self._gap_ns = round(seg.max_gap_s * 1e9)
        self._hold_ns = round((seg.exit_time_s + 0.5) * 1e9)
        self._stale_ns = self._gap_ns + round(opts.flight_lag_s * 1e9)
        self.order: DataTimeOrder[Received] = DataTimeOrder(
            ORDERED, round(opts.order_timeout_s * 1e9)
        )
        self._arrived: dict[str, tuple[str, int]] = {}  # stream -> (run, seq) of its latest value
        self._joined: dict[str, int] = {}  # stream -> sequence number of its first value
        self._first_flight: dict[str, tuple[int, int]] = {}  # run -> (seq, time) of its first
        self._eos: dict[str, StreamEnd] = {}  # streams an end-of-stream notice names, not ended
        self._eos_named: set[str] = set()
        self._unsequenced: set[str] = set()  # streams an unsequenced notice ended where it arrived
        self.eos_counts = {
            "notices": 0,
            "unsequenced": 0,
            "inconsistent": 0,
            "contradicted": 0,
            "overtaken": 0,
        }
        self.matcher = Matcher(loci, self.config.match)
        alarm_loci = self.matcher.alarm_loci() or None
        band = self.config.identify.band
        self.tp_alarms = AlarmMonitor(
            self.config.steps.alarms, alarm_loci, band_hz=tuple(band) if band is not None else None
        )
        # the modes a go / no-go decides on: those predicted to flutter (without loci, or none
        # predicted: every mode identified so far)
        self._watched: set[int] | None = None
        if alarm_loci:
            self._watched = {
                m for m, lo in alarm_loci.items() if predicted_flutter_eas(lo) is not None
            } or None
        self._seen_modes: set[int] = set()
        self.notes: list[str] = []  # each said once (the first time), by what it is about
        self._note_keys: set[str] = set()
        self._decision: dict[str, Any] | None = None
        self.window_alarms = AlarmMonitor(self.config.steps.alarms, alarm_loci)
        self._open: list[tuple[TestPointStart, TestPointAccumulator]] = []
        self._ending: list[tuple[TestPointEnd, TestPointAccumulator]] = []
        self._windows: deque[Window] = deque()
        self.window_jobs: WindowJobs[tuple[IdentResult, Spectrum | None]] = WindowJobs(
            window_workers,
            None if window_lag_s is None else round(window_lag_s * 1e9),
            loci,
            preload=(window_job.__module__,),
        )
        if self.window_jobs.background and opts.sliding:
            self.window_jobs.start()  # imports while the source opens; inline until it is ready
        self._flight: deque[tuple[int, float, str]] = deque()
        self._accel_end: int | None = None
        self._flight_t: int | None = None
        self._seq = {"estimate": 0, "alarm": 0, "status": 0, "decision": 0}
        self.updater = (
            ModelUpdater(model, loci, want_loci=want_spectrum)
            if model is not None and loci is not None
            else None
        )
        self._model_update: dict[str, Any] | None = None
        self._reported: dict[tuple[str, object], wire.AlarmMsg] = {}
        self._latest: dict[str, wire.EstimateMsg] = {}
        self._current_tp: dict[str, Any] | None = None
        self._next_status: int | None = None
        self.counts = {
            "test_points": 0,
            "estimates": 0,
            "alarms_raised": 0,
            "alarms_cleared": 0,
            "identification_failures": 0,
            "sink_errors": 0,
        }
        self.last_error = ""
        self._sink_health: dict[int, SinkHealth] = {}  # id(sink) -> its failures, once it failed
        self._status_cache: dict[str, Any] = {}
        self._refresh_status()

    # ------------------------------------------------------------------ entry points
    def process(self, r: Received) -> None:
        """One received value through the chain (accelerometer blocks and flight states by way
        of the canonical order, so perhaps later)."""
        self._emit(r)
        if r.stream in ORDERED:
            v: Any = r.value
            t = v.end_ns if r.stream == "accel" else v.time_ns
            due = self.order.push(
                r.stream, t, r.log_time_ns, r, restart=r.check.verdict == "restart"
            )
            self._arrived[r.stream] = (v.run_id, v.seq)
            self._joined.setdefault(r.stream, v.seq)
            if self.order.ended(r.stream) and r.stream not in self._eos:
                self.order.reopen(r.stream)  # a stream that ended has started again
                if r.stream in self._unsequenced:  # a notice naming no value overtook this one
                    self.eos_counts["overtaken"] += 1
                else:
                    self.eos_counts["contradicted"] += 1  # ... or the notice was false
            self._consume(due)
            self._check_ends()
        elif r.stream == "status" and is_end_of_stream(r.value):
            self._on_end_of_stream(r.value)  # type: ignore[arg-type]

    @property
    def end_of_stream(self) -> bool:
        """Whether a source's end-of-stream notice was received and every stream it names has
        delivered its last value (all of them processed)."""
        return (
            bool(self._eos_named)
            and not self._eos
            and all(self.order.ended(s) for s in self._eos_named)
        )

    @property
    def end_of_stream_when_quiet(self) -> bool:
        """Whether a notice naming no sequence numbers (an older source's) ended streams that
        values then came on: it overtook them, so those streams end once they go quiet (the
        monitor's loop decides how long quiet is)."""
        return not self._eos and any(not self.order.ended(s) for s in self._unsequenced)

    @property
    def end_of_stream_pending(self) -> dict[str, dict[str, Any]]:
        """Streams an end-of-stream notice names whose last value has not arrived yet: the
        expected and the latest arrived sequence numbers."""
        return {
            s: {
                "run_id": e.run_id,
                "last_seq": e.last_seq,
                "arrived_seq": self._arrived.get(s, ("", -1))[1],
            }
            for s, e in self._eos.items()
        }

    def _consume(self, due: list[Received]) -> None:
        for r in due:
            if r.stream == "accel":
                self._on_accel(r.value, r.check.verdict)  # type: ignore[arg-type]
            else:
                self._on_flight(r.value, r.check.verdict)  # type: ignore[arg-type]
            self._drain()
            self._maybe_status()

    def _on_end_of_stream(self, msg: wire.StatusMsg) -> None:
        self.eos_counts["notices"] += 1
        ends = stream_ends(msg)
        if ends is None:  # names no sequence numbers: ends every stream here
            self.eos_counts["unsequenced"] += 1
            ends = {s: StreamEnd(*self._arrived.get(s, ("", -1))) for s in ORDERED}
            self._unsequenced.update(ends)
        for s, end in ends.items():
            if s not in ORDERED:
                continue
            got = self._arrived.get(s)
            if got is not None and got[0] == end.run_id and got[1] > end.last_seq:
                self.eos_counts["inconsistent"] += 1  # the stream went on past its "last" value
                continue
            self._eos[s] = end
            self._eos_named.add(s)
        self._check_ends()

    def _check_ends(self) -> None:
        for s, end in list(self._eos.items()):
            got = self._arrived.get(s)
            if end.last_seq < 0 or (
                got is not None and got[0] == end.run_id and got[1] >= end.last_seq
            ):
                del self._eos[s]
                self._consume(self.order.end(s))

    def poll(self) -> None:
        """Apply the sliding windows the workers identified since the last value (the live
        loop calls this while no value comes)."""
        if self.window_jobs.pending:
            self._take_windows()

    def finish(self) -> None:
        """End of the data: everything held, close the open test point, identify everything
        pending."""
        self._consume(self.order.flush())
        for ev in self.segmenter.finish():
            self._on_segment(ev)
        self._drain(force=True)
        snap = self._refresh_status()
        self._emit(StatusEvent(self.clock.now_ns(), snap, final=True))

    def close(self) -> None:
        """Close every sink, a disabled one too (it may still finish its file); a failure is
        counted and reported (``health()["sinks"]``) like any sink failure, never raised."""
        self.window_jobs.close()
        for s in self.sinks:
            try:
                s.close()
            except Exception as exc:  # noqa: BLE001 - counted like any sink failure
                self._sink_failed(s, exc)

    def status(self) -> dict[str, Any]:
        """The latest status snapshot with the source's live counters (thread-safe)."""
        snap = self._status_cache  # replaced whole by the pipeline thread, never mutated
        if self.source_stats is None:
            return snap
        return {
            **snap,
            "ingest": {**snap["ingest"], "source": source_counters(self.source_stats())},
        }

    def health(self) -> dict[str, Any]:
        """Ingest health counters (JSON data)."""
        c = self.segmenter.counts
        out: dict[str, Any] = self.validator.counters()
        out["flight_segmenter"] = {
            "accepted": c.accepted,
            "out_of_order": c.out_of_order,
            "invalid": c.invalid,
            "gaps": c.gaps,
            "restarts": c.restarts,
        }
        oc = self.order.counts
        out["order"] = {"held": oc.held, "silences": oc.silences, "late": oc.late}
        out["end_of_stream"] = {**self.eos_counts, "pending": self.end_of_stream_pending}
        # values a late-joining monitor never saw: the first sequence number received, per stream
        out["missed_before_join"] = dict(self._joined)
        out["windows_skipped"] = self.schedule.skipped
        out["window_worker"] = self.window_jobs.health()
        out["identification_failures"] = self.counts["identification_failures"]
        out["sink_errors"] = self.counts["sink_errors"]
        out["sinks"] = {h.name: h.as_dict() for h in self._sink_health.values()}
        out["last_error"] = self.last_error
        if self.source_stats is not None:
            out["source"] = source_counters(self.source_stats())
        return out

    @property
    def active_alarms(self) -> tuple[wire.AlarmMsg, ...]:
        return tuple(self._reported.values())

    # ------------------------------------------------------------------ streams
    def _on_accel(self, b: wire.AccelBlock, verdict: str) -> None:
        chk = self.validator.accel(b, verdict)
        if chk.reset and chk.reset != "first":
            # the old run's data end here: the open test points get all of them up to the last
            # air data (they cannot extend past it), then what can be identified is
            self._catch_up(final=True)
            self._drain(force=True)
            for _, acc in self._open:
                if acc.start_ns < b.t0_ns:  # not one the new run's air data already began
                    acc.freeze("accel_restarted" if chk.reset == "restart" else "channels_changed")
            self.buffer.reset()
            self.excitation.reset()
        self.buffer.append(b)
        self.excitation.append(b)
        self._accel_end = b.end_ns if self._accel_end is None else max(self._accel_end, b.end_ns)
        # a silent flight-state stream ends the test point; "silent" allows for its lag
        for ev in self.segmenter.advance(b.end_ns - round(self.config.monitor.flight_lag_s * 1e9)):
            self._on_segment(ev)
        if self.config.monitor.sliding:
            self._windows.extend(self.schedule.update(b.end_ns, b.run_id, b.t0_ns))

    def _on_flight(self, s: wire.FlightState, verdict: str) -> None:
        self.validator.flight(s, verdict)
        self._first_flight.setdefault(s.run_id, (s.seq, s.time_ns))
        self._flight.append((s.time_ns, s.airspeed_eas_m_s, s.test_point_id))
        while self._flight and self._flight[0][0] < s.time_ns - self._keep_ns:
            self._flight.popleft()
        self._flight_t = s.time_ns if self._flight_t is None else max(self._flight_t, s.time_ns)
        for ev in self.segmenter.update(s):
            self._on_segment(ev)

    def _on_segment(self, ev: TestPointStart | TestPointEnd) -> None:
        label = _label(ev)
        if isinstance(ev, TestPointStart):
            acc = TestPointAccumulator(
                ev.start_ns, self.config.identify, self.loci, eas_m_s=ev.airspeed_eas_m_s
            )  # sub-bands follow loci
            self._open.append((ev, acc))
            self.excitation.start(
                acc, ev.start_ns, self.config.identify, self.loci, ev.airspeed_eas_m_s
            )
            self._current_tp = {
                "id": label,
                "start_ns": ev.start_ns,
                "airspeed_eas_m_s": ev.airspeed_eas_m_s,
            }
            self._emit(TestPointEvent("start", label, ev))
        else:
            for i, (st, acc) in enumerate(self._open):
                if st.index == ev.index and st.run_id == ev.run_id:
                    del self._open[i]
                    acc.close(ev.end_ns)
                    self._ending.append((ev, acc))
                    break
            self._current_tp = None
            self.counts["test_points"] += 1
            self._emit(TestPointEvent("end", label, ev))
        self._refresh_status()

    # ------------------------------------------------------------------ identification
    def _window_ready(self, w: Window) -> bool:
        if self._accel_end is None or self._accel_end < w.end_ns:
            return False
        if self._flight_t is not None and self._flight_t >= w.end_ns:
            return True
        return (
            self._accel_end - (self._flight_t if self._flight_t is not None else w.start_ns)
            > self._stale_ns
        )

    def _catch_up(self, final: bool = False) -> None:
        """Feed the test points the buffered samples that certainly belong to them.

        An open test point may still end at any time up to ``hold`` before the latest flight
        state (the segmenter ends a steady point at its last sample within tolerance, up to
        ``exit_time_s`` back), so it is fed up to there; a closed one up to its end. Which samples
        a test point gets therefore depends on the data times only.
        """
        fs = self.buffer.fs_hz
        end = self.buffer.end_ns
        if fs is None or end is None:
            return
        for _, acc in (*self._open, *self._ending):
            if acc.frozen:
                continue
            if acc.end_ns is not None:
                limit = acc.end_ns
            elif self._flight_t is not None:
                limit = self._flight_t - (0 if final else self._hold_ns)
            else:
                continue
            lo = acc.start_ns if acc.fed_until is None else acc.fed_until + 1
            if limit < lo:
                continue
            t, x, gap = self.buffer.slice(lo, limit, inclusive=True)
            if len(t):
                acc.feed(t, x, fs, self.buffer.channels, gap=gap)
                self.excitation.feed(acc, t, x, fs, self.buffer.channels)

    def _drain(self, force: bool = False) -> None:
        self._catch_up()
        todo: list[tuple[int, int, object]] = []
        for tp in self._ending:
            if force or tp[1].ready(self._accel_end):
                todo.append((tp[0].end_ns, 0, tp))
        for w in self._windows:
            if force or self._window_ready(w):
                todo.append((w.end_ns, 1, w))
        # windows are submitted before the due ones are taken: the worker gets the next one
        # before the pipeline waits for the last
        todo.sort(key=lambda x: (x[0], x[1]))  # data-time order, test point first on a tie
        for _, kind, item in todo:
            if kind == 0:
                self._ending.remove(item)  # type: ignore[arg-type]
                ev, acc = item  # type: ignore[misc]
                # its identifications first (the worker goes on with the windows meanwhile),
                # then the windows before it, then its estimate, alarms and decision
                res, extra = acc.result(), self.excitation.finish(acc)
                self._take_windows(all_=True)
                self._finish_test_point(ev, res, extra)
            else:
                self._windows.remove(item)  # type: ignore[arg-type]
                self._start_window(item)  # type: ignore[arg-type]
        self._take_windows(force)

    def _finish_test_point(
        self,
        ev: TestPointEnd,
        res: IdentResult,
        excitation: tuple[tuple[IdentResult, ...], tuple[str, ...]],
    ) -> None:
        """A test point's identification (``res``) and its input-output and free-decay ones
        (``excitation``, issue 19) matched, emitted, assessed and decided on."""
        label = _label(ev)
        eas = ev.airspeed_eas_m_s
        modes, flags = self.matcher.match(res.modes, eas, res.channels, ev.density_kg_m3)
        extra, in_flags = excitation
        for r in extra:
            more, f2 = self.matcher.match(r.modes, eas, r.channels, ev.density_kg_m3)
            modes, flags = (
                (*modes, *more),
                (
                    *flags,
                    *(f for f in f2 if f not in flags),
                    *(f for f in r.quality if f not in res.quality),
                ),
            )
        modes = cross_check(modes)
        quality = (
            *res.quality,
            *flags,
            *in_flags,
            *ev.quality,
            *self._partial(ev),
            f"end:{ev.reason}",
        )
        msg = self._estimate_msg(
            ev.end_ns,
            label,
            eas,
            "test_point",
            ev.start_ns,
            max(ev.end_ns, ev.start_ns + 1),
            modes,
            quality,
        )
        self._note_failure(res)
        self._emit(EstimateEvent(msg, modes, res, None, ev))
        up: MonitorUpdate | None = None
        if modes:
            up = self.tp_alarms.add_test_point(
                ev, [m.estimate for m in preferred(modes)], next_eas_m_s=self._next_planned(eas)
            )
            self._alarm_updates(up, "test_point", label, "caution")
        self._decide(ev, label, modes, up)
        self._update_model(ev, label, modes)
        self._refresh_status()

    def _partial(self, ev: TestPointEnd) -> tuple[str, ...]:
        """``partial_start`` for a test point that begins at the first flight state received of
        a run that had sent others before (the monitor joined late: it may have begun earlier)."""
        first = self._first_flight.get(ev.run_id)  # type: ignore[arg-type]
        if self.flag_late_join and first is not None and first[0] > 0 and ev.start_ns <= first[1]:
            return ("partial_start",)
        return ()

    def _decide(
        self, ev: TestPointEnd, label: str, modes: tuple[MatchedMode, ...], up: MonitorUpdate | None
    ) -> None:
        """The go / no-go for the next planned point (see flutterwatch.service.steps.alarms.decision)."""
        eas = ev.airspeed_eas_m_s
        self._seen_modes |= {
            m.estimate.predicted_mode for m in modes if m.estimate.predicted_mode is not None
        }
        points = self.tp_alarms.history[-1] if up is not None else ()
        watched = self._watched if self._watched is not None else self._seen_modes
        d = decide_next_point(
            points,
            up.assessments if up is not None else (),
            self.tp_alarms.latch.active,
            watched,
            self.config.steps.alarms,
            eas,
            self._next_planned(eas),
        )
        new = tuple(n for n, k in zip(d.notes, d.note_keys) if k not in self._note_keys)
        self._note_keys.update(d.note_keys)
        self.notes += new
        body = {
            "event": "decision",
            "test_point_id": label,
            "airspeed_eas_m_s": eas,
            "time_ns": ev.end_ns,
            **decision_to_dict(d),
        }
        self._decision = json_safe(body)
        msg = wire.StatusMsg(
            self.run_id,
            self._next_seq("decision"),
            ev.end_ns,
            json.dumps(self._decision, allow_nan=False),
        )
        self._emit(DecisionEvent(label, eas, ev.end_ns, d, msg, new))

    def _update_model(self, ev: TestPointEnd, label: str, modes: tuple[MatchedMode, ...]) -> None:
        """The model updated from every test point so far (flutterwatch.service.steps.model_update)."""
        if self.loci is None:
            return
        up: ModelUpdate | None = None
        notes: tuple[str, ...] = ()
        if self.updater is None:
            if "model_update:skipped" in self._note_keys:
                return
            self._note_keys.add("model_update:skipped")
            notes = (SKIPPED_NOTE,)
            body: dict[str, Any] = {
                "event": "model_update",
                "test_point_id": label,
                "airspeed_eas_m_s": ev.airspeed_eas_m_s,
                "time_ns": ev.end_ns,
                "skipped": SKIPPED_NOTE,
            }
        else:
            up = self.updater.add_test_point(
                label, ev.airspeed_eas_m_s, ev.end_ns, mode_points(ev, [m.estimate for m in modes])
            )
            if up is None:
                return
            body = model_update_to_dict(up)
            if up.error:
                notes = (up.error,)
        self.notes += notes
        self._model_update = json_safe(body)
        # the decision's sequence: the run's JSON status messages are one sequence (a session
        # file's reader takes every status-schema topic for the one status stream)
        msg = wire.StatusMsg(
            self.run_id,
            self._next_seq("decision"),
            ev.end_ns,
            json.dumps(self._model_update, allow_nan=False),
        )
        self._emit(ModelUpdateEvent(label, ev.airspeed_eas_m_s, ev.end_ns, up, msg, notes))

    def _start_window(self, w: Window) -> None:
        """Cut a due window's samples and identify them (inline or in a worker)."""
        fs = self.buffer.fs_hz
        if fs is None:
            return
        t, x, gap = self.buffer.slice(w.start_ns, w.end_ns)
        if len(t) == 0:
            return
        eas = self._mean_eas(w.start_ns, w.end_ns)
        label = self._window_label(w.start_ns, w.end_ns)
        over = self.window_jobs.pending - (MAX_WINDOWS_IN_FLIGHT - 1)
        if over > 0:  # windows come faster than the workers identify them: wait for the oldest
            self._take_windows(oldest=over)  # (a count of windows: replay stays reproducible)
        self.window_jobs.submit(
            (w, eas, label),
            w.end_ns,
            window_job,
            t,
            x,
            fs,
            self.buffer.channels,
            self.config.identify,
            gap,
            eas,
            self.want_spectrum,
            w.end_ns,
        )

    def _take_windows(self, all_: bool = False, oldest: int = 0) -> None:
        """Apply the results of the windows due (all of them with ``all_``, at least the
        ``oldest`` few), in order."""
        jobs = self.window_jobs.take(self._accel_end, all_, oldest)
        for (w, eas, label), (res, spectrum) in jobs:
            self._apply_window(w, eas, label, res, spectrum)

    def _apply_window(
        self,
        w: Window,
        eas: float | None,
        label: str,
        res: IdentResult,
        spectrum: Spectrum | None,
    ) -> None:
        flags: tuple[str, ...] = ()
        if eas is None:
            modes = tuple(MatchedMode(e) for e in res.modes)
            flags = ("no_air_data",)
        else:
            modes, flags = self.matcher.match(res.modes, eas, res.channels)
        msg = self._estimate_msg(
            w.end_ns,
            label,
            eas or 0.0,
            "sliding",
            w.start_ns,
            w.end_ns,
            modes,
            (*res.quality, *flags),
        )
        self._note_failure(res)
        self._emit(EstimateEvent(msg, modes, res, spectrum, None))
        level = self.config.monitor.window_alarm_level
        if level != "off" and eas is not None:
            usable = [
                m.estimate
                for m in modes
                if math.isfinite(m.estimate.damping_ratio_std) and m.estimate.damping_ratio_std > 0
            ]
            cond = Condition(eas, dynamic_pressure_pa(eas), w.end_ns)
            self._alarm_updates(
                self.window_alarms.add_window(cond, usable), "sliding", label, level
            )

    def _note_failure(self, res: IdentResult) -> None:
        if res.error:
            self.counts["identification_failures"] += 1
            self.last_error = res.error

    def _window_label(self, start_ns: int, end_ns: int) -> str:
        """The test-point id of a window whose air data all carry the same one, else ""."""
        labels = {tp for t, _, tp in self._flight if start_ns <= t < end_ns}
        return labels.pop() if len(labels) == 1 else ""

    def _mean_eas(self, start_ns: int, end_ns: int) -> float | None:
        vals = [v for t, v, _ in self._flight if start_ns <= t < end_ns]
        if vals:
            return sum(vals) / len(vals)
        before = [v for t, v, _ in self._flight if t < start_ns]
        if before and self._flight_t is not None and start_ns - self._flight_t <= self._gap_ns:
            return before[-1]  # sparse air data: the last value before the window
        return None

    def _next_planned(self, eas: float) -> float | None:
        tol = self.config.steps.segment.tolerance(eas)
        for v in self.config.plan.airspeeds_eas_m_s:
            if v > eas + tol:
                return v
        return None

    # ------------------------------------------------------------------ messages
    def _next_seq(self, what: str) -> int:
        n = self._seq[what]
        self._seq[what] = n + 1
        return n

    def _estimate_msg(
        self,
        time_ns: int,
        label: str,
        eas: float,
        window: wire.WindowKind,
        start: int,
        end: int,
        modes: tuple[MatchedMode, ...],
        quality: tuple[str, ...],
    ) -> wire.EstimateMsg:
        msg = wire.EstimateMsg(
            self.run_id,
            self._next_seq("estimate"),
            time_ns,
            label,
            max(eas, 0.0),
            window,
            start,
            end,
            tuple(mode_msg(m) for m in modes),
            _dedupe(quality),
        )
        self._latest[window] = msg
        self.counts["estimates"] += 1
        return msg

    def _alarm_updates(
        self, up: MonitorUpdate, window: wire.WindowKind, label: str, min_level: str
    ) -> None:
        for a in up.raised:
            if LEVEL_RANK[a.level] < LEVEL_RANK.get(min_level, 0):
                continue
            msg = self._alarm_msg(a, window, label)
            self._reported[(window, a.key)] = msg
            self.counts["alarms_raised"] += 1
            self._emit(AlarmEvent(msg, "raised", window))
        for a in up.cleared:
            gone = self._reported.pop((window, a.key), None)
            if gone is not None:
                self.counts["alarms_cleared"] += 1
                self._emit(AlarmEvent(gone, "cleared", window))

    def _alarm_msg(self, a: Alarm, window: wire.WindowKind, label: str) -> wire.AlarmMsg:
        evidence = dict(a.evidence)
        mode: int | None
        if isinstance(a.mode, tuple):
            evidence["pair"] = list(a.mode)
            mode = int(a.mode[0])
        else:
            mode = a.mode
        evidence.update(window=window, test_point_id=label)
        quality = (*a.quality, *(("sliding_window",) if window == "sliding" else ()))
        return wire.AlarmMsg(
            self.run_id,
            self._next_seq("alarm"),
            a.time_ns,
            a.level,
            a.kind,
            mode,
            max(a.airspeed_eas_m_s, 0.0),
            a.message,
            json.dumps(json_safe(evidence), allow_nan=False),
            _dedupe(quality),
        )

    # ------------------------------------------------------------------ status and sinks
    def _maybe_status(self) -> None:
        t = self._accel_end
        if t is None:
            return
        if self._next_status is None:
            self._next_status = t + round(self.config.monitor.status_interval_s * 1e9)
            return
        if t >= self._next_status:
            self._next_status = t + round(self.config.monitor.status_interval_s * 1e9)
            snap = self._refresh_status()
            self._emit(StatusEvent(self.clock.now_ns(), snap))

    def _refresh_status(self) -> dict[str, Any]:
        snap = {
            "run_id": self.run_id,
            "time_ns": self.clock.now_ns(),
            "data_time_ns": self._accel_end,
            "test_point": self._current_tp,
            "estimates": {k: estimate_to_dict(v) for k, v in self._latest.items()},
            "active_alarms": [alarm_to_dict(a) for a in self._reported.values()],
            "decision": self._decision,
            "model_update": self._model_update,
            "notes": list(self.notes),
            "counts": dict(self.counts),
            "ingest": self.health(),
        }
        self._status_cache = snap
        return snap

    def _emit(self, event: Event) -> None:
        # a sink's failure (a full disk, a viewer gone, a zenoh error, a bug: any Exception) is
        # counted and reported, never fatal: identification and alarms go on, and the other
        # sinks still get the event; a sink failing again and again is disabled (SinkHealth)
        for s in self.sinks:
            health = self._sink_health.get(id(s))
            if health is not None and health.disabled:
                continue
            try:
                s.handle(event)
            except Exception as exc:  # noqa: BLE001 - see above
                self._sink_failed(s, exc)
            else:
                if health is not None:
                    health.consecutive = 0

    def _sink_failed(self, s: Sink, exc: BaseException) -> None:
        name = type(s).__name__
        health = self._sink_health.setdefault(id(s), SinkHealth(name))
        health.failed(exc)
        self.counts["sink_errors"] += 1
        self.last_error = f"{name}: {health.last_error}"
        if health.disabled:
            self.last_error += " (disabled)"


def _label(ev: TestPointStart | TestPointEnd) -> str:
    tp = ev.test_point_id
    return str(tp) if tp not in (None, "") else f"auto{ev.index + 1}"


def _dedupe(flags: Iterable[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(f[: wire.MAX_NAME_LEN] for f in flags))[:MAX_QUALITY]


def run_pipeline(
    source: Iterable[Received], pipeline: Pipeline, *, stop: Callable[[], bool] | None = None
) -> None:
    """Feed every value of ``source`` through ``pipeline``, then :meth:`Pipeline.finish`.

    The clock observes each value's log time first (a virtual clock follows it: replay).
    Every value is processed (a session file holds what the live pipeline received, an
    end-of-stream notice and whatever came after it included, so a replay processes what the
    live run did); it stops early only when ``stop()`` returns True.
    """
    clock = pipeline.clock
    for r in source:
        clock.observe(r.log_time_ns)
        pipeline.process(r)
        if stop is not None and stop():
            break
    pipeline.finish()
