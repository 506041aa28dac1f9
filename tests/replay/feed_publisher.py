"""Child process of the replay tests: publishes the synthetic flight of ``feed.py`` over zenoh.

usage: python feed_publisher.py --endpoint tcp/127.0.0.1:PORT --aircraft A [--speedup N]
           [--seed K]

Data times continue the wall clock at the start (as a DAQ would stamp them); blocks are paced at
``speedup`` x real time. Prints ``ready`` once the monitor's subscriber matches, ``done`` after
the end-of-stream status message.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from flutterwatch.service import transport, wire
from tests.replay.feed import messages


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--aircraft", default="test")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    keys = wire.Keys("flutterwatch", a.aircraft)
    run_id = wire.new_run_id()
    t_base = time.time_ns()
    cfg = transport.ZenohConfig(mode="peer", connect=(a.endpoint,))
    with transport.open_session(cfg) as session:
        pubs = {
            "accel": transport.Publisher(session, keys.accel, wire.AccelBlock),
            "flight": transport.Publisher(session, keys.flight, wire.FlightState),
            "status": transport.Publisher(session, keys.status, wire.StatusMsg),
        }
        if not (pubs["accel"].wait_matching(20.0) and pubs["flight"].wait_matching(5.0)):
            print("no subscriber", flush=True)
            sys.exit(3)
        time.sleep(0.2)
        print("ready", flush=True)
        start = time.monotonic()
        for stream, v in messages(a.seed, run_id, t_base):
            t = v.t0_ns if isinstance(v, wire.AccelBlock) else v.time_ns
            lag = (t - t_base) * 1e-9 / a.speedup - (time.monotonic() - start)
            if lag > 0:
                time.sleep(lag)
            pubs[stream].put(v)
        time.sleep(0.3)
        pubs["status"].put(
            wire.StatusMsg(run_id, 0, time.time_ns(), json.dumps({"end_of_stream": True}))
        )
        print("done", flush=True)
        time.sleep(0.3)


if __name__ == "__main__":
    main()
