"""``flutterwatch replay SESSION.mcap``: a recorded session through the live monitor's pipeline.

Parses the command line into a :class:`flutterwatch.replay.run.ReplayConfig` and calls
:func:`flutterwatch.replay.run.main`; see ``docs/replay.md``.
"""

from __future__ import annotations

import argparse
import signal
from typing import TYPE_CHECKING

from flutterwatch.commands._common import (
    add_key_arguments,
    add_overwrite_argument,
    add_rerun_arguments,
    add_zenoh_arguments,
    check_not_inputs,
    check_outputs,
    load_auth,
)
from flutterwatch.commands._options import DeprecatedAlias, fail_on_code
from flutterwatch.service.errors import ConfigError

if TYPE_CHECKING:
    from flutterwatch.replay.run import ReplayConfig


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", help="session file (.mcap) written by `flutterwatch monitor`")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--as-fast-as-possible",
        dest="speed",
        action="store_const",
        const=None,
        help="no pacing (the default)",
    )
    pace.add_argument(
        "--realtime",
        dest="speed",
        action="store_const",
        const=1.0,
        help="paced at the recorded log times",
    )
    pace.add_argument(
        "--speedup",
        "--speed",
        dest="speed",
        type=float,
        metavar="N",
        action=DeprecatedAlias,
        new="--speedup",
        help="paced at N x the recorded log-time rate (--speed: deprecated alias)",
    )
    p.set_defaults(speed=None)
    p.add_argument(
        "--from",
        dest="start_s",
        type=float,
        metavar="T",
        help="start of the replayed range [s of data time from the first block]",
    )
    p.add_argument(
        "--to",
        dest="end_s",
        type=float,
        metavar="T",
        help="end of the replayed range [s of data time from the first block]",
    )
    p.add_argument("--test-point", metavar="ID", help="replay only the recorded test point ID")
    p.add_argument("--loci", help="loci JSON overriding the loci recorded in the session")
    p.add_argument(
        "--config",
        "--alarm-config",
        dest="alarm_config",
        action=DeprecatedAlias,
        new="--config",
        help="pipeline configuration file (JSON or TOML) overriding the "
        "recorded one (--alarm-config: deprecated alias)",
    )
    p.add_argument(
        "--model",
        help="the loci's model JSON to update after each test point "
        "(default: the recorded one, or the loci's embedded model)",
    )
    p.add_argument(
        "--fail-on",
        choices=("caution", "warning"),
        help="exit with 1 when an alarm of this level or higher was raised (batch use); "
        "without it the exit code ignores alarms",
    )
    p.add_argument("--band", help="LO:HI identification band [Hz] (overrides the configuration)")
    add_rerun_arguments(p)
    p.add_argument(
        "--publish",
        action="store_true",
        help="republish the recorded accel/flight/status streams on zenoh",
    )
    add_zenoh_arguments(
        p,
        listen_help="--publish: listen on ENDPOINT",
        connect_help="--publish: connect to ENDPOINT (default tcp/127.0.0.1:7447)",
        mode_help="--publish: zenoh mode (client: through a router, needs --connect)",
    )
    add_key_arguments(p, recorded=True)
    p.add_argument(
        "--new-run-id",
        action="store_true",
        help="--publish: fresh run ids instead of the recorded ones",
    )
    p.add_argument(
        "--wait-subscriber",
        type=float,
        default=10.0,
        metavar="S",
        help="--publish: wait up to S s for the monitor to subscribe (default 10)",
    )
    p.add_argument("--report", help="session report to write (JSON)")
    p.add_argument("--table", action="store_true", help="print the table of test points")
    p.add_argument("--plot", help="measured vs predicted frequency and damping (PNG)")
    add_overwrite_argument(p)
    p.add_argument(
        "--strict",
        action="store_true",
        help="a damaged or unfinished file is an error, not a warning",
    )
    p.add_argument("--quiet", action="store_true", help="no per-event lines")
    p.add_argument("--print-windows", action="store_true", help="print sliding-window estimates")


MAX_RANGE_S = 1e9  # --from/--to beyond this [s] (31 years) overflow int64 nanoseconds


def config_from_args(args: argparse.Namespace) -> ReplayConfig:
    from flutterwatch.commands._common import parse_band, zenoh_config
    from flutterwatch.replay.run import PublishConfig, ReplayConfig
    from flutterwatch.service import wire
    from flutterwatch.service.config import load_config

    for flag, t in (("--from", args.start_s), ("--to", args.end_s)):
        if t is not None and abs(t) > MAX_RANGE_S:  # (NaN and inf: ReplayConfig's message)
            raise ConfigError(f"{flag} {t:g} s is beyond {MAX_RANGE_S:g} s of data time")
    if args.rrd is not None and not args.rrd.endswith(".rrd"):
        raise ConfigError(f"--rrd {args.rrd!r} must end in '.rrd'")
    check_outputs(
        [("--rrd", args.rrd), ("--report", args.report), ("--plot", args.plot)], args.overwrite
    )
    check_not_inputs(
        [("--rrd", args.rrd), ("--report", args.report), ("--plot", args.plot)],
        [args.session, args.loci, args.alarm_config, args.model],
    )
    publish = None
    zenoh_args = [n for n in ("connect", "listen", "aircraft", "prefix") if getattr(args, n)]
    if args.new_run_id:
        zenoh_args.append("new_run_id")
    if args.publish:
        zcfg = zenoh_config(
            args.mode, args.connect, args.listen, default="connect", base_file=args.zenoh_config
        )
        keys = None
        if args.aircraft or args.prefix:
            keys = wire.Keys(args.prefix or "flutterwatch", args.aircraft or "default")
        if not args.wait_subscriber > 0:
            raise ConfigError(f"--wait-subscriber must be > 0 s, got {args.wait_subscriber!r}")
        publish = PublishConfig(
            zcfg, keys, args.new_run_id, args.wait_subscriber, load_auth(args.auth_key)
        )
    elif zenoh_args:
        raise ConfigError(f"--{zenoh_args[0].replace('_', '-')} only applies with --publish")
    return ReplayConfig(
        session_path=args.session,
        speed=args.speed,
        start_s=args.start_s,
        end_s=args.end_s,
        test_point=args.test_point,
        loci_path=args.loci,
        pipeline=load_config(args.alarm_config) if args.alarm_config else None,
        config_path=args.alarm_config,
        band=parse_band(args.band) if args.band else None,
        rrd_path=args.rrd,
        viewer_url=args.viewer,
        report_path=args.report,
        plot_path=args.plot,
        table=args.table,
        publish=publish,
        strict=args.strict,
        quiet=args.quiet,
        print_windows=args.print_windows,
        model_path=args.model,
    )


def run(args: argparse.Namespace) -> int:
    from flutterwatch.replay.run import main

    config = config_from_args(args)
    # SIGTERM as KeyboardInterrupt: the sinks close (rerun file, zenoh) on the way out
    old = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        result = main(config)
    finally:
        signal.signal(signal.SIGTERM, old)
    return fail_on_code(result.report.get("alarms", []), args.fail_on)
