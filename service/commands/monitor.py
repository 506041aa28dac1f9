"""``flutterwatch monitor``: live estimates against predictions, alarms, and the session log."""

from __future__ import annotations

import argparse
import signal
import threading
from typing import TYPE_CHECKING

from service.commands._common import add_zenoh_config_argument

if TYPE_CHECKING:
    from service.monitor import MonitorConfig

help = "live monitoring: zenoh ingest, identification vs predictions, alarms, MCAP session log"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--loci", required=True, help="loci JSON of `flutterwatch predict`")
    p.add_argument("--aircraft", default="default", help="aircraft key chunk (default: default)")
    p.add_argument("--prefix", default="flutterwatch", help="key prefix (default: flutterwatch)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--listen", metavar="ENDPOINT",
                       help="listen on ENDPOINT, e.g. tcp/127.0.0.1:7447 (the default)")
    where.add_argument("--connect", metavar="ENDPOINT",
                       help="connect to ENDPOINT (a peer or a router)")
    p.add_argument("--mode", choices=("peer", "client"), default="peer",
                   help="zenoh mode (client: through a router, needs --connect)")
    add_zenoh_config_argument(p)
    p.add_argument("--mcap", help="session log to write (MCAP)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--rrd", help="rerun recording to write (.rrd)")
    out.add_argument("--viewer", help="stream to a running rerun viewer, e.g. "
                                      "rerun+http://127.0.0.1:9876/proxy")
    p.add_argument("--alarm-config", help="configuration file (JSON or TOML): segment, alarms, "
                                          "identify, match, plan, monitor sections")
    p.add_argument("--band", help="LO:HI identification band [Hz] (overrides the file)")
    p.add_argument("--report", help="session report to write at exit (JSON)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--ignore-end-of-stream", action="store_true",
                   help="keep running after a source's end-of-stream message")
    p.add_argument("--no-history", action="store_true",
                   help="plain subscribers (no late join from the publishers' caches)")
    p.add_argument("--on-full", choices=("drop", "block"), default="drop",
                   help="full ingest queue: drop and count (default) or block zenoh")
    p.add_argument("--print-windows", action="store_true", help="print sliding-window estimates")


def config_from_args(args: argparse.Namespace) -> MonitorConfig:
    import dataclasses

    from service import wire
    from service.commands._common import parse_band, zenoh_config
    from service.monitor import MonitorConfig
    from service.pipeline import PipelineConfig, load_pipeline_config

    zcfg = zenoh_config(args.mode, args.connect, args.listen, default="listen",
                        base_file=args.zenoh_config)
    pcfg = load_pipeline_config(args.alarm_config) if args.alarm_config else PipelineConfig()
    if args.band:
        pcfg = dataclasses.replace(
            pcfg, identify=dataclasses.replace(pcfg.identify, band=parse_band(args.band)))
    return MonitorConfig(
        loci_path=args.loci, keys=wire.Keys(args.prefix, args.aircraft), zenoh=zcfg,
        pipeline=pcfg, mcap_path=args.mcap, rrd_path=args.rrd, viewer_url=args.viewer,
        report_path=args.report, config_path=args.alarm_config, duration_s=args.duration,
        exit_on_end_of_stream=not args.ignore_end_of_stream, history=not args.no_history,
        on_full=args.on_full, print_windows=args.print_windows)


def run(args: argparse.Namespace) -> int:
    from service.monitor import main

    config = config_from_args(args)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        main(config, stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0
