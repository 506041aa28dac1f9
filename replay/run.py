"""``flutterwatch replay``: a recorded session back through the live monitor's pipeline.

:func:`main` is everything the command does after parsing its arguments. The chain is the live
monitor's, with another source and clock::

    SessionReader ─► McapSource ─► DataRange ─► Pacer ─► run_pipeline(Pipeline(config, loci,
                                                                       clock=VirtualClock()))
                                                                          └─► sinks: console,
    report, rerun, --publish (zenoh), and a collector for the result

* the source is :class:`~flutterwatch.service.sources.mcap_source.McapSource` (the same decode, validation and
  sequence checks as the zenoh source) over the accel, flight and status streams; the
  monitor's own estimates and alarms in the file are *not* fed back;
* the clock is a :class:`~flutterwatch.service.clock.VirtualClock` that
  :func:`~flutterwatch.service.pipeline.run_pipeline` moves to each value's recorded log time; it
  only stamps log times (the pipeline decides on
  data times), so pacing changes nothing but the wall-clock duration;
* the configuration and the loci are the recorded ones unless ``--alarm-config`` / ``--loci``
  override them.

Deterministic: the same values through the same code (single-threaded BLAS in the identifier),
so replaying a session as fast as possible reproduces its logged estimates and alarms exactly,
bit for bit, apart from the run id (a replay is a new run: :func:`wire.new_run_id`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from flutterwatch.replay.session import RecordedSession, load_loci, open_recorded, test_point_range
from flutterwatch.replay.stream import DataRange, Pacer
from flutterwatch.service import wire
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import PipelineConfig, load_config
from flutterwatch.service.errors import ConfigError, RecordingError
from flutterwatch.service.events import AlarmEvent, EstimateEvent, Event, StatusEvent
from flutterwatch.service.pipeline import Pipeline, run_pipeline
from flutterwatch.service.recording.reader import ReadReport
from flutterwatch.service.sinks.adapters import ConsoleSink, RerunLogSink
from flutterwatch.service.sinks.report import ReportSink
from flutterwatch.service.sources.mcap_source import McapSource
from flutterwatch.service.steps.window_jobs import check_workers
from flutterwatch.service.stream import Received
from flutterwatch.service.transport import ZenohConfig

NS = 1_000_000_000


@dataclass(frozen=True, slots=True)
class PublishConfig:
    """``--publish``: where and how to republish the recorded streams (see replay/publish.py).

    keys : None: the recorded aircraft's keys
    wait_subscriber_s : how long to wait for a matching subscriber before the first value [s]
    """

    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(connect=("tcp/127.0.0.1:7447",)))
    keys: wire.Keys | None = None
    new_run_id: bool = False
    wait_subscriber_s: float = 10.0
    auth: Any = None  # flutterwatch.service.auth.MessageAuth: every republished value signed


@dataclass(frozen=True, slots=True)
class ReplayConfig:
    """What a replay does (the command line, validated).

    Attributes
    ----------
    session_path : the MCAP session
    speed : x real time on the recorded log times; None: as fast as possible
    start_s, end_s : data-time range [s from the first recorded accel block]; None: unbounded
    test_point : replay only this recorded test point (exclusive with start_s/end_s)
    loci_path : loci overriding the recorded ones
    pipeline : configuration overriding the recorded one (``--alarm-config``), None: recorded
    band : identification band override [Hz]
    rrd_path, viewer_url : rerun outputs
    report_path, plot_path : outputs; table : print the test-point table
    publish : republish the streams on zenoh
    strict : a damaged file is an error instead of a warning
    quiet : no per-event console lines
    window_workers : processes for the sliding windows' identifications (None: as many as
        the backlog needs, up to the CPU count; 0: inline, in this process: a campaign's tasks,
        already one per core)
    """

    session_path: str
    speed: float | None = None
    start_s: float | None = None
    end_s: float | None = None
    test_point: str | None = None
    loci_path: str | None = None
    pipeline: PipelineConfig | None = None
    config_path: str | None = None
    band: tuple[float, float] | None = None
    rrd_path: str | None = None
    viewer_url: str | None = None
    report_path: str | None = None
    plot_path: str | None = None
    table: bool = False
    publish: PublishConfig | None = None
    strict: bool = False
    quiet: bool = False
    print_windows: bool = False
    model_path: str | None = None  # the model to update (default: recorded, or the loci's)
    window_workers: int | None = None

    def __post_init__(self) -> None:
        check_workers(self.window_workers, "window_workers")
        if self.rrd_path is not None and self.viewer_url is not None:
            raise ConfigError("give --rrd or --viewer, not both")
        if self.test_point is not None and (self.start_s is not None or self.end_s is not None):
            raise ConfigError("give --test-point or --from/--to, not both")
        for name in ("start_s", "end_s"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise ConfigError(
                    f"--{'from' if name == 'start_s' else 'to'} must be a finite "
                    f"number of seconds, got {v!r}"
                )
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise ConfigError(f"--to ({self.end_s:g} s) must be after --from ({self.start_s:g} s)")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise ConfigError(f"--speedup must be a number > 0 (x real time), got {self.speed!r}")


@dataclass(frozen=True, slots=True)
class ReplayResult:
    """What a replay produced.

    Attributes
    ----------
    run_id : the replay's run id (its estimates and alarms carry it)
    report : the report (the live monitor's format plus a ``replay`` section)
    estimates : every estimate (test points and sliding windows), in emission order
    alarms : every alarm raised, in order
    read : the file's read report (damage, if any)
    warnings : the warning lines printed
    counts : the pipeline's counters
    samples : accelerometer samples replayed (per channel x channels)
    data_s : data time replayed [s]; wall_s : wall-clock duration of the replay [s]
    """

    run_id: str
    report: dict[str, Any]
    estimates: tuple[wire.EstimateMsg, ...]
    alarms: tuple[wire.AlarmMsg, ...]
    read: ReadReport
    warnings: tuple[str, ...]
    counts: dict[str, int]
    samples: int
    data_s: float
    wall_s: float


class _Console:
    """The monitor's console lines, without the periodic health lines (a replay prints its
    damage and sequence findings once, at the end)."""

    def __init__(self, console: ConsoleSink) -> None:
        self.console = console

    def handle(self, event: Event) -> None:
        if not isinstance(event, StatusEvent):
            self.console.handle(event)

    def close(self) -> None:
        self.console.close()


class _Collect:
    """The result's estimates and alarms, and the amount of data replayed."""

    def __init__(self) -> None:
        self.estimates: list[wire.EstimateMsg] = []
        self.alarms: list[wire.AlarmMsg] = []
        self.samples = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def handle(self, event: Event) -> None:
        if isinstance(event, EstimateEvent):
            self.estimates.append(event.estimate)
        elif isinstance(event, AlarmEvent) and event.action == "raised":
            self.alarms.append(event.alarm)
        elif isinstance(event, Received) and isinstance(event.value, wire.AccelBlock):
            b = event.value
            self.samples += b.n_samples * b.n_channels
            self.first_ns = b.t0_ns if self.first_ns is None else min(self.first_ns, b.t0_ns)
            self.last_ns = b.end_ns if self.last_ns is None else max(self.last_ns, b.end_ns)

    def close(self) -> None:
        pass


