"""Pacing at real time over 60 s: the published sample clock does not drift from the wall clock.

The only long test of the source (marked slow): `flutterwatch simulate --speedup 1` publishes
60 s of the BAH wing in turbulence; the subscriber stamps every accel block on arrival
(``time.time_ns``). The lag ``receive time - t0_ns`` of a block is its duration (it is published
when its last sample exists) plus the transport latency; with pacing from a monotonic start and
the sample count, the lag must not grow over the run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flutterwatch.service import wire
from flutterwatch.service.sources.zenoh_source import ZenohSource
from flutterwatch.service.transport import ZenohConfig, open_session
from tests.service.sources.conftest import free_port, spawn_simulate
from tests.service.sources.test_simulate_command import collect_until_end

FS = 512
BLOCK = 64
FRAME_NS = BLOCK * 1_000_000_000 // FS  # one frame (accel block) = 125 ms, exactly


@pytest.mark.slow
def test_real_time_sample_clock_drifts_less_than_one_frame_in_60_s(tmp_path):
    sch = tmp_path / "minute.json"
    sch.write_text(
        json.dumps(
            {
                "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},
                "points": [{"airspeed": 600.0, "dwell_s": 60.0, "name": "TP1"}],
            }
        )
    )
    ep = f"tcp/127.0.0.1:{free_port()}"
    keys = wire.Keys("flutterwatch", "pace")
    with (
        open_session(ZenohConfig(listen=(ep,))) as s,
        ZenohSource(s, keys, ("accel", "status"), maxsize=10_000, on_full="block") as src,
    ):
        proc = spawn_simulate(
            tmp_path, sch, "--speedup", "1", "--connect", ep, "--aircraft", "pace", "--seed", "5"
        )
        got = collect_until_end(src, proc, timeout_s=120.0)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    accel = [r for r in got if r.stream == "accel"]
    assert [r.value.seq for r in accel] == list(range(60 * FS // BLOCK)), "every frame, in order"
    t0 = np.array([r.value.t0_ns for r in accel], dtype=np.int64)
    recv = np.array([r.log_time_ns for r in accel], dtype=np.int64)
    # the sample clock itself is exact: block k starts k frames after block 0
    assert np.array_equal(t0 - t0[0], np.arange(t0.size) * FRAME_NS)
    lag = recv - t0
    per_s = FS // BLOCK  # frames per second
    drift = np.median(lag[-10 * per_s :]) - np.median(lag[: 10 * per_s])
    print(
        f"lag min {lag.min() / 1e6:.2f} ms, median {np.median(lag) / 1e6:.2f} ms, max "
        f"{lag.max() / 1e6:.2f} ms; drift {drift / 1e6:.3f} ms"
    )
    # less than one frame between the first and the last 10 s (medians: a scheduling hiccup
    # of the shared machine delays single frames, it is not drift); measured 0.03-0.13 ms,
    # lag 125.6-126.3 ms (min-median), single frames up to 0.21-0.28 s late (machine load)
    assert abs(drift) < FRAME_NS, f"drift {drift / 1e6:.1f} ms"
    # never published before its last sample exists: lag >= one frame, less 40 ms for the
    # wall clock (receive stamps) slewing against the monotonic clock (pacing) by up to
    # 500 ppm x 60 s = 30 ms under NTP
    assert lag.min() >= FRAME_NS - 40_000_000, f"min lag {lag.min() / 1e6:.1f} ms"
