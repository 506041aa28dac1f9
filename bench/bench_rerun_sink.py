"""RerunWriter throughput: log_accel per block (64 samples x 8/64 channels) and the other calls, to a .rrd."""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flutterwatch.service.overlay.writer import RerunWriter
from flutterwatch.service.wire import AccelBlock, AlarmMsg, EstimateMsg, FlightState, ModeMsg

T0 = 1_700_000_000 * 10**9


def _cpu() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "?"


def main() -> None:
    print(f"nproc {os.cpu_count()}, {_cpu()}")
    with tempfile.TemporaryDirectory() as d:
        for n_ch, fs in ((8, 512.0), (64, 2048.0)):
            sink = RerunWriter(rrd_path=f"{d}/b{n_ch}.rrd", time_origin_ns=T0)
            rng = np.random.default_rng(0)
            ch = tuple(f"c{i}" for i in range(n_ch))
            blocks = [
                AccelBlock(
                    "r",
                    i,
                    T0 + round(i * 64 * 1e9 / fs),
                    fs,
                    ch,
                    ("m/s^2",) * n_ch,
                    rng.standard_normal((64, n_ch)).astype(np.float32),
                )
                for i in range(500)
            ]
            t = time.perf_counter()
            for b in blocks:
                sink.log_accel(b)
            dt = (time.perf_counter() - t) / len(blocks)
            sink.close()
            rate = fs / 64
            print(
                f"log_accel 64 x {n_ch:2d}: {dt * 1e3:.3f} ms/block; at {fs:g} Hz ({rate:g} blocks/s) "
                f"{100 * dt * rate:.1f} % of one core"
            )
        sink = RerunWriter(rrd_path=f"{d}/o.rrd", time_origin_ns=T0)
        est = EstimateMsg(
            "m",
            0,
            T0,
            "TP",
            200.0,
            "test_point",
            T0 - 10**9,
            T0,
            tuple(ModeMsg(2.0 + i, 0.01, 0.02, 0.002, predicted_mode=i + 1) for i in range(6)),
        )
        fsm = FlightState("r", 0, T0, 200.0, 200.0, 1.225, 0.6, 0.0)
        alarm = AlarmMsg("m", 0, T0, "caution", "trend", 2, 200.0, "x")
        f = np.linspace(0, 64, 257)
        psd = rng.random((257, 8))
        o = np.repeat(np.arange(2, 62, 2), 10)
        for name, call in (
            ("log_flight", lambda: sink.log_flight(fsm)),
            ("log_estimate (6 modes)", lambda: sink.log_estimate(est)),
            ("log_alarm", lambda: sink.log_alarm(alarm)),
            (
                "log_status (4 counters)",
                lambda: sink.log_status(T0, {"a": 1, "b": 2, "c": 3, "d": 4}),
            ),
            ("log_spectrum (257 x 8)", lambda: sink.log_spectrum(T0, f, psd, tuple("abcdefgh"))),
            (
                "log_stabilisation (300 poles)",
                lambda: sink.log_stabilisation(
                    T0, o, rng.random(o.size) * 30, rng.random(o.size) > 0.5
                ),
            ),
        ):
            n = 200
            t = time.perf_counter()
            for _ in range(n):
                call()
            print(f"{name}: {(time.perf_counter() - t) / n * 1e6:.0f} us/call")
        sink.close()


if __name__ == "__main__":
    main()
