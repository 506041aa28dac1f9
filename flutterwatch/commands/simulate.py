"""``flutterwatch simulate``: a simulated flight flutter test, published live over zenoh.

Parses the command line into a :class:`SourceConfig` and calls :func:`main`, which paces the
values of :class:`flutterwatch.service.sources.simulator.SimulatedFlight` onto zenoh publishers (BLOCK
congestion control) and/or straight into an MCAP file. See ``docs/source.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from flutterwatch.commands._common import (
    add_overwrite_argument,
    add_zenoh_config_argument,
    check_not_inputs,
    check_outputs,
    load_auth,
)
from flutterwatch.service.errors import ConfigError

if TYPE_CHECKING:
    from flutterwatch.service.sources.simulator import FlightPlan
    from flutterwatch.service.transport import ZenohConfig
    from flutterwatch.service.wire import Keys, Stream

help = "simulated flight flutter test: accelerometer blocks and flight state over zenoh / MCAP"

QUANTITIES = {"acc": "acceleration", "vel": "velocity", "disp": "deflection"}
LINGER_S = 0.3  # after the last value, before the session closes: lets zenoh flush its queues


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="model file (JSON), e.g. models/bah_wing.json")
    p.add_argument("--schedule", required=True,
                   help="test-point schedule (JSON, docs/simulate.md 'Schedule')")
    p.add_argument("--rate", type=float, default=512.0, help="sample rate [Hz] (default 512)")
    p.add_argument("--sensors", default="all",
                   help="comma-separated control points, e.g. s5_h1,s5_h3 (a .acc/.vel/.disp "
                        "suffix overrides --quantity); default: all")
    p.add_argument("--quantity", choices=sorted(QUANTITIES), default="acc",
                   help="measured quantity of sensors without suffix (default acc)")
    p.add_argument("--noise", type=float, default=0.0, metavar="PCT",
                   help="sensor noise, %% of each channel's RMS (default 0)")
    p.add_argument("--seed", type=int, default=0, help="turbulence and noise seed (default 0)")
    p.add_argument("--block", type=int, metavar="N",
                   help="samples per accel block (default rate/8)")
    p.add_argument("--start-at-rest", action="store_true",
                   help="start at rest instead of in stationary turbulence (start-up transient)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speedup", type=float, default=1.0, metavar="N",
                      help="publish N x faster than real time (default 1: real time)")
    pace.add_argument("--as-fast-as-possible", action="store_true",
                      help="no pacing: publish as fast as the simulation (and the link) allow")
    p.add_argument("--start-ns", type=int, metavar="NS",
                   help="time of the first sample [ns since the Unix epoch] (default: now)")
    p.add_argument("--aircraft", default="default", help="aircraft key chunk (default: default)")
    p.add_argument("--prefix", default="flutterwatch", help="key prefix (default: flutterwatch)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--connect", metavar="ENDPOINT",
                       help="connect to ENDPOINT (a listening monitor or a router); default "
                            "tcp/127.0.0.1:7447 unless only --mcap is given")
    where.add_argument("--listen", metavar="ENDPOINT", help="listen on ENDPOINT")
    p.add_argument("--mode", choices=("peer", "client"), default="peer",
                   help="zenoh mode (client: through a router, needs --connect)")
    add_zenoh_config_argument(p)
    p.add_argument("--wait", type=float, default=10.0, metavar="S",
                   help="wait up to S seconds for a subscriber before the first value "
                        "(default 10; 0: do not wait)")
    p.add_argument("--cache", type=int, default=0, metavar="N",
                   help="keep the last N values per stream for late-joining monitors "
                        "(zenoh.ext advanced publishers; default 0: plain publishers)")
    p.add_argument("--mcap", help="also write every value to this MCAP file (alone: no zenoh)")
    p.add_argument("--truth", help="write the ground truth (eigenvalues per test point) and the "
                                   "schedule flown to this JSON file")
    add_overwrite_argument(p)
    dev = p.add_argument_group("truth differs from prediction (override the schedule's truth)")
    dev.add_argument("--stiffness-scale", type=float, help="K -> s K")
    dev.add_argument("--mass-scale", type=float, help="M -> s M")
    dev.add_argument("--damping-scale", type=float, help="C -> s C")
    dev.add_argument("--added-damping", type=float, metavar="ZETA",
                     help="viscous damping ratio added to every in-vacuo mode")


@dataclass(frozen=True, slots=True)
class SourceConfig:
    """What ``flutterwatch simulate`` does (the command line, validated).

    Attributes
    ----------
    plan : model, schedule (with the truth deviation), channels, sensors, seed, block size
    keys : key expressions of the aircraft
    zenoh : the session, or None (only ``mcap_path``)
    speedup : pacing factor (1: real time), or None: as fast as possible
    start_ns : time of the first sample [ns], None: the wall clock at start
    wait_s : longest wait for subscribers before publishing [s]
    cache_samples : late-join cache per stream (0: plain publishers)
    mcap_path, truth_path : outputs (None: not written)
    model_path, schedule_path : the input files (recorded in the MCAP metadata)
    """

    plan: FlightPlan
    keys: Keys
    zenoh: ZenohConfig | None
    speedup: float | None = 1.0
    start_ns: int | None = None
    wait_s: float = 10.0
    cache_samples: int = 0
    mcap_path: str | None = None
    truth_path: str | None = None
    model_path: str = ""
    schedule_path: str = ""
    auth: Any = None  # flutterwatch.service.auth.MessageAuth: every published value signed

    def __post_init__(self) -> None:
        if self.zenoh is None and self.mcap_path is None:
            raise ConfigError("nothing to do: give a zenoh endpoint or --mcap")
        if self.speedup is not None and not (0 < self.speedup < 1e6):
            raise ConfigError(f"--speedup {self.speedup!r} must be > 0 (and < 1e6)")
        if not 0 <= self.wait_s <= 3600:
            raise ConfigError(f"--wait {self.wait_s!r} must be in 0..3600 s")
        if self.cache_samples < 0:
            raise ConfigError(f"--cache {self.cache_samples!r} must be >= 0")
        if self.start_ns is not None and not 0 <= self.start_ns < 1 << 62:
            raise ConfigError(f"--start-ns {self.start_ns!r} must be in [0, 2**62)")


def load_schedule(path: str) -> Any:
    """The schedule file as a :class:`flutterwatch.simulator.schedule.Schedule` (errors: ConfigError)."""
    from flutterwatch.predictor.jsonfile import read_json
    from flutterwatch.simulator.schedule import schedule_from_dict

    raw = read_json(path, "schedule file", ConfigError)
    try:
        return schedule_from_dict(raw)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def config_from_args(args: argparse.Namespace) -> SourceConfig:
    check_outputs([("--mcap", args.mcap), ("--truth", args.truth)], args.overwrite)
    check_not_inputs([("--mcap", args.mcap), ("--truth", args.truth)],
                     [args.model, args.schedule, args.zenoh_config])
    from flutterwatch.commands._common import zenoh_config
    from flutterwatch.predictor.model import load_model
    from flutterwatch.service import wire
    from flutterwatch.service.sources.simulator import FlightPlan, parse_sensors
    from flutterwatch.simulator.schedule import TruthDeviation
    from flutterwatch.simulator.sensors import SensorConfig

    model = load_model(args.model)
    schedule = load_schedule(args.schedule)
    over = {k: v for k, v in (("stiffness_scale", args.stiffness_scale),
                              ("mass_scale", args.mass_scale),
                              ("damping_scale", args.damping_scale),
                              ("added_damping_ratio", args.added_damping)) if v is not None}
    if over:
        fields = {f: getattr(schedule.truth, f) for f in
                  ("stiffness_scale", "mass_scale", "damping_scale", "added_damping_ratio")}
        schedule = replace(schedule, truth=TruthDeviation(**{**fields, **over}))
    sensors = SensorConfig(fs_hz=args.rate, noise_percent_rms=args.noise)
    block = args.block if args.block is not None else max(1, round(args.rate / 8))
    chans = parse_sensors(args.sensors, model, QUANTITIES[args.quantity])
    plan = FlightPlan(model, schedule, chans, sensors, seed=args.seed, block_size=block,
                      stationary_start=not args.start_at_rest)
    zcfg: ZenohConfig | None = None
    if args.mode == "client" or args.listen or args.connect or not args.mcap:
        zcfg = zenoh_config(args.mode, args.connect, args.listen, default="connect",
                        base_file=args.zenoh_config)
    return SourceConfig(
        plan, wire.Keys(args.prefix, args.aircraft), zcfg,
        speedup=None if args.as_fast_as_possible else args.speedup, start_ns=args.start_ns,
        wait_s=args.wait, cache_samples=args.cache, mcap_path=args.mcap,
        truth_path=args.truth, model_path=args.model, schedule_path=args.schedule,
        auth=load_auth(args.auth_key))


@dataclass(frozen=True, slots=True)
class SourceResult:
    """How a run ended: ``complete`` (the whole schedule was sent), values per stream, the
    run id, and the largest lateness of a paced value behind its due time [s]."""

    complete: bool
    run_id: str
    counts: dict[str, int]
    max_late_s: float
    wall_s: float


class _Outputs:
    """The zenoh publishers and the MCAP file; each value is encoded once for both."""

    def __init__(self, config: SourceConfig, run_id: str, truth: dict[str, Any]) -> None:
        from flutterwatch.service import wire

        self.keys = config.keys
        self.session: Any = None
        self.pubs: dict[str, Any] = {}
        self.mcap: Any = None
        self.subscribed = False  # a plain publisher had a subscriber at some point
        types: dict[wire.Stream, type] = {"accel": wire.AccelBlock, "flight": wire.FlightState, "status": wire.StatusMsg}
        try:
            if config.zenoh is not None:
                from flutterwatch.service.transport import Publisher, open_session

                self.session = open_session(config.zenoh)
                for stream, t in types.items():
                    self.pubs[stream] = Publisher(self.session, config.keys.key(stream), t,
                                                  cache_samples=config.cache_samples,
                                                  auth=config.auth)
            if config.mcap_path is not None:
                from flutterwatch.service.recording.writer import SessionWriter

                p = config.plan
                meta = {"flutterwatch.source": {
                    "run_id": run_id, "command": "simulate", "model_file": config.model_path,
                    "schedule_file": config.schedule_path, "model": p.model.name,
                    "seed": str(p.seed), "fs_hz": repr(p.sensors.fs_hz),
                    "block_size": str(p.block_size),
                    "channels": ",".join(c.name for c in p.channels),
                    "noise_percent_rms": repr(p.sensors.noise_percent_rms),
                    "prefix": config.keys.prefix, "aircraft": config.keys.aircraft}}
                att = {"truth.json": ("application/json", json.dumps(truth).encode())}
                self.mcap = SessionWriter(config.mcap_path, metadata=meta, attachments=att)
        except BaseException:
            self.close()
            raise

    def wait_matching(self, timeout_s: float) -> bool:
        """Wait (up to ``timeout_s`` in all) until every plain publisher has a subscriber."""
        deadline = time.monotonic() + timeout_s
        ok = True
        for pub in self.pubs.values():
            if not pub.advanced:
                ok = pub.wait_matching(max(0.0, deadline - time.monotonic())) and ok
        return ok

    def send(self, stream: Stream, value: Any, log_time_ns: int) -> None:
        from flutterwatch.service import wire
        from flutterwatch.service.recording.writer import publish_time_of

        data = wire.encode(value)
        if self.pubs:
            pub = self.pubs[stream]
            pub.put_encoded(data)
            if not self.subscribed and stream == "flight" and not pub.advanced:
                self.subscribed = pub.wait_matching(0.0)
        if self.mcap is not None:
            self.mcap.write_encoded(self.keys.key(stream), wire.schema_name(value), data,
                                    log_time_ns, publish_time_of(value))

    def close(self) -> None:
        """Close publishers, the session and the MCAP file (each even if another fails)."""
        try:
            for pub in self.pubs.values():
                pub.close()
            if self.session is not None:
                self.session.close()
        finally:
            if self.mcap is not None:
                self.mcap.close()


def _unstable_points(truth: dict[str, Any]) -> list[str]:
    out = []
    for t in truth["truth"]:
        bad = [m for m in t["modes"] if m["damping_ratio"] < 0]
        if bad or any(r > 0 for r in t["real_poles"]):
            what = (f"damping ratio {min(m['damping_ratio'] for m in bad):.4f}" if bad
                    else "a real pole > 0 (divergence)")
            out.append(f"{t['name']} ({t['airspeed']:g}): {what}")
    return out


def main(config: SourceConfig, stop: threading.Event | None = None,
         out: TextIO | None = None) -> SourceResult:
    """Run the source until the schedule ends or ``stop`` is set (see the module docstring)."""
    from threadpoolctl import threadpool_limits

    # multi-threaded OpenBLAS on these small matrices is many times slower on a loaded machine
    with threadpool_limits(limits=1, user_api="blas"):
        return _main(config, stop if stop is not None else threading.Event(),
                     out if out is not None else sys.stdout)


def _main(config: SourceConfig, stop: threading.Event, out: TextIO) -> SourceResult:
    import numpy as np

    from flutterwatch.service import wire
    from flutterwatch.service.sources.simulator import SimulatedFlight

    def say(line: str) -> None:
        print(f"flutterwatch simulate: {line}", file=out, flush=True)

    plan = config.plan
    truth = plan.truth_document()
    unstable = _unstable_points(truth)
    first = plan.schedule.point_names()[0]
    if (plan.stationary_start and plan.schedule.turbulence is not None and unstable
            and unstable[0].startswith(f"{first} (")):
        raise ConfigError(f"the first test point {unstable[0]} is unstable: there is no "
                          "stationary turbulence response to start from; use --start-at-rest")
    for line in unstable:
        say(f"warning: test point {line}: the simulated aircraft is unstable there, its "
            "response to any disturbance grows exponentially")
    if config.truth_path is not None:
        try:
            Path(config.truth_path).write_text(json.dumps(truth, indent=1) + "\n")
        except OSError as exc:
            raise ConfigError(f"cannot write truth file {config.truth_path}: "
                              f"{exc.strerror}") from None
    run_id = wire.new_run_id()
    outputs = _Outputs(config, run_id, truth)
    complete = False
    reason = "interrupted"
    max_late = 0.0
    counts: dict[str, int] = {}
    t_start = time.monotonic()
    flight: SimulatedFlight | None = None
    t0 = last_due = 0
    stack = contextlib.ExitStack()
    try:
        targets = []
        if config.zenoh is not None:
            targets.append(f"zenoh {config.keys.all} ({config.zenoh.mode}, "
                           f"listen={list(config.zenoh.listen)}, "
                           f"connect={list(config.zenoh.connect)})")
            if config.wait_s > 0 and not outputs.wait_matching(config.wait_s):
                say(f"no subscriber after {config.wait_s:g} s; publishing anyway")
        if config.mcap_path is not None:
            targets.append(f"MCAP {config.mcap_path}")
        pace = "as fast as possible" if config.speedup is None else f"{config.speedup:g}x real time"
        say(f"run {run_id}: {plan.model.name}, {len(plan.schedule.points)} test points, "
            f"{plan.duration_s:g} s of flight, {len(plan.channels)} channels at "
            f"{plan.sensors.fs_hz:g} Hz in blocks of {plan.block_size}, {pace} -> "
            + "; ".join(targets))
        # the sample clock: first sample at t0 (wall time at start unless given), and the
        # monotonic instant it corresponds to; value k is due at start + due_k / speedup
        # an unstable point overflows float32 in the sensor chain: reported once, below
        stack.enter_context(np.errstate(over="ignore", invalid="ignore"))
        flight = SimulatedFlight(plan, run_id, 0)
        flight.prime()  # start-up work before the clock starts: the first block is not late
        start_mono = time.monotonic_ns()
        t0 = config.start_ns if config.start_ns is not None else time.time_ns()
        flight.t0_ns = t0
        last_tp = ""
        for item in flight:
            if config.speedup is not None:
                due = start_mono + round(item.due_ns / config.speedup)
                while (rest := due - time.monotonic_ns()) > 0 and not stop.is_set():
                    stop.wait(rest * 1e-9)
                max_late = max(max_late, (time.monotonic_ns() - due) * 1e-9)
            if stop.is_set():
                break
            outputs.send(item.stream, item.value, t0 + item.due_ns)
            last_due = item.due_ns
            fs = item.value
            if isinstance(fs, wire.FlightState):
                if fs.test_point_id and fs.test_point_id != last_tp:
                    p = plan.schedule.points[item.point] if item.steady else None
                    dwell = f", dwell {p.dwell_s:g} s" if p is not None else ""
                    say(f"[{(fs.time_ns - t0) * 1e-9:8.1f} s] {fs.test_point_id}: "
                        f"TAS {fs.airspeed_true_m_s:.1f} m/s, EAS {fs.airspeed_eas_m_s:.1f} m/s, "
                        f"Mach {fs.mach:.3f}, {fs.density_kg_m3:.4f} kg/m^3{dwell} "
                        f"(wall {time.monotonic() - t_start:.1f} s)")
                last_tp = fs.test_point_id
        else:
            complete = True
            reason = "end of schedule"
    except BaseException as exc:
        reason = f"error: {type(exc).__name__}: {exc}"[:200]
        raise
    finally:
        try:
            if flight is not None:
                end_ns = t0 + last_due if complete else time.time_ns()
                eos = flight.end_of_stream(end_ns, complete=complete, reason=reason)
                outputs.send("status", eos, max(end_ns, t0 + last_due))
                counts = dict(flight.counts)
                if outputs.pubs:
                    time.sleep(LINGER_S)
        finally:
            stack.close()
            outputs.close()
    wall = time.monotonic() - t_start
    sim_s = (flight.samples if flight is not None else 0) / plan.sensors.fs_hz
    say(f"run {run_id}: {'done' if complete else 'stopped'}: {counts.get('accel', 0)} accel "
        f"blocks, {counts.get('flight', 0)} flight states, {sim_s:.1f} s of flight in "
        f"{wall:.1f} s ({sim_s / max(wall, 1e-9):.1f}x real time)"
        + (f", at most {max_late * 1e3:.1f} ms late" if config.speedup is not None else "")
        + ("; end-of-stream sent" if counts.get("status") else ""))
    plain = [pub for pub in outputs.pubs.values() if not pub.advanced]
    if plain and not outputs.subscribed and counts.get("flight", 0):
        print(f"flutterwatch simulate: warning: nobody subscribed to {config.keys.all}: "
              f"the {counts.get('accel', 0)} accel blocks went to no one", file=sys.stderr,
              flush=True)
    return SourceResult(complete, run_id, counts, max_late, wall)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    stop = threading.Event()
    old: dict[int, Any] = {}

    def on_signal(signum: int, frame: object) -> None:
        stop.set()  # finish cleanly: end-of-stream, publishers closed, MCAP finished
        for s, h in old.items():  # a second Ctrl-C interrupts at once
            signal.signal(s, h)

    if threading.current_thread() is threading.main_thread():
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = main(config, stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0 if result.complete else 130
