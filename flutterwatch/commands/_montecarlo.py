"""``flutterwatch predict ... --monte-carlo N --vary PARAM:DIST``: the options and the run.

``flutterwatch/commands/predict.py`` adds these options (:func:`add_arguments`) and hands over to
:func:`run` when ``--monte-carlo`` is given; the work is :func:`flutterwatch.campaign.mc_run.main`
(docs/campaign.md, "Monte-Carlo prediction").
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flutterwatch.commands._common import add_dask_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Monte-Carlo prediction (Dask tasks, docs/campaign.md)")
    g.add_argument(
        "--monte-carlo",
        type=int,
        metavar="N",
        help="predict N samples of the model parameters given by --vary",
    )
    g.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="PARAM:DIST",
        help="a sampled factor, e.g. stiffness:normal(1,0.03); repeatable",
    )
    g.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    g.add_argument(
        "--envelope-speed",
        type=float,
        metavar="V",
        help="flutter probability counted up to V (default: the top of --speeds)",
    )
    g.add_argument(
        "--mc-out",
        metavar="FILE",
        help="Monte-Carlo report (default: next to --out, NAME.montecarlo.json)",
    )
    add_dask_arguments(g)


def outputs(args: argparse.Namespace) -> list[str]:
    mc = args.mc_out or str(Path(args.out).with_suffix("")) + ".montecarlo.json"
    return [args.out, mc] + [p for p in (args.plot, args.rrd) if p]


def run(args: argparse.Namespace) -> int:
    from flutterwatch.campaign.cluster import ClusterConfig
    from flutterwatch.campaign.mc_run import MonteCarloConfig, main, summary_lines, write_json
    from flutterwatch.campaign.montecarlo import parse_vary
    from flutterwatch.commands.predict import resolve_speeds, summary_table
    from flutterwatch.predictor.loci import compute_loci
    from flutterwatch.predictor.locifile import write_loci
    from flutterwatch.predictor.model import load_model
    from flutterwatch.service.errors import ConfigError
    from flutterwatch.service.outputs import check_outputs

    if args.method != "transient":
        raise ConfigError("--monte-carlo runs the transient method (give --method transient)")
    if args.vary == []:
        raise ConfigError("--monte-carlo needs at least one --vary PARAM:DIST")
    files = outputs(args)
    check_outputs([("--out", f) for f in files], args.overwrite, make_parents={"--out"})
    for f in files:  # created as write_loci creates the loci file's directory
        try:
            Path(f).parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(
                f"{f}: cannot create directory {Path(f).parent}: {exc.strerror}"
            ) from None
    model = load_model(args.model)
    speeds = resolve_speeds(args, model)
    varies = tuple(parse_vary(v) for v in args.vary)
    config = MonteCarloConfig(
        model=model,
        model_path=args.model,
        speeds=speeds,
        n_samples=args.monte_carlo,
        varies=varies,
        seed=args.seed,
        density=args.density,
        n_modes=args.modes,
        method=args.eigen,
        envelope=args.envelope_speed,
        cluster=ClusterConfig(scheduler=args.scheduler, workers=args.workers),
    )
    from flutterwatch.campaign.montecarlo import sample_factors

    sample_factors(varies, args.monte_carlo, args.seed)  # bad N or seed: an error before work
    nominal = compute_loci(
        model, speeds, density=args.density, method=args.eigen, n_modes=args.modes
    )
    unit = model.units.as_dict()["speed"]
    write_loci(args.out, nominal, model.units)
    print(summary_table(nominal, unit))
    print(f"  wrote {args.out}")
    res = main(config, nominal)
    write_json(files[1], res.report)
    print("\n".join(summary_lines(res.report, unit)))
    print(f"  wrote {files[1]} ({res.report['wall_s']:.1f} s)")
    if args.plot:
        from flutterwatch.campaign.mc_plot import plot_band

        plot_band(
            args.plot, nominal, res.samples, speeds, res.report, unit, n_modes=args.plot_modes
        )
        print(f"  wrote {args.plot}")
    if args.rrd:
        from flutterwatch.predictor.locifile import read_loci
        from flutterwatch.service.overlay.loci import save_loci_rrd

        save_loci_rrd(args.rrd, read_loci(args.out))
        print(f"  wrote {args.rrd}")
    return 0
