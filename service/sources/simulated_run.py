"""The simulated flight test as a live source: pace a :class:`SimulatedFlight` onto zenoh
publishers (BLOCK congestion control) and/or straight into an MCAP session (``docs/source.md``).

``flutterwatch simulate`` parses its command line into a :class:`SourceConfig` and calls
:func:`run_source`; pacing is the shared :class:`~flutterwatch.service.sources.pacing.Pacer`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flutterwatch.service.errors import ConfigError
from flutterwatch.service.sources.pacing import Pacer

if TYPE_CHECKING:
    from flutterwatch.service.sources.simulator import FlightPlan
    from flutterwatch.service.transport import ZenohConfig
    from flutterwatch.service.wire import Keys, Stream

log = logging.getLogger(__name__)
LINGER_S = 0.3  # after the last value, before the session closes: lets zenoh flush its queues
#: a finished run waits at most this long for the monitors to take in its last values [s]
DRAIN_TIMEOUT_S = 120.0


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
        types: dict[wire.Stream, type] = {
            "accel": wire.AccelBlock,
            "flight": wire.FlightState,
            "status": wire.StatusMsg,
        }
        try:
            if config.zenoh is not None:
                from flutterwatch.service.transport import Publisher, open_session

                self.session = open_session(config.zenoh)
                for stream, t in types.items():
                    self.pubs[stream] = Publisher(
                        self.session,
                        config.keys.key(stream),
                        t,
                        cache_samples=config.cache_samples,
                        auth=config.auth,
                    )
            if config.mcap_path is not None:
                from flutterwatch.service.recording.writer import SessionWriter

                p = config.plan
                meta = {
                    "flutterwatch.source": {
                        "run_id": run_id,
                        "command": "simulate",
                        "model_file": config.model_path,
                        "schedule_file": config.schedule_path,
                        "model": p.model.name,
                        "seed": str(p.seed),
                        "fs_hz": repr(p.sensors.fs_hz),
                        "block_size": str(p.block_size),
                        "channels": ",".join(c.name for c in p.channels),
                        "noise_percent_rms": repr(p.sensors.noise_percent_rms),
                        "prefix": config.keys.prefix,
                        "aircraft": config.keys.aircraft,
                    }
                }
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

    def drain(self, counts: dict[str, int], eos: Any, say: Callable[[str], None]) -> None:
        """Before the session closes: wait until the monitors answering the status query have
        taken in the last values (``transport.wait_delivered``, at most ``DRAIN_TIMEOUT_S``),
        then ``LINGER_S`` more. zenoh's queues may still hold them when a put returns."""
        from flutterwatch.service.transport import wait_delivered

        last = {s: (eos.run_id, n - 1) for s, n in counts.items() if s in ("accel", "flight") and n}
        last["status"] = (eos.run_id, eos.seq)
        got = wait_delivered(self.session, self.keys.status, last, DRAIN_TIMEOUT_S)
        if got == "timeout":
            say(
                f"warning: a monitor had not received the last values {DRAIN_TIMEOUT_S:g} s "
                "after the end (closing anyway)"
            )
        time.sleep(LINGER_S)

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
            self.mcap.write_encoded(
                self.keys.key(stream),
                wire.schema_name(value),
                data,
                log_time_ns,
                publish_time_of(value),
            )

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
            what = (
                f"damping ratio {min(m['damping_ratio'] for m in bad):.4f}"
                if bad
                else "a real pole > 0 (divergence)"
            )
            out.append(f"{t['name']} ({t['airspeed']:g}): {what}")
    return out


def run_source(config: SourceConfig, stop: threading.Event | None = None) -> SourceResult:
    """Run the source until the schedule ends or ``stop`` is set (see the module docstring)."""
    from threadpoolctl import threadpool_limits

    # multi-threaded OpenBLAS on these small matrices is many times slower on a loaded machine
    with threadpool_limits(limits=1, user_api="blas"):
        return _main(config, stop if stop is not None else threading.Event())