def _range_ns(
    config: ReplayConfig, session: RecordedSession, pcfg: PipelineConfig
) -> tuple[int | None, int | None, int | None]:
    """(start, end, origin) of the replayed data range [ns]."""
    if config.test_point is not None:
        start, end = test_point_range(session, config.test_point)
        seg = pcfg.steps.segment
        # past the end long enough that the test point ends as it did live (an id change or
        # steadiness lost within exit_time_s, a silence within max_gap_s), not at end of data
        post = round((seg.exit_time_s + seg.max_gap_s + 1.0) * NS)
        return start, end + post, None
    if config.start_s is None and config.end_s is None:
        return None, None, None
    origin = session.first_data_ns()
    lo = None if config.start_s is None else origin + round(config.start_s * NS)
    hi = None if config.end_s is None else origin + round(config.end_s * NS)
    return lo, hi, origin


def _pipeline_config(config: ReplayConfig, session: RecordedSession) -> PipelineConfig:
    pcfg = config.pipeline if config.pipeline is not None else session.pipeline_config()
    if config.band is not None:
        pcfg = dataclasses.replace(
            pcfg, identify=dataclasses.replace(pcfg.identify, band=config.band)
        )
    return pcfg


def _damage_lines(
    session: RecordedSession, source: McapSource, collected: _Collect, origin_ns: int | None
) -> list[str]:
    """One warning line per kind of damage or omission: what was lost and how much."""
    out = [f"warning: {w}" for w in session.warnings]
    rep = session.reader.report
    if rep.losses:
        pct = 100.0 * rep.bytes_lost / max(rep.file_bytes, 1)
        n = rep.messages_lost
        what = "an unknown number of messages" if n is None else f"{n} messages"
        upto = ""
        if collected.last_ns is not None and origin_ns is not None:
            upto = f"; data replayed up to {(collected.last_ns - origin_ns) / NS:.3f} s"
        out.append(
            f"warning: {session.path} is damaged: lost {rep.bytes_lost} bytes "
            f"({pct:.1f} % of the file, {what}){upto}; replayed the "
            f"{rep.messages} readable messages of {rep.chunks} complete chunks"
        )
    st = source.stats()
    if st.decode_error_total:
        kinds = ", ".join(f"{s}/{k}: {n}" for (s, k), n in sorted(st.decode_errors.items()))
        out.append(
            f"warning: {st.decode_error_total} recorded messages did not decode and were "
            f"not replayed ({kinds}); last: {st.last_decode_error}"
        )
    for s, q in st.sequence.items():
        dropped = q.duplicates + q.late + q.stale
        if dropped:
            out.append(
                f"warning: {dropped} recorded {s} values were duplicate or out of order "
                f"and not replayed ({q.duplicates} duplicate, {q.late} late, "
                f"{q.stale} stale)"
            )
        if q.missing:
            out.append(
                f"warning: the recorded {s} stream has {q.gaps} sequence gaps "
                f"({q.missing} values missing)"
            )
    return out


