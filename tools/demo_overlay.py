"""A realistic synthetic monitor session through :class:`RerunWriter`, for the README screenshot.

The BAH wing's predicted loci (``flutterwatch predict ... --out loci.json``) drive everything:
eight test points at rising EAS toward the predicted flutter speed; at each, 4 accelerometers
respond as a sum of the first five predicted modes (resonators at the predicted frequency and
damping, channel gains from the mode shapes at four control points) to white noise; the
"identified" modes are the predicted ones plus seeded noise (mode 2's damping falls 20 % faster
than predicted, so the alarms fire), with sigma as an identifier would give; the spectrum is a
Welch PSD of the last dwell; the stabilisation diagram is synthetic (poles scattered around the
true frequencies, stable once the order is high enough, plus spurious poles).

Usage::

    python tools/demo_overlay.py /tmp/loci.json /tmp/demo.rrd [--viewer URL]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flutterwatch.predictor.locifile import read_loci
from flutterwatch.service.overlay.writer import RerunWriter
from flutterwatch.service.wire import AccelBlock, AlarmMsg, EstimateMsg, FlightState, ModeMsg

T0_NS = 1_750_000_000 * 10**9
FS_HZ = 128.0
BLOCK = 64
RHO = 1.225  # kg/m^3, sea level ISA (the loci's density)
A_SOUND = 340.3  # m/s, sea level ISA
TEST_POINTS_EAS = (120.0, 160.0, 200.0, 230.0, 260.0, 285.0, 305.0, 320.0)
CHANNELS = ("tip_front", "tip_rear", "mid_front", "root_front")
CONTROL_POINTS = (9, 8, 5, 1)  # indices into loci.control_points (0-based)
DWELL_S, TRANSIT_S = 20.0, 8.0
N_MODES = 5
FREQ_YLIM_HZ = (0.0, 16.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("loci")
    ap.add_argument("rrd", nargs="?")
    ap.add_argument("--viewer")
    a = ap.parse_args(argv)
    loci = read_loci(a.loci)
    rng = np.random.default_rng(7)
    sink = RerunWriter(
        rrd_path=a.rrd if a.viewer is None else None,
        viewer_url=a.viewer,
        time_origin_ns=T0_NS,
        frequency_ylim_hz=FREQ_YLIM_HZ,
    )
    sink.log_predictions(loci, modes=range(1, N_MODES + 1))
    sink.log_damping_threshold(0.015)

    run, seq = "demo-run", {"blk": 0, "fs": 0, "est": 0, "al": 0}
    t_s, blocks, malformed = 0.0, 0, 0
    zi: dict[int, np.ndarray] = {}
    prev_eas = 100.0
    for k, eas in enumerate(TEST_POINTS_EAS):
        record = []
        for phase, dur in (("transit", TRANSIT_S), ("dwell", DWELL_S)):
            for _ in range(int(dur * FS_HZ / BLOCK)):
                frac = (
                    min(1.0, (t_s - k * (DWELL_S + TRANSIT_S)) / TRANSIT_S)
                    if phase == "transit"
                    else 1.0
                )
                v = prev_eas + (eas - prev_eas) * frac + 0.4 * rng.standard_normal()
                y = _response(loci, v, rng, zi)
                t_ns = T0_NS + round(t_s * 1e9)
                sink.log_accel(
                    AccelBlock(run, seq["blk"], t_ns, FS_HZ, CHANNELS, ("m/s^2",) * 4, y)
                )
                seq["blk"] += 1
                blocks += 1
                if phase == "dwell":
                    record.append(y)
                if blocks % 2 == 0:  # flight state at 1 Hz
                    tas = v * np.sqrt(1.225 / RHO)
                    sink.log_flight(
                        FlightState(
                            run,
                            seq["fs"],
                            t_ns,
                            tas,
                            v,
                            RHO,
                            tas / A_SOUND,
                            300.0,
                            f"TP{k + 1}" if phase == "dwell" else "",
                        )
                    )
                    seq["fs"] += 1
                    if k == 4 and phase == "dwell" and malformed < 12:
                        malformed += 4  # a burst of fuzzed messages, rejected
                    sink.log_status(
                        t_ns, {"blocks": blocks, "gaps": 0, "drops": 0, "malformed": malformed}
                    )
                t_s += BLOCK / FS_HZ
        prev_eas = eas
        t_ns = T0_NS + round(t_s * 1e9)
        x = np.vstack(record)
        f, p = signal.welch(x, fs=FS_HZ, nperseg=512, axis=0)
        sink.log_spectrum(t_ns, f, p, CHANNELS)
        sink.log_stabilisation(t_ns, *_stabilisation(loci, eas, rng))
        est = _estimate(loci, eas, k, rng, run, seq["est"], t_ns)
        seq["est"] += 1
        sink.log_estimate(est)
        for alarm in _alarms(est, k, run, seq, t_ns):
            sink.log_alarm(alarm)
    sink.close()
    return 0


def _predicted(loci, eas: float) -> list[tuple[int, float, float, np.ndarray]]:
    return [
        (m, w / (2 * np.pi), z, shape) for m, w, z, shape in loci.at_speed(eas / loci.speed_m_s)
    ][:N_MODES]


def _response(loci, eas: float, rng: np.random.Generator, zi: dict[int, np.ndarray]) -> np.ndarray:
    """One block (BLOCK, 4) [m/s^2]: modal resonators (bilinear, 2nd order) driven by white noise."""
    out = 0.02 * rng.standard_normal((BLOCK, len(CHANNELS)))  # sensor noise
    for mode, f, z, shape in _predicted(loci, eas):
        if not (f > 0.2 and z > 0):
            continue
        w = 2 * np.pi * f
        b, a = signal.bilinear([w * w], [1.0, 2 * z * w, w * w], fs=FS_HZ)
        q, zi[mode] = signal.lfilter(
            b, a, rng.standard_normal(BLOCK) * 0.3, zi=zi.get(mode, np.zeros(2))
        )
        gains = np.real(shape[list(CONTROL_POINTS)])
        out += np.outer(q * (w / 10.0), gains / (np.max(np.abs(shape)) + 1e-12))
    return out.astype(np.float32)


def _estimate(
    loci, eas: float, k: int, rng: np.random.Generator, run: str, seq: int, t_ns: int
) -> EstimateMsg:
    modes = []
    for mode, f, z, _ in _predicted(loci, eas)[:4]:
        if mode == 2:  # the aircraft is less stable than the model near flutter
            z = z - 0.2 * max(0.0, z - 0.0) * (eas - 100.0) / 220.0
        fs, zs = 0.006 * f + 0.01, 0.12 * abs(z) + 0.0015
        modes.append(
            ModeMsg(
                f + fs * rng.standard_normal(),
                fs,
                z + zs * rng.standard_normal(),
                zs,
                predicted_mode=mode,
                mac=0.95,
            )
        )
    if k in (2, 5):  # a spurious identified mode nobody predicted
        modes.append(ModeMsg(9.1 + 0.3 * rng.standard_normal(), 0.15, 0.04, 0.01))
    span = round(DWELL_S * 1e9)
    return EstimateMsg(
        run, seq, t_ns, f"TP{k + 1}", eas, "test_point", t_ns - span, t_ns, tuple(modes)
    )


# the alarms a monitor would raise on this session (synthetic: levels chosen per test point)
ALARMS = {
    4: ("advisory", "deviation", "measured damping 2.1 sigma below prediction"),
    5: (
        "caution",
        "trend",
        "damping trend reaches 1.5 % at 331 m/s EAS, within 15 % of the next point",
    ),
    6: (
        "warning",
        "trend",
        "damping trend reaches 0 at 338 m/s EAS, within 15 % of the next point",
    ),
    7: ("warning", "damping_threshold", "zeta = {z:.2f} % below 1.5 %"),
}


def _alarms(est: EstimateMsg, k: int, run: str, seq: dict[str, int], t_ns: int) -> list[AlarmMsg]:
    if k not in ALARMS:
        return []
    level, kind, msg = ALARMS[k]
    z = next(100 * m.damping_ratio for m in est.modes if m.predicted_mode == 2)
    seq["al"] += 1
    return [
        AlarmMsg(run, seq["al"] - 1, t_ns, level, kind, 2, est.airspeed_eas_m_s, msg.format(z=z))
    ]


def _stabilisation(
    loci, eas: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    orders, freqs, stable = [], [], []
    truth = [f for _, f, z, _ in _predicted(loci, eas) if f > 0.2]
    for n in range(4, 42, 2):
        for j, f in enumerate(truth):
            if n < 4 + 4 * j:  # higher modes need higher orders
                continue
            jitter = 0.05 / (1 + (n - 4 - 4 * j) / 3)
            orders.append(n)
            freqs.append(f * (1 + jitter * rng.standard_normal()))
            stable.append(jitter < 0.012)
        for _ in range(rng.poisson(n / 10)):
            orders.append(n)
            freqs.append(rng.uniform(0.5, 18.0))
            stable.append(False)
    return np.array(orders), np.array(freqs), np.array(stable)


if __name__ == "__main__":
    sys.exit(main())
