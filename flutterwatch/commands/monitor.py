"""``flutterwatch monitor``: live estimates against predictions, alarms, and the session log."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from flutterwatch.commands._common import (
    add_key_arguments,
    add_overwrite_argument,
    add_rerun_arguments,
    add_zenoh_arguments,
    check_not_inputs,
    check_outputs,
    session_folder,
    stop_on_signals,
)
from flutterwatch.commands._options import DeprecatedAlias

if TYPE_CHECKING:
    from flutterwatch.service.monitor import MonitorConfig


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--loci", required=True, help="loci JSON of `flutterwatch predict`")
    add_key_arguments(p)
    add_zenoh_arguments(
        p,
        listen_help="listen on ENDPOINT, e.g. tcp/127.0.0.1:7447 (the default)",
        connect_help="connect to ENDPOINT (a peer or a router)",
    )
    p.add_argument("--mcap", help="session log to write (MCAP)")
    p.add_argument(
        "--session-dir",
        metavar="DIR",
        help="a new folder DIR/<UTC start>-<run id> per run for the relative "
        "--mcap, --rrd and --report names (a restart never reuses a file)",
    )
    add_rerun_arguments(p)
    p.add_argument(
        "--model",
        help="the loci's model JSON, updated from the measurements after "
        "each test point (default: the model embedded in the loci)",
    )
    p.add_argument(
        "--config",
        "--alarm-config",
        dest="alarm_config",
        action=DeprecatedAlias,
        new="--config",
        help="(--alarm-config: deprecated alias) "
        "pipeline configuration file (JSON or TOML): segment, alarms, "
        "identify, match, plan, monitor sections",
    )
    p.add_argument("--band", help="LO:HI identification band [Hz] (overrides the file)")
    p.add_argument("--report", help="session report (JSON), rewritten after every test point")
    add_overwrite_argument(p)
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument(
        "--ignore-end-of-stream",
        action="store_true",
        help="keep running after a source's end-of-stream message",
    )
    p.add_argument(
        "--no-history",
        action="store_true",
        help="plain subscribers (no late join from the publishers' caches)",
    )
    p.add_argument(
        "--on-full",
        choices=("drop", "block"),
        default="drop",
        help="full ingest queue: drop and count (default) or block zenoh",
    )
    p.add_argument(
        "--max-queue-mib",
        type=float,
        default=512.0,
        metavar="MIB",
        help="bound of the ingest queue in payload bytes [MiB] (default 512)",
    )
    p.add_argument(
        "--max-message-mib",
        type=float,
        default=16.0,
        metavar="MIB",
        help="larger payloads are rejected before decoding [MiB] (default 16)",
    )
    p.add_argument("--print-windows", action="store_true", help="print sliding-window estimates")
    p.add_argument(
        "--log-time",
        choices=("receive", "data"),
        default="receive",
        help="MCAP log times: receive (a live flight) or data (a simulated, sped-up "
        "session: its flight time, never decreasing in the order received; "
        "docs/wire.md)",
    )


def config_from_args(args: argparse.Namespace) -> MonitorConfig:
    import dataclasses
    import time

    from flutterwatch.commands._common import load_auth, parse_band, zenoh_config
    from flutterwatch.service import wire
    from flutterwatch.service.config import PipelineConfig, load_config
    from flutterwatch.service.errors import ConfigError
    from flutterwatch.service.monitor import MonitorConfig

    run_id = wire.new_run_id()
    start_ns = time.time_ns()
    mcap, rrd, report = args.mcap, args.rrd, args.report
    if args.session_dir is not None:
        folder = session_folder(args.session_dir, run_id, start_ns)
        mcap, rrd, report = (None if x is None else str(folder / x) for x in (mcap, rrd, report))
    if rrd is not None and not rrd.endswith(".rrd"):
        raise ConfigError(f"--rrd {rrd!r} must end in '.rrd'")
    check_outputs(
        [("--mcap", mcap), ("--rrd", rrd), ("--report", report)],
        args.overwrite,
        make_parents={"--mcap", "--rrd", "--report"} if args.session_dir else (),
    )
    check_not_inputs(
        [("--mcap", mcap), ("--rrd", rrd), ("--report", report)],
        [args.loci, args.alarm_config, args.zenoh_config, args.model],
    )
    zcfg = zenoh_config(
        args.mode, args.connect, args.listen, default="listen", base_file=args.zenoh_config
    )
    pcfg = load_config(args.alarm_config) if args.alarm_config else PipelineConfig()
    if args.band:
        pcfg = dataclasses.replace(
            pcfg, identify=dataclasses.replace(pcfg.identify, band=parse_band(args.band))
        )
    return MonitorConfig(
        loci_path=args.loci,
        keys=wire.Keys(args.prefix, args.aircraft),
        zenoh=zcfg,
        pipeline=pcfg,
        mcap_path=mcap,
        rrd_path=rrd,
        viewer_url=args.viewer,
        report_path=report,
        config_path=args.alarm_config,
        duration_s=args.duration,
        exit_on_end_of_stream=not args.ignore_end_of_stream,
        history=not args.no_history,
        on_full=args.on_full,
        print_windows=args.print_windows,
        run_id=run_id,
        max_queue_bytes=_mib(args.max_queue_mib, "--max-queue-mib"),
        max_message_bytes=_mib(args.max_message_mib, "--max-message-mib"),
        auth=load_auth(args.auth_key),
        model_path=args.model,
        log_time=args.log_time,
    )


def _mib(x: float, flag: str) -> int:
    from flutterwatch.service.errors import ConfigError

    if not (isinstance(x, float) and 0 < x <= 1 << 20):
        raise ConfigError(f"{flag} {x!r} must be in (0, 1048576] MiB")
    return max(1, round(x * (1 << 20)))


def run(args: argparse.Namespace) -> int:
    from flutterwatch.service.monitor import main

    config = config_from_args(args)
    if args.session_dir is not None:  # the run's own folder, made once everything is checked
        from pathlib import Path

        from flutterwatch.service.errors import ConfigError

        for out in (config.mcap_path, config.rrd_path, config.report_path):
            if out is not None:
                try:
                    Path(out).parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise ConfigError(
                        f"--session-dir: cannot create {str(Path(out).parent)!r}: {exc.strerror}"
                    ) from None
    with stop_on_signals() as stop:
        main(config, stop)
    return 0
