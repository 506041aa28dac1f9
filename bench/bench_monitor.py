"""Monitor benchmarks: CPU per channel, largest channels x rate, RSS over a long session, latency.

usage: python bench/bench_monitor.py [--long-s 7200] [--skip-latency]

1. CPU per channel at 512 Hz: the pipeline in-process (no zenoh) on a synthetic two-mode record,
   test points of 90 s and 30-s windows every 15 s, for 10, 32 and 64 channels.
2. Largest channel count x rate: the same at 2 kHz (and 1 kHz) -- the pipeline sustains a rate
   when it runs faster than real time (zenoh's own cost at these rates is measured in
   docs/wire.md: ~175k frames/s lossless on loopback, far above 2 kHz / 64-sample blocks).
3. RSS over a long simulated session (10 channels, 512 Hz, ``--long-s`` of data as fast as
   possible), sampled every 10 min of data: flat after the first window means bounded buffers.
4. End-to-end latency publish -> estimate over zenoh on loopback: `flutterwatch monitor` and
   the test publisher in their own processes at the nominal rate; the time from the publication of
   the last block of a window (its data time: the publisher stamps data with its wall clock) to
   the arrival of the estimate that includes it.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flutterwatch.service import wire
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import config_from_dict
from flutterwatch.service.pipeline import Pipeline
from flutterwatch.service.sources.sequence import SeqCheck
from flutterwatch.service.stream import Received

# the defaults (no identification band; no loci here: the octave sub-bands from 0.5 Hz)
CONFIG = {
    "segment": {"window_length_s": 30.0, "window_hop_s": 15.0},
    "monitor": {"window_alarm_level": "off"},
}


def record(n_ch: int, fs: float, seconds: float, seed: int = 0) -> np.ndarray:
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    out = np.zeros((n, n_ch), np.float32)
    for f, z in ((5.0, 0.02), (13.0, 0.03)):
        w = 2 * np.pi * f
        r, th = np.exp(-z * w / fs), w * np.sqrt(1 - z * z) / fs
        q = lfilter([1.0], [1.0, -2 * r * np.cos(th), r * r], rng.standard_normal(n))
        out += (q / q.std())[:, None].astype(np.float32) * rng.standard_normal(n_ch).astype(
            np.float32
        )
    return out + np.float32(0.05) * rng.standard_normal(out.shape).astype(np.float32)


def messages(n_ch: int, fs: float, seconds: float, block: int = 64, loop_s: float = 60.0):
    """Blocks of a looped record, a flight state per block, 90-s test points."""
    base = record(n_ch, fs, min(seconds, loop_s))
    names = tuple(f"ch{i}" for i in range(n_ch))
    units = ("m/s^2",) * n_ch
    n_blocks = int(seconds * fs) // block
    per = len(base) // block
    for k in range(n_blocks):
        t = round(k * block * 1e9 / fs)
        tp = int(t // 100e9)
        label = f"TP{tp + 1}" if t % 100e9 < 90e9 else ""
        yield Received(
            "flight",
            "f",
            wire.FlightState("r", k, t, 100.0, 100.0, 1.225, 0.3, 0.0, label),
            0,
            b"",
            SeqCheck("ok"),
        )
        j = k % per
        yield Received(
            "accel",
            "a",
            wire.AccelBlock("r", k, t, fs, names, units, base[j * block : (j + 1) * block]),
            0,
            b"",
            SeqCheck("ok"),
        )


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def throughput(n_ch: int, fs: float, seconds: float) -> float:
    """Real-time factor of the pipeline alone (data seconds per CPU second)."""
    msgs = list(messages(n_ch, fs, seconds))
    p = Pipeline(config_from_dict(CONFIG), clock=VirtualClock())
    c0 = time.process_time()
    for r in msgs:
        p.process(r)
    p.finish()
    return seconds / (time.process_time() - c0)


def long_session(seconds: float) -> list[tuple[float, float]]:
    p = Pipeline(config_from_dict(CONFIG), clock=VirtualClock())
    out = []
    next_sample = 0.0
    t0 = time.perf_counter()
    for r in messages(10, 512.0, seconds):
        p.process(r)
        if r.stream == "accel" and r.value.t0_ns * 1e-9 >= next_sample:
            out.append((next_sample, rss_mib()))
            next_sample += 600.0
    p.finish()
    print(f"  ({seconds:.0f} s of data in {time.perf_counter() - t0:.0f} s wall)")
    return out


def latency() -> list[float]:
    """Seconds from the last block of a window to its estimate, over zenoh."""
    import json
    import socket
    import subprocess
    import tempfile

    from flutterwatch.service import transport

    root = Path(__file__).resolve().parents[1]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tmp = Path(tempfile.mkdtemp())
    sys.path.insert(0, str(root))
    from tests.service.simfeed import write_bah_loci

    loci = write_bah_loci(tmp / "loci.json")
    cfg = tmp / "c.json"
    cfg.write_text(
        json.dumps(
            {
                "identify": {"block_duration_s": 0.5},
                "segment": {"window_length_s": 4.0, "window_hop_s": 1.0},
                "monitor": {"window_alarm_level": "off"},
            }
        )
    )
    env = {**os.environ, "PYTHONPATH": str(root)}
    mon = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flutterwatch.cli",
            "monitor",
            "--loci",
            str(loci),
            "--aircraft",
            "bench",
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--alarm-config",
            str(cfg),
            "--no-history",
        ],
        stdout=subprocess.DEVNULL,
        env=env,
    )
    time.sleep(3)
    got: list[float] = []
    keys = wire.Keys("flutterwatch", "bench")
    with transport.open_session(transport.ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",))) as s:

        def on(sample) -> None:
            e = wire.decode_estimate(sample.payload.to_bytes())
            if e.window == "sliding":
                got.append(time.time_ns() * 1e-9 - e.window_end_ns * 1e-9)

        sub = s.declare_subscriber(keys.estimate, on)
        pub = subprocess.Popen(
            [
                sys.executable,
                str(root / "tests/service/sim_publisher.py"),
                "--endpoint",
                f"tcp/127.0.0.1:{port}",
                "--aircraft",
                "bench",
                "--synthetic",
                "20",
                "--eos",
            ],
            stdout=subprocess.DEVNULL,
            env=env,
        )
        pub.wait(timeout=120)
        mon.wait(timeout=60)
        sub.undeclare()
    return got


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--long-s", type=float, default=7200.0)
    ap.add_argument("--skip-latency", action="store_true")
    a = ap.parse_args()
    cpu = next(
        (
            ln.split(":", 1)[1].strip()
            for ln in Path("/proc/cpuinfo").read_text().splitlines()
            if ln.startswith("model name")
        ),
        "?",
    )
    print(f"nproc {os.cpu_count()}, {cpu}")
    print("1. CPU per channel at 512 Hz (pipeline alone, 300 s of data)")
    for n_ch in (10, 32, 64):
        x = throughput(n_ch, 512.0, 300.0)
        print(
            f"   {n_ch:3d} ch: {x:6.1f}x real time = {100 / x:5.2f} % of a core, "
            f"{100 / x / n_ch:.3f} % per channel"
        )
    print("2. higher rates (300 s of data)")
    for n_ch, fs in ((64, 1000.0), (64, 2000.0)):
        x = throughput(n_ch, fs, 300.0)
        print(
            f"   {n_ch} ch x {fs:.0f} Hz: {x:5.1f}x real time "
            f"({'sustained' if x > 1 else 'NOT sustained'})"
        )
    print(f"3. RSS over {a.long_s:.0f} s of data (10 ch, 512 Hz)")
    for t, m in long_session(a.long_s):
        print(f"   t = {t / 60:5.0f} min: RSS {m:7.1f} MiB")
    print(f"   ru_maxrss {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.1f} MiB")
    if not a.skip_latency:
        lat = np.array(latency())
        if lat.size:
            print(
                f"4. latency last block -> estimate over zenoh (4-s windows, {lat.size} "
                f"estimates): median {1e3 * np.median(lat):.0f} ms, max {1e3 * lat.max():.0f} ms"
            )


if __name__ == "__main__":
    main()
