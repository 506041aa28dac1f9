"""``flutterwatch campaign SESSION.mcap... --out DIR``: many sessions through the replay's
pipeline as Dask tasks, merged into one campaign report.

Parses the command line into a :class:`flutterwatch.campaign.run.CampaignConfig` and calls
:func:`flutterwatch.campaign.run.main`; see ``docs/campaign.md``.
"""

from __future__ import annotations

import argparse
import signal

from flutterwatch.commands._common import add_dask_arguments
from flutterwatch.commands._options import DeprecatedAlias


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "sessions",
        nargs="+",
        metavar="SESSION.mcap",
        help="session files (a directory: every *.mcap in it, sorted)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output directory: campaign.json, campaign.png, campaign.rrd (default: campaign/ "
        "beside the first session file; existing outputs are refused unless --overwrite)",
    )
    add_dask_arguments(p)
    p.add_argument("--loci", help="loci JSON overriding every session's recorded loci")
    p.add_argument(
        "--config",
        "--alarm-config",
        dest="alarm_config",
        action=DeprecatedAlias,
        new="--config",
        help="pipeline configuration file overriding the recorded ones "
        "(--alarm-config: deprecated alias)",
    )
    p.add_argument("--band", help="LO:HI identification band [Hz] (overrides the configuration)")
    p.add_argument(
        "--split",
        choices=("sessions", "test-points"),
        default="sessions",
        help="one task per session (default), or per recorded test point (alarms "
        "then see one test point each)",
    )
    p.add_argument(
        "--retries", type=int, default=2, help="re-runs of a task that raised (default 2)"
    )
    p.add_argument("--no-plot", action="store_true", help="no campaign.png")
    p.add_argument("--no-rrd", action="store_true", help="no campaign.rrd")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _expand(paths: list[str]) -> tuple[str, ...]:
    from pathlib import Path

    from flutterwatch.service.errors import ConfigError

    out: list[str] = []
    for p in paths:
        if Path(p).is_dir():
            found = sorted(str(f) for f in Path(p).glob("*.mcap"))
            if not found:
                raise ConfigError(f"{p}: no *.mcap files in this directory")
            out += found
        else:
            out.append(p)
    return tuple(out)


def default_out(sessions: tuple[str, ...]) -> str:
    """``campaign`` beside the first session file (a directory given holds its sessions)."""
    from pathlib import Path

    return str(Path(sessions[0]).parent / "campaign")


def run(args: argparse.Namespace) -> int:
    from flutterwatch.campaign.cluster import ClusterConfig
    from flutterwatch.campaign.run import CampaignConfig, main
    from flutterwatch.commands._common import parse_band
    from flutterwatch.service.config import load_config

    sessions = _expand(args.sessions)
    if args.out is None:
        args.out = default_out(sessions)
        if not args.quiet:
            print(f"  outputs (no --out): {args.out}", flush=True)
    config = CampaignConfig(
        sessions=sessions,
        out_dir=args.out,
        cluster=ClusterConfig(scheduler=args.scheduler, workers=args.workers),
        loci_path=args.loci,
        pipeline=load_config(args.alarm_config) if args.alarm_config else None,
        config_path=args.alarm_config,
        band=parse_band(args.band) if args.band else None,
        retries=args.retries,
        split=args.split,
        overwrite=args.overwrite,
        plot=not args.no_plot,
        rrd=not args.no_rrd,
        quiet=args.quiet,
    )
    # SIGTERM as KeyboardInterrupt: the cluster and its worker processes close on the way out
    old = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        main(config)
    finally:
        signal.signal(signal.SIGTERM, old)
    return 0
