"""Child process for the SIGKILL test: logs accel blocks to an MCAP file until killed.

usage: python mcap_writer_proc.py PATH RATE_HZ
Writes one block every 1/RATE_HZ s with log_time = time.time_ns(), and after each write prints
"<seq> <log_time_ns>" (flushed), so the test knows exactly what was handed to the sink.
"""

import sys
import time

import numpy as np

from flutterwatch.service import wire
from flutterwatch.service.recording.writer import SessionWriter


def block(seq: int) -> wire.AccelBlock:
    samples = (np.arange(64 * 4, dtype=np.float32).reshape(64, 4) + seq).astype(np.float32)
    return wire.AccelBlock(
        "kill", seq, seq * 125_000_000, 512.0, tuple("abcd"), ("g",) * 4, samples
    )


def main() -> None:
    path, rate = sys.argv[1], float(sys.argv[2])
    keys = wire.Keys("fwtest", "kill")
    sink = SessionWriter(path, flush_interval_s=1.0, metadata={"config": {"rate_hz": str(rate)}})
    seq = 0
    next_t = time.monotonic()
    while True:
        t = time.time_ns()
        sink.write(keys.accel, block(seq), t)
        print(seq, t, flush=True)
        seq += 1
        next_t += 1.0 / rate
        time.sleep(max(0.0, next_t - time.monotonic()))


if __name__ == "__main__":
    main()
