"""Wire, zenoh and MCAP figures: encode/decode rate, loopback blocks/s and latency, MCAP write rate.

usage: python bench/bench_wire.py [--blocks N] [--samples 64] [--channels 10]
Prints figures; never run by pytest. zenoh runs in two processes on 127.0.0.1 (a free port).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flutterwatch.service import transport, wire
from flutterwatch.service.recording.writer import SessionWriter
from flutterwatch.service.sources.zenoh_source import ZenohSource

CHILD = r"""
import sys, time, numpy as np
from flutterwatch.service import transport, wire
ep, count, n, c, paced = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5] == "1"
keys = wire.Keys("fwbench", "b")
with transport.open_session(transport.ZenohConfig(connect=(ep,))) as s:
    pub = transport.Publisher(s, keys.accel, wire.AccelBlock)
    assert pub.wait_matching(10.0)
    rid = wire.new_run_id()
    x = np.random.default_rng(0).standard_normal((n, c)).astype(np.float32)
    names = tuple(f"c{i}" for i in range(c))
    for seq in range(count):
        # t0_ns carries the send time so the receiver measures latency (same host clock)
        pub.put(wire.AccelBlock(rid, seq, time.time_ns(), 512.0, names, ("m/s^2",) * c, x))
        if paced:
            time.sleep(0.002)
    time.sleep(0.5)
"""


def rate(fn, n):
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t)


def free_endpoint():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def zenoh_run(count, n, c, paced):
    ep = free_endpoint()
    keys = wire.Keys("fwbench", "b")
    lat = []
    with transport.open_session(transport.ZenohConfig(listen=(ep,))) as s:
        with ZenohSource(s, keys, ("accel",), maxsize=8192, on_full="block") as src:
            child = subprocess.Popen(
                [
                    sys.executable,
                    "-c",
                    CHILD,
                    ep,
                    str(count),
                    str(n),
                    str(c),
                    "1" if paced else "0",
                ],
                cwd=ROOT,
                env={**os.environ, "PYTHONPATH": str(ROOT)},
            )
            got = 0
            t_first = None
            while got < count:
                r = src.get(timeout=30)
                if r is None:
                    break
                t_first = t_first or time.perf_counter()
                lat.append(r.log_time_ns - r.value.t0_ns)
                got += 1
            elapsed = time.perf_counter() - (t_first or time.perf_counter())
            child.wait(timeout=60)
            stats = src.stats()
    lat_us = np.array(lat) / 1e3
    return got, elapsed, lat_us, stats


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--blocks", type=int, default=20000)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--channels", type=int, default=10)
    a = ap.parse_args()
    n, c = a.samples, a.channels
    cpu = next(
        (
            ln.split(":", 1)[1].strip()
            for ln in open("/proc/cpuinfo")
            if ln.startswith("model name")
        ),
        "?",
    )
    print(f"machine: {os.cpu_count()} cores, {cpu}; block {n} x {c} float32")

    x = np.random.default_rng(0).standard_normal((n, c)).astype(np.float32)
    names = tuple(f"c{i}" for i in range(c))
    b = wire.AccelBlock("run", 1, 0, 512.0, names, ("m/s^2",) * c, x)
    data = wire.encode(b)
    f = wire.FlightState("run", 1, 0, 100.0, 100.0, 1.225, 0.3, 0.0, "TP1")
    fd = wire.encode(f)
    print(f"AccelBlock: {len(data)} bytes encoded")
    k = 20000
    print(
        "  construct+validate  "
        f"{rate(lambda: wire.AccelBlock('run', 1, 0, 512.0, names, ('m/s^2',) * c, x), k):10.0f} /s"
    )
    print(f"  encode              {rate(lambda: wire.encode(b), k):10.0f} /s")
    print(f"  decode+validate     {rate(lambda: wire.decode_accel(data), k):10.0f} /s")
    print(
        f"FlightState: encode {rate(lambda: wire.encode(f), k):.0f} /s, "
        f"decode {rate(lambda: wire.decode_flight(fd), k):.0f} /s"
    )

    got, el, lat, st = zenoh_run(a.blocks, n, c, paced=False)
    print(
        f"zenoh loopback, 2 processes, unpaced BLOCK: {got}/{a.blocks} blocks in {el:.2f} s = "
        f"{got / el:.0f} blocks/s ({got * n / el:.0f} samples/s per channel); gaps "
        f"{st.sequence['accel'].gaps}, drops {sum(st.queue_drops.values())}; latency under load "
        f"p50 {np.percentile(lat, 50):.0f} us p99 {np.percentile(lat, 99):.0f} us"
    )
    got, el, lat, st = zenoh_run(2000, n, c, paced=True)
    print(
        f"zenoh loopback, paced 2 ms: {got}/2000 blocks; latency publish->dequeue "
        f"p50 {np.percentile(lat, 50):.0f} us p99 {np.percentile(lat, 99):.0f} us"
    )

    keys = wire.Keys("fwbench", "b")
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "b.mcap"
        m = a.blocks
        # distinct, noise-like blocks (a repeated block would compress to nothing)
        rng = np.random.default_rng(1)
        pool = [
            wire.encode(
                wire.AccelBlock(
                    "run",
                    i,
                    0,
                    512.0,
                    names,
                    ("m/s^2",) * c,
                    rng.standard_normal((n, c)).astype(np.float32),
                )
            )
            for i in range(256)
        ]
        t = time.perf_counter()
        with SessionWriter(path) as sink:
            for i in range(m):
                sink.write_encoded(keys.accel, wire.schema_name(b), pool[i % 256], 10**9 + i, i)
        el = time.perf_counter() - t
        size = path.stat().st_size
        print(
            f"MCAP write (zstd, 1 MiB chunks, pre-encoded): {m / el:.0f} msgs/s, "
            f"{m * len(data) / el / 1e6:.1f} MB/s raw, file {size / m:.0f} B/msg "
            f"({size / (m * len(data)):.2f} of raw: white-noise float32 compresses little)"
        )
        from flutterwatch.service.recording.reader import read_session

        t = time.perf_counter()
        r = read_session(path)
        cnt = sum(1 for _ in r.values())
        el = time.perf_counter() - t
        print(f"MCAP read+decode: {cnt / el:.0f} msgs/s ({cnt * n / el:.0f} samples/s per channel)")


if __name__ == "__main__":
    main()
