"""``flutterwatch simulate``: a simulated flight flutter test, published live over zenoh.

Parses the command line into a :class:`~flutterwatch.service.sources.simulated_run.SourceConfig`
and calls :func:`~flutterwatch.service.sources.simulated_run.run_source`, which paces the values
of the simulated flight onto zenoh publishers and/or into an MCAP file. See ``docs/source.md``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from flutterwatch.commands._common import (
    add_key_arguments,
    add_overwrite_argument,
    add_zenoh_arguments,
    check_not_inputs,
    check_outputs,
    load_auth,
    stop_on_signals,
)
from flutterwatch.service.errors import ConfigError

if TYPE_CHECKING:
    from flutterwatch.service.sources.simulated_run import SourceConfig
    from flutterwatch.service.transport import ZenohConfig

QUANTITIES = {"acc": "acceleration", "vel": "velocity", "disp": "deflection"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="model file (JSON), e.g. models/bah_wing.json")
    p.add_argument(
        "--schedule",
        help="test-point schedule (JSON, docs/simulate.md 'Schedule'); default: from the model, "
        "six 60 s test points in light turbulence up to 0.95 x the predicted first instability "
        "(or the flight envelope's top), said on stdout",
    )
    p.add_argument("--rate", type=float, default=512.0, help="sample rate [Hz] (default 512)")
    p.add_argument(
        "--sensors",
        default="all",
        help="comma-separated control points, e.g. s5_h1,s5_h3 (a .acc/.vel/.disp "
        "suffix overrides --quantity); default: all",
    )
    p.add_argument(
        "--quantity",
        choices=sorted(QUANTITIES),
        default="acc",
        help="measured quantity of sensors without suffix (default acc)",
    )
    p.add_argument(
        "--noise",
        type=float,
        default=0.0,
        metavar="PCT",
        help="sensor noise, %% of each channel's RMS (default 0)",
    )
    p.add_argument("--seed", type=int, default=0, help="turbulence and noise seed (default 0)")
    p.add_argument(
        "--block", type=int, metavar="N", help="samples per accel block (default rate/8)"
    )
    p.add_argument(
        "--start-at-rest",
        action="store_true",
        help="start at rest instead of in stationary turbulence (start-up transient)",
    )
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        metavar="N",
        help="publish N x faster than real time (default 1: real time)",
    )
    pace.add_argument(
        "--as-fast-as-possible",
        action="store_true",
        help="no pacing: publish as fast as the simulation (and the link) allow",
    )
    p.add_argument(
        "--start-ns",
        type=int,
        metavar="NS",
        help="time of the first sample [ns since the Unix epoch] (default: now)",
    )
    add_key_arguments(p)
    add_zenoh_arguments(
        p,
        listen_help="listen on ENDPOINT",
        connect_help="connect to ENDPOINT (a listening monitor or a router); default "
        "tcp/127.0.0.1:7447 unless only --mcap is given",
    )
    p.add_argument(
        "--wait",
        type=float,
        default=10.0,
        metavar="S",
        help="wait up to S seconds for a subscriber before the first value "
        "(default 10; 0: do not wait)",
    )
    p.add_argument(
        "--cache",
        type=int,
        default=0,
        metavar="N",
        help="keep the last N values per stream for late-joining monitors "
        "(zenoh.ext advanced publishers; default 0: plain publishers)",
    )
    p.add_argument("--mcap", help="also write every value to this MCAP file (alone: no zenoh)")
    p.add_argument(
        "--truth",
        help="write the ground truth (eigenvalues per test point) and the "
        "schedule flown to this JSON file",
    )
    add_overwrite_argument(p)
    dev = p.add_argument_group("truth differs from prediction (override the schedule's truth)")
    dev.add_argument("--stiffness-scale", type=float, help="K -> s K")
    dev.add_argument("--mass-scale", type=float, help="M -> s M")
    dev.add_argument("--damping-scale", type=float, help="C -> s C")
    dev.add_argument(
        "--added-damping",
        type=float,
        metavar="ZETA",
        help="viscous damping ratio added to every in-vacuo mode",
    )


def load_schedule(path: str) -> Any:
    """The schedule file as a :class:`flutterwatch.simulator.schedule.Schedule` (errors: ConfigError)."""
    from flutterwatch.predictor.jsonfile import read_json
    from flutterwatch.simulator.schedule import schedule_from_dict

    raw = read_json(path, "schedule file", ConfigError)
    try:
        return schedule_from_dict(raw)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def model_schedule(model: Any) -> Any:
    """The schedule derived from the model (simulator/default_schedule.py), said on stdout."""
    from flutterwatch.predictor.boundary import envelope_top_speed
    from flutterwatch.predictor.errors import ModelError
    from flutterwatch.predictor.loci import compute_loci
    from flutterwatch.predictor.speeds import default_speeds, first_scan_top
    from flutterwatch.simulator.default_schedule import default_schedule
    from flutterwatch.simulator.schedule import schedule_from_dict

    rho = model.reference.density
    try:
        rng = default_speeds(model, lambda v: compute_loci(model, v, density=rho))
        first_top = first_scan_top(model)
    except ModelError as exc:
        raise ConfigError(f"{exc}: give --schedule") from None
    envelope = model.flight_envelope
    env_top = None if envelope is None else envelope_top_speed(model, envelope, rho)
    raw, text = default_schedule(
        rng.instability,
        rng.instability_kind,
        first_top,
        model.units.speed_m_s,
        model.units.length_m,
        env_top,
        unit=model.units.as_dict()["speed"],
    )
    print(f"  schedule (no --schedule): {text}", flush=True)
    return schedule_from_dict(raw)


def config_from_args(args: argparse.Namespace) -> SourceConfig:
    from flutterwatch.service.sources.simulated_run import SourceConfig

    check_outputs([("--mcap", args.mcap), ("--truth", args.truth)], args.overwrite)
    check_not_inputs(
        [("--mcap", args.mcap), ("--truth", args.truth)],
        [args.model, args.schedule, args.zenoh_config],
    )
    from flutterwatch.commands._common import zenoh_config
    from flutterwatch.predictor.model import load_model
    from flutterwatch.service import wire
    from flutterwatch.service.sources.simulator import FlightPlan, parse_sensors
    from flutterwatch.simulator.schedule import TruthDeviation
    from flutterwatch.simulator.sensors import SensorConfig

    model = load_model(args.model)
    if args.schedule is not None:
        schedule = load_schedule(args.schedule)
    else:
        schedule = model_schedule(model)
    over = {
        k: v
        for k, v in (
            ("stiffness_scale", args.stiffness_scale),
            ("mass_scale", args.mass_scale),
            ("damping_scale", args.damping_scale),
            ("added_damping_ratio", args.added_damping),
        )
        if v is not None
    }
    if over:
        fields = {
            f: getattr(schedule.truth, f)
            for f in ("stiffness_scale", "mass_scale", "damping_scale", "added_damping_ratio")
        }
        schedule = replace(schedule, truth=TruthDeviation(**{**fields, **over}))
    sensors = SensorConfig(fs_hz=args.rate, noise_percent_rms=args.noise)
    block = args.block if args.block is not None else max(1, round(args.rate / 8))
    chans = parse_sensors(args.sensors, model, QUANTITIES[args.quantity])
    plan = FlightPlan(
        model,
        schedule,
        chans,
        sensors,
        seed=args.seed,
        block_size=block,
        stationary_start=not args.start_at_rest,
    )
    zcfg: ZenohConfig | None = None
    if args.mode == "client" or args.listen or args.connect or not args.mcap:
        zcfg = zenoh_config(
            args.mode, args.connect, args.listen, default="connect", base_file=args.zenoh_config
        )
    return SourceConfig(
        plan,
        wire.Keys(args.prefix, args.aircraft),
        zcfg,
        speedup=None if args.as_fast_as_possible else args.speedup,
        start_ns=args.start_ns,
        wait_s=args.wait,
        cache_samples=args.cache,
        mcap_path=args.mcap,
        truth_path=args.truth,
        model_path=args.model,
        schedule_path=args.schedule or "",
        auth=load_auth(args.auth_key),
    )


def run(args: argparse.Namespace) -> int:
    from flutterwatch.service.sources.simulated_run import run_source

    config = config_from_args(args)
    with stop_on_signals() as stop:
        result = run_source(config, stop)
    return 0 if result.complete else 130
