"""Child process of the monitor tests: publishes a simulated flight test over zenoh.

usage: python sim_publisher.py --endpoint tcp/127.0.0.1:PORT --role connect|listen
           --prefix P --aircraft A (--bah SPEEDS --dwell S | --synthetic SECONDS)
           [--speedup N] [--seed K] [--added-damping Z] [--stiffness S]
           [--malformed-at BLOCK --malformed-count N] [--eos] [--linger]

Data: ``--bah 600,700`` flies the BAH wing (tests/service/simfeed.py) through those test points
[ft/s]; ``--synthetic T`` is T seconds of a two-mode random response (15 and 24 Hz, 4 channels,
512 Hz) at a constant 100 m/s EAS, cheap enough to publish at the nominal rate. Blocks are paced
at ``speedup`` x real time (1: the nominal rate). Prints ``ready`` once the monitor's subscriber
matches, ``sent <accel> <flight> <malformed> <wall time>`` after every second of data and once
at the end, then ``done``; with ``--eos`` it publishes an end-of-stream status message last;
with ``--linger`` it stays alive (until killed or its stdin closes) instead of exiting.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from flutterwatch.service import transport, wire
from flutterwatch.service.steps.end_of_stream import StreamEnd, end_of_stream_payload
from tests.service.simfeed import flight_state, schedule_dict, simulated_messages


def synthetic_messages(
    seconds: float, seed: int, run_id: str, fs: float = 512.0, n: int = 64
) -> Iterator[tuple[str, wire.WireValue]]:
    """Two lightly damped modes driven by white noise, 4 channels, constant EAS 100 m/s."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    total = int(seconds * fs) // n * n
    out = np.zeros((total, 4))
    shapes = np.array([[1.0, 0.8, 0.3, -0.2], [0.4, -0.6, 1.0, 0.9]])
    for (f, z), shape in zip(((15.0, 0.02), (24.0, 0.03)), shapes):
        w = 2 * np.pi * f
        r, th = np.exp(-z * w / fs), w * np.sqrt(1 - z * z) / fs
        q = lfilter([1.0], [1.0, -2 * r * np.cos(th), r * r], rng.standard_normal(total))
        out += (q / q.std())[:, None] * shape[None, :]  # both modes at unit RMS
    out += 0.05 * out.std() * rng.standard_normal(out.shape)
    names = tuple(f"ch{i}" for i in range(4))
    rho = 1.225
    for k in range(total // n):
        t = round(k * n * 1e9 / fs)
        yield "flight", flight_state(run_id, k, t, 100.0 / 0.3048, rho / 515.3788184, "TP1")
        yield (
            "accel",
            wire.AccelBlock(
                run_id, k, t, fs, names, ("m/s^2",) * 4, out[k * n : (k + 1) * n].astype(np.float32)
            ),
        )


def malformed_payloads(count: int, seed: int, good: wire.AccelBlock) -> list[bytes]:
    """Fuzzed accel payloads that must all be rejected: random bytes, truncations, bit flips of
    a valid encoding, a wrong sample byte count, a wrong schema version."""
    rng = np.random.default_rng(seed)
    enc = wire.encode(good)
    out: list[bytes] = []
    for i in range(count):
        kind = i % 4
        if kind == 0:
            out.append(rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8).tobytes())
        elif kind == 1:
            out.append(enc[: int(rng.integers(1, len(enc) - 8))])
        elif kind == 2:
            from flutterwatch.service import schemas

            m = schemas.message_class("AccelBlock")()
            m.ParseFromString(enc)
            m.samples_f32le = m.samples_f32le[:-4]  # one float short
            out.append(m.SerializeToString())
        else:
            from flutterwatch.service import schemas

            m = schemas.message_class("AccelBlock")()
            m.ParseFromString(enc)
            m.schema_version = 99
            out.append(m.SerializeToString())
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--role", choices=("connect", "listen"), default="connect")
    ap.add_argument("--prefix", default="flutterwatch")
    ap.add_argument("--aircraft", default="test")
    ap.add_argument("--bah")
    ap.add_argument("--dwell", type=float, default=90.0)
    ap.add_argument("--synthetic", type=float)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--stiffness", type=float, default=1.0)
    ap.add_argument("--added-damping", type=float, default=0.0)
    ap.add_argument("--malformed-at", type=int, default=-1)
    ap.add_argument("--malformed-count", type=int, default=0)
    ap.add_argument("--eos", action="store_true")
    ap.add_argument(
        "--eos-early",
        action="store_true",
        help="publish the end-of-stream message 0.3 s BEFORE the last accel block",
    )
    ap.add_argument(
        "--eos-unsequenced",
        action="store_true",
        help="the end-of-stream notice names no sequence numbers (an older source's)",
    )
    ap.add_argument(
        "--forge-eos-at",
        type=int,
        default=-1,
        help="at this accel block, an attacker's end-of-stream notice naming the real "
        "run and a last sequence number 5 blocks ahead",
    )
    ap.add_argument("--linger", action="store_true")
    a = ap.parse_args()

    keys = wire.Keys(a.prefix, a.aircraft)
    run_id = wire.new_run_id()
    t_base = time.time_ns()  # data times continue the wall clock (as a DAQ would stamp them)
    if a.bah:
        speeds = [float(v) for v in a.bah.split(",")]
        sch = schedule_dict(
            speeds, a.dwell, stiffness_scale=a.stiffness, added_damping_ratio=a.added_damping
        )
        msgs: Iterator = simulated_messages(sch, seed=a.seed, t0_ns=t_base, run_id=run_id)
    else:
        msgs = ((s, _shift(v, t_base)) for s, v in synthetic_messages(a.synthetic, a.seed, run_id))
    cfg = transport.ZenohConfig(mode="peer", **{a.role: (a.endpoint,)})
    with transport.open_session(cfg) as session:
        pubs = {
            "accel": transport.Publisher(session, keys.accel, wire.AccelBlock),
            "flight": transport.Publisher(session, keys.flight, wire.FlightState),
            "status": transport.Publisher(session, keys.status, wire.StatusMsg),
        }
        if not pubs["accel"].wait_matching(20.0):
            print("no subscriber", flush=True)
            sys.exit(3)
        time.sleep(0.2)  # the other subscribers match at the same time
        print("ready", flush=True)
        start = time.monotonic()
        counts = {"accel": 0, "flight": 0, "malformed": 0}
        next_report = 1e9
        first_t = None
        msgs = list(msgs)
        last_accel = max(i for i, (st, _) in enumerate(msgs) if st == "accel")
        # the end-of-stream notice names the last sequence number of each stream
        eos = end_of_stream_payload(
            {
                s: StreamEnd(run_id, max(v.seq for st, v in msgs if st == s))
                for s in ("accel", "flight")
            }
        )
        if a.eos_unsequenced:
            eos = json.dumps({"end_of_stream": True})
        for i_msg, (stream, v) in enumerate(msgs):
            if a.eos_early and i_msg == last_accel:
                pubs["status"].put(wire.StatusMsg(run_id, 0, time.time_ns(), eos))
                time.sleep(0.3)
            t = v.t0_ns if stream == "accel" else v.time_ns
            first_t = t if first_t is None else first_t
            lag = (t - first_t) * 1e-9 / a.speedup - (time.monotonic() - start)
            if lag > 0:
                time.sleep(lag)
            if stream == "accel" and counts["accel"] == a.forge_eos_at:
                forged = end_of_stream_payload(
                    {s: StreamEnd(run_id, v.seq + 5) for s in ("accel", "flight")}
                )
                pubs["status"].put(wire.StatusMsg(run_id, 0, time.time_ns(), forged))
            if stream == "accel" and counts["accel"] == a.malformed_at:
                for payload in malformed_payloads(a.malformed_count, a.seed, v):
                    pubs["accel"].put_encoded(payload)
                    counts["malformed"] += 1
            pubs[stream].put(v)
            counts[stream] += 1
            if t - first_t >= next_report:
                next_report += 1e9
                print(
                    f"sent {counts['accel']} {counts['flight']} {counts['malformed']} "
                    f"{time.time():.3f}",
                    flush=True,
                )
        print(
            f"sent {counts['accel']} {counts['flight']} {counts['malformed']} {time.time():.3f}",
            flush=True,
        )
        if a.eos:
            time.sleep(0.3)
            pubs["status"].put(wire.StatusMsg(run_id, 0, time.time_ns(), eos))
        print("done", flush=True)
        if a.linger:
            sys.stdin.read()
        time.sleep(0.2)


def _shift(v: wire.WireValue, dt: int) -> wire.WireValue:
    import dataclasses

    if isinstance(v, wire.AccelBlock):
        return dataclasses.replace(v, t0_ns=v.t0_ns + dt)
    return dataclasses.replace(v, time_ns=v.time_ns + dt)  # type: ignore[call-arg]


if __name__ == "__main__":
    main()
