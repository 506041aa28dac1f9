"""The live monitor: zenoh in, the pipeline, and its sinks (MCAP, rerun, zenoh, report, console).

``main(config)`` is everything ``flutterwatch monitor`` does after parsing its arguments
(``flutterwatch/commands/monitor.py``). It runs the pipeline on the calling thread; zenoh's threads only
decode and enqueue (:class:`~flutterwatch.service.sources.zenoh_source.ZenohSource`). It stops on ``stop`` (the
command sets it on SIGINT/SIGTERM), after ``duration_s``, or at a source's end-of-stream status
message (once every value it names has arrived: :mod:`flutterwatch.service.steps.end_of_stream`); then it
identifies what is pending, finishes the MCAP file (summary and index) and
writes the report.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO

from flutterwatch.service import wire
from flutterwatch.service.clock import WallClock
from flutterwatch.service.config import PipelineConfig, config_to_dict
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.pipeline import Pipeline
from flutterwatch.service.sinks.adapters import ConsoleSink, McapLogSink, RerunLogSink
from flutterwatch.service.sinks.report import ReportSink
from flutterwatch.service.transport import ZenohConfig, open_session

StopReason = Literal["stopped", "duration", "end_of_stream"]
EOS_MAX_WAIT_S = 10.0  # an end-of-stream notice's values missing: stop after this long quiet [s]
EOS_CONFIRM_S = 1.0  # ... then this long for a value that contradicts it (a forged notice) [s]


log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class MonitorConfig:
    """What the monitor does (the command line, validated).

    Attributes
    ----------
    loci_path : loci file of ``flutterwatch predict`` (None: no matching, no deviation alarm)
    keys : the aircraft's key expressions
    zenoh : the session (mode, listen/connect endpoints)
    pipeline : segmentation, alarms, identification, matching, plan
    mcap_path, rrd_path, viewer_url, report_path : outputs (None: not written)
    config_path : the configuration file read (recorded in the MCAP metadata)
    duration_s : stop after this long [s, wall clock], None: until stopped
    exit_on_end_of_stream : stop at a source's end-of-stream status message
    history : late join: advanced subscribers fetching the publishers' caches
    queue_size, on_full, max_queue_bytes, max_message_bytes : the ingest queue, bounded in values
        and in bytes, and the largest payload accepted (see ZenohSource)
    print_windows : print sliding-window estimates too
    run_id : the monitor's run id (None: a new one; the command draws it first, to name the
        output files with it)
    model_path : the pre-test model to update after each test point (None: the model embedded
        in the loci file, if any; see service/model_source.py)
    """

    loci_path: str | None
    keys: wire.Keys = field(default_factory=wire.Keys)
    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(listen=("tcp/127.0.0.1:7447",)))
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    mcap_path: str | None = None
    rrd_path: str | None = None
    viewer_url: str | None = None
    report_path: str | None = None
    config_path: str | None = None
    duration_s: float | None = None
    exit_on_end_of_stream: bool = True
    history: bool = True
    queue_size: int = 4096
    on_full: Literal["drop", "block"] = "drop"
    max_queue_bytes: int = 512 << 20
    max_message_bytes: int = 16 << 20
    auth: Any = (
        None  # flutterwatch.service.auth.MessageAuth: sign published values, check received ones
    )
    print_windows: bool = False
    run_id: str | None = None
    model_path: str | None = None
    log_time: Literal["receive", "data"] = "receive"  # MCAP log times (McapLogSink, docs/wire.md)

    def __post_init__(self) -> None:
        if self.rrd_path is not None and self.viewer_url is not None:
            raise ConfigError("give --rrd or --viewer, not both")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"duration must be > 0 s, got {self.duration_s!r}")


@dataclass(frozen=True, slots=True)
class MonitorResult:
    """How a monitor run ended, and what it produced."""

    reason: StopReason
    run_id: str
    counts: dict[str, int]
    report: dict[str, Any]


def open_mcap(
    path: str,
    config: MonitorConfig,
    run_id: str,
    loci_bytes: bytes | None,
    model_bytes: bytes | None = None,
) -> Any:
    """The session MCAP file, with the configuration as metadata and the loci (and the
    ``--model`` file) as attachments."""
    from flutterwatch.service.recording.writer import SessionWriter

    meta = {
        "flutterwatch.config": {
            "run_id": run_id,
            "prefix": config.keys.prefix,
            "aircraft": config.keys.aircraft,
            "loci_file": config.loci_path or "",
            "config_file": config.config_path or "",
            "pipeline_json": json.dumps(config_to_dict(config.pipeline)),
            "zenoh_json": json.dumps(config.zenoh.json5()),
        }
    }
    attachments = {"loci.json": ("application/json", loci_bytes)} if loci_bytes else None
    if model_bytes:
        from flutterwatch.service.model_source import MODEL_ATTACHMENT

        attachments = {**(attachments or {}), MODEL_ATTACHMENT: ("application/json", model_bytes)}
    return SessionWriter(path, metadata=meta, attachments=attachments)


def main(
    config: MonitorConfig, stop: threading.Event | None = None, out: TextIO | None = None
) -> MonitorResult:
    """Run the monitor until stopped (see the module docstring)."""
    from flutterwatch.service.sinks.zenoh_sink import StatusService, ZenohSink
    from flutterwatch.service.sources.zenoh_source import ZenohSource

    stop = stop if stop is not None else threading.Event()
    loci = None
    loci_bytes = None
    if config.loci_path is not None:
        from flutterwatch.predictor.locifile import read_loci

        loci = read_loci(config.loci_path)
        loci_bytes = Path(config.loci_path).read_bytes()
    model, model_desc, model_bytes = None, None, None
    if loci is not None:  # the model to update after each test point (service/model_source.py)
        from flutterwatch.service.model_source import find_model, read_model_bytes

        model, model_desc = find_model(loci, config.model_path)
        if config.model_path is not None:
            model_bytes = read_model_bytes(config.model_path)
    run_id = config.run_id or wire.new_run_id()
    clock = WallClock()
    report = ReportSink(
        config.report_path,
        run_id=run_id,
        loci=None
        if loci is None
        else {
            "file": config.loci_path,
            "model": loci.model,
            **({"update_model": model_desc} if model_desc else {}),
        },
    )
    console = ConsoleSink(out, sliding=config.print_windows)
    # the console is the last sink: what it says is done (an estimate, an alarm) is already in
    # the session file, the report and on zenoh, even if the process is killed the next instant
    sinks: list[Any] = []
    closers: list[Any] = []
    session = open_session(config.zenoh)
    source = None
    pipeline = None
    status = None
    reason: StopReason = "stopped"
    try:
        source = ZenohSource(
            session,
            config.keys,
            ("accel", "flight", "status"),
            maxsize=config.queue_size,
            on_full=config.on_full,
            max_queue_bytes=config.max_queue_bytes,
            max_message_bytes=config.max_message_bytes,
            auth=config.auth,
            history=config.history,
            clock=time.time_ns,
        )
        if config.mcap_path is not None:
            sinks.append(
                McapLogSink(
                    open_mcap(config.mcap_path, config, run_id, loci_bytes, model_bytes),
                    config.keys,
                    clock.now_ns,
                    loci=loci,
                    log_time=config.log_time,
                )
            )
        want_spectrum = False
        if config.rrd_path is not None or config.viewer_url is not None:
            try:
                from flutterwatch.service.overlay.writer import RerunWriter
            except ImportError as exc:
                raise ConfigError(
                    f"--rrd/--viewer: the rerun sink is unavailable ({exc})"
                ) from None

            rr_sink = RerunWriter(
                rrd_path=config.rrd_path,
                viewer_url=config.viewer_url,
                app_id="flutterwatch",
                recording_id=run_id,
            )
            sinks.append(
                RerunLogSink(
                    rr_sink,
                    loci,
                    config.pipeline.steps.alarms.threshold.damping_ratio_min,
                    band_hz=config.pipeline.identify.band,
                    plan_eas_m_s=config.pipeline.plan.airspeeds_eas_m_s,
                    trend_z=config.pipeline.steps.alarms.trend.z,
                )
            )
            want_spectrum = True
        sinks.append(ZenohSink(session, config.keys, auth=config.auth))
        sinks.append(report)
        sinks.append(console)
        pipeline = Pipeline(
            config.pipeline,
            loci,
            sinks=sinks,
            clock=clock,
            run_id=run_id,
            source_stats=source.stats,
            want_spectrum=want_spectrum,
            model=model,
            window_workers=None,  # ingest goes on while a window is identified
        )
        status = StatusService(session, config.keys, pipeline.status)
        log.info(
            f"{run_id}: listening on {config.keys.all} "
            f"({config.zenoh.mode}, listen={list(config.zenoh.listen)}, "
            f"connect={list(config.zenoh.connect)})"
        )
        deadline = None if config.duration_s is None else time.monotonic() + config.duration_s
        ended_at: float | None = None
        last_value = time.monotonic()
        while not stop.is_set():
            r = source.get(timeout=0.1)
            now = time.monotonic()
            if r is not None:
                pipeline.process(r)
                last_value = now
            else:
                pipeline.poll()  # a window identified meanwhile
            if config.exit_on_end_of_stream:
                # the notice names each stream's last sequence number: stop once those arrived
                # (it may overtake them: it travels on another key) and the streams stayed
                # ended for EOS_CONFIRM_S (a forged notice naming the real run and a number
                # ahead is contradicted by the values that keep coming); a notice whose values
                # never come ends the run after EOS_MAX_WAIT_S without any value (what never
                # came is reported as pending in the health report)
                if pipeline.end_of_stream:
                    ended_at = now if ended_at is None else ended_at
                    if now - ended_at >= EOS_CONFIRM_S:
                        reason = "end_of_stream"
                        break
                else:
                    ended_at = None
                    if pipeline.end_of_stream_pending and now - last_value >= EOS_MAX_WAIT_S:
                        reason = "end_of_stream"
                        log.warning(
                            f"{run_id}: end of stream without "
                            f"the last values: {pipeline.end_of_stream_pending}"
                        )
                        break
                    if pipeline.end_of_stream_when_quiet and now - last_value >= EOS_MAX_WAIT_S:
                        # a notice naming no sequence numbers overtook the last values: the
                        # streams ended when they went quiet
                        reason = "end_of_stream"
                        log.info(f"{run_id}: end of stream (the notice overtook the last values)")
                        break
            if deadline is not None and now >= deadline:
                reason = "duration"
                break
        source.close()
        for r in source.flush():  # held by the stream checks: unconfirmed but uncontradicted
            pipeline.process(r)
        pipeline.finish()
    finally:
        for obj in (status, source):
            if obj is not None:
                obj.close()
        try:
            if pipeline is not None:
                pipeline.close()
            else:
                for s in sinks + closers:
                    s.close()
        finally:
            session.close()
    counts = dict(pipeline.counts) if pipeline is not None else {}
    if pipeline is not None:  # what a failing sink missed; monitoring itself went on
        for name, h in pipeline.health()["sinks"].items():
            log.warning(
                f"{run_id}: sink {name}: {h['errors']} "
                f"errors{', disabled' if h['disabled'] else ''}, last: "
                f"{h['last_error']}"
            )
    log.info(
        f"{run_id}: {reason}; {counts.get('test_points', 0)} test "
        f"points, {counts.get('estimates', 0)} estimates, "
        f"{counts.get('alarms_raised', 0)} alarms"
        + (f"; report {config.report_path}" if config.report_path else "")
        + (f"; session {config.mcap_path}" if config.mcap_path else "")
    )
    return MonitorResult(reason, run_id, counts, report.report())