def _main(config: SourceConfig, stop: threading.Event) -> SourceResult:
    import numpy as np

    from flutterwatch.service import wire
    from flutterwatch.service.sources.simulator import SimulatedFlight

    def say(line: str) -> None:
        if line.startswith("warning: "):
            log.warning(line.removeprefix("warning: "))
        else:
            log.info(line)

    plan = config.plan
    truth = plan.truth_document()
    unstable = _unstable_points(truth)
    first = plan.schedule.point_names()[0]
    if (
        plan.stationary_start
        and plan.schedule.turbulence is not None
        and unstable
        and unstable[0].startswith(f"{first} (")
    ):
        raise ConfigError(
            f"the first test point {unstable[0]} is unstable: there is no "
            "stationary turbulence response to start from; use --start-at-rest"
        )
    for line in unstable:
        say(
            f"warning: test point {line}: the simulated aircraft is unstable there, its "
            "response to any disturbance grows exponentially"
        )
    if config.truth_path is not None:
        try:
            Path(config.truth_path).write_text(json.dumps(truth, indent=1) + "\n")
        except OSError as exc:
            raise ConfigError(
                f"cannot write truth file {config.truth_path}: {exc.strerror}"
            ) from None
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
            targets.append(
                f"zenoh {config.keys.all} ({config.zenoh.mode}, "
                f"listen={list(config.zenoh.listen)}, "
                f"connect={list(config.zenoh.connect)})"
            )
            if config.wait_s > 0 and not outputs.wait_matching(config.wait_s):
                say(f"no subscriber after {config.wait_s:g} s; publishing anyway")
        if config.mcap_path is not None:
            targets.append(f"MCAP {config.mcap_path}")
        pace = "as fast as possible" if config.speedup is None else f"{config.speedup:g}x real time"
        say(
            f"run {run_id}: {plan.model.name}, {len(plan.schedule.points)} test points, "
            f"{plan.duration_s:g} s of flight, {len(plan.channels)} channels at "
            f"{plan.sensors.fs_hz:g} Hz in blocks of {plan.block_size}, {pace} -> "
            + "; ".join(targets)
        )
        # the sample clock: first sample at t0 (wall time at start unless given), and the
        # monotonic instant it corresponds to; value k is due at start + due_k / speedup
        # an unstable point overflows float32 in the sensor chain: reported once, below
        stack.enter_context(np.errstate(over="ignore", invalid="ignore"))
        flight = SimulatedFlight(plan, run_id, 0)
        flight.prime()  # start-up work before the clock starts: the first block is not late
        t0 = config.start_ns if config.start_ns is not None else time.time_ns()
        flight.t0_ns = t0
        last_tp = ""
        paced = Pacer(flight, config.speedup, stamp=lambda o: o.due_ns, origin_ns=0, stop=stop)
        for item in paced:
            max_late = paced.max_late_s
            outputs.send(item.stream, item.value, t0 + item.due_ns)
            last_due = item.due_ns
            fs = item.value
            if isinstance(fs, wire.FlightState):
                if fs.test_point_id and fs.test_point_id != last_tp:
                    p = plan.schedule.points[item.point] if item.steady else None
                    dwell = f", dwell {p.dwell_s:g} s" if p is not None else ""
                    say(
                        f"[{(fs.time_ns - t0) * 1e-9:8.1f} s] {fs.test_point_id}: "
                        f"TAS {fs.airspeed_true_m_s:.1f} m/s, EAS {fs.airspeed_eas_m_s:.1f} m/s, "
                        f"Mach {fs.mach:.3f}, {fs.density_kg_m3:.4f} kg/m^3{dwell} "
                        f"(wall {time.monotonic() - t_start:.1f} s)"
                    )
                last_tp = fs.test_point_id
        if not paced.stopped:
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
                    outputs.drain(counts, eos, say)
        finally:
            stack.close()
            outputs.close()
    wall = time.monotonic() - t_start
    sim_s = (flight.samples if flight is not None else 0) / plan.sensors.fs_hz
    say(
        f"run {run_id}: {'done' if complete else 'stopped'}: {counts.get('accel', 0)} accel "
        f"blocks, {counts.get('flight', 0)} flight states, {sim_s:.1f} s of flight in "
        f"{wall:.1f} s ({sim_s / max(wall, 1e-9):.1f}x real time)"
        + (f", at most {max_late * 1e3:.1f} ms late" if config.speedup is not None else "")
        + ("; end-of-stream sent" if counts.get("status") else "")
    )
    plain = [pub for pub in outputs.pubs.values() if not pub.advanced]
    if plain and not outputs.subscribed and counts.get("flight", 0):
        log.warning(
            f"nobody subscribed to {config.keys.all}: the {counts.get('accel', 0)} accel "
            "blocks went to no one"
        )
    return SourceResult(complete, run_id, counts, max_late, wall)