def main(
    config: ReplayConfig, out: TextIO | None = None, err: TextIO | None = None
) -> ReplayResult:
    """Replay a session (see the module docstring)."""
    out = out if out is not None else sys.stdout
    err = err if err is not None else sys.stderr
    wall0 = time.monotonic()
    session = open_recorded(config.session_path, on_damage="raise" if config.strict else "recover")
    pcfg = _pipeline_config(config, session)
    loci, loci_desc = load_loci(session, config.loci_path)
    model, model_desc = recorded_model(session, loci, config.model_path)
    if loci_desc is not None and model_desc is not None:
        loci_desc = {**loci_desc, "update_model": model_desc}
    start_ns, end_ns, origin_ns = _range_ns(config, session, pcfg)
    if origin_ns is None:
        origin_ns = session.first_data_ns()
    run_id = wire.new_run_id()
    source = McapSource(session.reader, ("accel", "flight", "status"))
    ranged = DataRange(source, start_ns, end_ns)
    paced = Pacer(ranged, config.speed)
    if config.quiet or config.table:  # no per-event lines: say how far it is
        from flutterwatch.replay.progress import with_progress

        paced = with_progress(paced, session.reader, err)  # type: ignore[assignment]
    collected = _Collect()
    report = ReportSink(None, run_id=run_id, loci=loci_desc)
    sinks: list[Any] = []
    if not config.quiet:
        sinks.append(_Console(ConsoleSink(out, sliding=config.print_windows)))
    sinks += [collected, report]
    want_spectrum = False
    if config.rrd_path is not None or config.viewer_url is not None:
        from flutterwatch.service.overlay.writer import RerunWriter

        rr = RerunWriter(
            rrd_path=config.rrd_path,
            viewer_url=config.viewer_url,
            app_id="flutterwatch",
            recording_id=run_id,
        )
        sinks.append(
            RerunLogSink(
                rr,
                loci,
                pcfg.steps.alarms.threshold.damping_ratio_min,
                band_hz=pcfg.identify.band,
                plan_eas_m_s=pcfg.plan.airspeeds_eas_m_s,
                trend_z=pcfg.steps.alarms.trend.z,
            )
        )
        want_spectrum = True
    zsession = None
    publish = None
    try:
        if config.publish is not None:
            from flutterwatch.replay.publish import PublishSink
            from flutterwatch.service.transport import open_session

            zsession = open_session(config.publish.zenoh)
            publish = PublishSink(
                zsession,
                config.publish.keys or session.keys,
                new_run_id=config.publish.new_run_id,
                auth=config.publish.auth,
            )
            sinks.append(publish)
            publish.wait_subscribers(config.publish.wait_subscriber_s)
        pipeline = Pipeline(
            pcfg,
            loci,
            sinks=sinks,
            clock=VirtualClock(),
            run_id=run_id,
            source_stats=source.stats,
            want_spectrum=want_spectrum,
            flag_late_join=start_ns is None,  # a range starts where chosen
            model=model,
            # windows on a second core; as fast as possible, each applied once a window length
            # of data has followed its end: reproducible event positions, and the worker has
            # the next windows queued meanwhile; paced (to be watched), as soon as ready, live
            window_workers=config.window_workers,
            window_lag_s=None if config.speed is not None else pcfg.steps.segment.window_length_s,
        )
        try:
            run_pipeline(paced, pipeline)
        finally:
            pipeline.close()
    finally:
        if zsession is not None:
            zsession.close()
    lines = _damage_lines(session, source, collected, origin_ns)
    if collected.samples == 0:
        lines.append("warning: no accelerometer data in the replayed range")
    for line in lines:
        print(line, file=err, flush=True)
    wall_s = time.monotonic() - wall0
    data_s = 0.0 if collected.first_ns is None else (collected.last_ns - collected.first_ns) / NS  # type: ignore[operator]
    rep = report.report()
    if config.test_point is not None:
        rep["test_points"] = [t for t in rep["test_points"] if t["id"] == config.test_point]
    rep["replay"] = {
        "session": session.path,
        "recorded_run_id": session.monitor_run_id,
        "configuration": "recorded" if config.pipeline is None else config.config_path or "given",
        "speed": "as fast as possible" if config.speed is None else config.speed,
        "range_ns": [start_ns, end_ns],
        "origin_ns": origin_ns,
        "test_point": config.test_point,
        "outside_range": dict(ranged.skipped),
        "file": {
            "complete": session.reader.report.complete,
            "mode": session.reader.report.mode,
            "bytes": session.reader.report.file_bytes,
            "bytes_lost": session.reader.report.bytes_lost,
            "messages_lost": session.reader.report.messages_lost,
            "losses": [dataclasses.asdict(x) for x in session.reader.report.losses],
        },
        "warnings": lines,
        "published": None if publish is None else dict(publish.published),
        "samples": collected.samples,
        "data_s": data_s,
        "wall_s": wall_s,
    }
    if config.report_path is not None:
        write_json(config.report_path, rep)
    if config.table:
        from flutterwatch.replay.table import format_table

        print(format_table(rep, origin_ns=origin_ns), file=out, flush=True)
    if config.plot_path is not None:
        from flutterwatch.replay.report_plot import plot_report

        plot_report(
            rep,
            config.plot_path,
            loci=loci,
            damping_threshold=pcfg.steps.alarms.threshold.damping_ratio_min,
        )
    if not config.quiet:
        speed = f"{data_s / wall_s:.1f}x real time" if wall_s > 0 and data_s > 0 else ""
        print(
            f"flutterwatch replay {run_id}: {pipeline.counts['test_points']} test points, "
            f"{pipeline.counts['estimates']} estimates, {pipeline.counts['alarms_raised']} "
            f"alarms; {data_s:.1f} s of data in {wall_s:.1f} s {speed}"
            + (f"; report {config.report_path}" if config.report_path else "")
            + (f"; plot {config.plot_path}" if config.plot_path else ""),
            file=out,
            flush=True,
        )
    return ReplayResult(
        run_id,
        rep,
        tuple(collected.estimates),
        tuple(collected.alarms),
        session.reader.report,
        tuple(lines),
        dict(pipeline.counts),
        collected.samples,
        data_s,
        wall_s,
    )


def recorded_model(
    session: RecordedSession, loci: Any, model_path: str | None
) -> tuple[Any | None, dict[str, Any] | None]:
    """The model to update (service/model_source.py): ``--model``, else the session's
    ``model.json`` attachment, else the loci's embedded model; (None, None) without loci."""
    if loci is None:
        return None, None
    from flutterwatch.service.model_source import MODEL_ATTACHMENT, find_model

    return find_model(
        loci,
        model_path,
        None if model_path is not None else recorded_model_bytes(session),
        f"{session.path}:{MODEL_ATTACHMENT}",
    )


def recorded_model_bytes(session: RecordedSession) -> bytes | None:
    """The session's ``model.json`` attachment (the monitor's ``--model`` file), if any."""
    from flutterwatch.service.model_source import MODEL_ATTACHMENT

    return next((a.data for a in session.reader.attachments if a.name == MODEL_ATTACHMENT), None)


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` atomically (a ``.tmp`` sibling, then rename)."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=1, allow_nan=False))
        tmp.replace(p)
    except OSError as exc:
        raise RecordingError(f"cannot write report {p}: {exc.strerror}") from None


__all__ = ["PublishConfig", "ReplayConfig", "ReplayResult", "load_config", "main"]
