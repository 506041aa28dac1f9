"""Source throughput: simulated samples per second of `flutterwatch simulate`, unpaced.

usage: .venv/bin/python bench/bench_source.py [--seconds 300] [--repeat 3] [--no-zenoh]

Two aircraft, 10 acceleration channels at 512 Hz, blocks of 64 samples (the command's defaults:
oversample 4, 6th-order anti-alias filter, no noise), Dryden turbulence:

- the BAH wing (models/bah_wing.json, 30 + 2 states) flying docker/schedule.json (the compose
  demo: six points 600-1100 ft/s with log sweeps);
- a synthetic 40-mode model (bench/bench_predict.py ``synthetic(20, 40)``: 80 structural + 40
  lag + 2 gust states, 40 control points) at 40, 60, 80, 100 m/s with sweeps.

For each, the best of --repeat runs of --seconds of flight through four stages, cumulatively:
``values`` (simulation, SI conversion, validated wire values), ``encode`` (protobuf),
``mcap`` (written to a temporary MCAP file, zstd) and ``zenoh`` (published with BLOCK
congestion control to a subscriber in this process over 127.0.0.1). Single-threaded BLAS, as
the command runs. Prints figures; never run by pytest; the command must reach 50x real time for
the BAH wing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_predict import synthetic

from flutterwatch.predictor.model import load_model
from flutterwatch.service import wire
from flutterwatch.service.sources.simulator import FlightPlan, SimulatedFlight, parse_sensors
from flutterwatch.simulator.schedule import schedule_from_dict
from flutterwatch.simulator.sensors import SensorConfig

FS = 512.0
BLOCK = 64


def bah_plan() -> FlightPlan:
    model = load_model(ROOT / "models" / "bah_wing.json")
    sch = schedule_from_dict(json.loads((ROOT / "docker" / "schedule.json").read_text()))
    return FlightPlan(
        model, sch, parse_sensors("all", model), SensorConfig(fs_hz=FS), seed=1, block_size=BLOCK
    )


def synthetic_plan() -> FlightPlan:
    model = synthetic(20, 40)
    labels = model.labels
    picks = [labels[i] for i in np.linspace(0, len(labels) - 1, 10).round().astype(int)]
    tip = labels[-1]
    sch = schedule_from_dict(
        {
            "acceleration_s": 5.0,
            "turbulence": {"kind": "dryden", "sigma_w": 1.0, "scale_length": 530.0},
            "points": [
                {
                    "airspeed": v,
                    "dwell_s": 60.0,
                    "name": f"TP{k + 1}",
                    "excitation": {
                        "kind": "sweep",
                        "at": [tip],
                        "f0_hz": 1.0,
                        "f1_hz": 40.0,
                        "duration_s": 30.0,
                        "amplitude": 100.0,
                        "spacing": "log",
                    },
                }
                for k, v in enumerate((40.0, 60.0, 80.0, 100.0))
            ],
        }
    )
    # starts at rest: the stationary start (discrete Lyapunov solution at 2048 Hz) of this
    # 122-state system comes out indefinite by ~1e-8 relative, beyond covariance_factor's 1e-9
    return FlightPlan(
        model,
        sch,
        parse_sensors(",".join(picks), model),
        SensorConfig(fs_hz=FS),
        seed=1,
        block_size=BLOCK,
        stationary_start=False,
    )


class Sink:
    """The cumulative output stages of one run."""

    def __init__(self, stage: str, tmp: Path) -> None:
        self.stage = stage
        self.mcap = None
        self.session = None
        self.pubs: dict[str, object] = {}
        self.received = 0
        self._done = threading.Event()
        self._expect = -1
        if stage in ("mcap", "zenoh"):
            from flutterwatch.service.recording.writer import SessionWriter

            self.mcap = SessionWriter(tmp / "bench.mcap")
        if stage == "zenoh":
            from flutterwatch.service.transport import Publisher, ZenohConfig, open_session

            port = _free_port()
            ep = f"tcp/127.0.0.1:{port}"
            self.sub_session = open_session(ZenohConfig(listen=(ep,)))
            self.session = open_session(ZenohConfig(connect=(ep,)))
            keys = wire.Keys("bench", "source")
            self.keys = keys
            self.sub = self.sub_session.declare_subscriber(
                f"{keys.prefix}/{keys.aircraft}/*", self._on_sample
            )
            types = {"accel": wire.AccelBlock, "flight": wire.FlightState}
            self.pubs = {s: Publisher(self.session, keys.key(s), t) for s, t in types.items()}
            for p in self.pubs.values():
                p.wait_matching(10.0)  # type: ignore[attr-defined]

    def _on_sample(self, sample: object) -> None:
        self.received += 1
        if self.received == self._expect:
            self._done.set()

    def send(self, stream: str, value: object, log_ns: int) -> None:
        if self.stage == "values":
            return
        data = wire.encode(value)  # type: ignore[arg-type]
        if self.mcap is not None:
            self.mcap.write_encoded(
                f"bench/{stream}",
                wire.schema_name(value),
                data,  # type: ignore[arg-type]
                log_ns,
                log_ns,
            )
        if self.pubs:
            self.pubs[stream].put_encoded(data)  # type: ignore[attr-defined]

    def finish(self, sent: int) -> None:
        if self.pubs:
            self._expect = sent
            if self.received < sent:
                self._done.wait(30.0)
        if self.mcap is not None:
            self.mcap.close()
        if self.session is not None:
            for p in self.pubs.values():
                p.close()  # type: ignore[attr-defined]
            self.sub.undeclare()
            self.session.close()
            self.sub_session.close()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_once(plan: FlightPlan, seconds: float, stage: str, tmp: Path) -> tuple[float, int, int]:
    sink = Sink(stage, tmp)
    limit = int(seconds * FS)
    t = time.perf_counter()
    flight = SimulatedFlight(plan, wire.new_run_id(), 0)
    sent = 0
    for out in flight:
        sink.send(out.stream, out.value, out.due_ns)
        sent += 1
        if out.stream == "accel" and flight.samples >= limit:
            break
    sink.finish(sent)
    dt = time.perf_counter() - t
    if stage == "zenoh" and sink.received != sent:
        print(f"    zenoh: received {sink.received} of {sent} values")
    return dt, flight.samples, sent


def bench(name: str, plan: FlightPlan, seconds: float, repeat: int, stages: list[str]) -> None:
    a = plan.model
    seconds = min(seconds, plan.duration_s)
    print(
        f"{name}: {len(plan.channels)} channels at {FS:g} Hz, blocks of {BLOCK}, "
        f"{seconds:.0f} s of flight of {plan.duration_s:.0f} s ({a.name})"
    )
    with tempfile.TemporaryDirectory() as d:
        for stage in stages:
            best, samples, sent = np.inf, 0, 0
            for _ in range(repeat):
                dt, samples, sent = run_once(plan, seconds, stage, Path(d))
                best = min(best, dt)
            print(
                f"  {stage:<7} {best:7.2f} s: {samples / best:12,.0f} samples/s, "
                f"{samples * len(plan.channels) / best:13,.0f} channel samples/s, "
                f"{sent / best:9,.0f} messages/s, {samples / FS / best:7.1f}x real time"
            )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=300.0, help="flight seconds per run")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--no-zenoh", action="store_true", help="skip the zenoh stage")
    a = p.parse_args(argv)
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    cpu = next(
        (ln.split(":", 1)[1].strip() for ln in text.splitlines() if ln.startswith("model name")),
        platform.processor(),
    )
    print(
        f"nproc {os.cpu_count()}, CPU {cpu}, load average {os.getloadavg()[0]:.2f}, "
        f"numpy {np.__version__}"
    )
    stages = ["values", "encode", "mcap"] + ([] if a.no_zenoh else ["zenoh"])
    with threadpool_limits(limits=1, user_api="blas"):
        bench("BAH wing", bah_plan(), a.seconds, a.repeat, stages)
        bench("synthetic 40-mode", synthetic_plan(), a.seconds, a.repeat, stages)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
