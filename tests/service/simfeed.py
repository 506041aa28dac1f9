"""Simulated flight-test data as wire values: the BAH wing flown through a test-point schedule.

Shared by the in-process pipeline tests, the publisher child process (``sim_publisher.py``) and
``bench/bench_monitor.py``. The simulator works in the model's units (ft, slug, s); the wire is SI:
airspeed x 0.3048 m/ft, density x 515.3788 (kg/m^3)/(slug/ft^3), accelerations x 0.3048.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from flutterwatch.service import wire

BAH = Path(__file__).resolve().parents[2] / "models" / "bah_wing.json"
FT_M = 0.3048
SLUG_FT3 = 515.3788184
SPEED_OF_SOUND_M_S = 340.294  # ISA sea level, for a plausible Mach number


def bah_model() -> Any:
    from flutterwatch.predictor.model import load_model

    return load_model(BAH)


def write_bah_loci(path: Path, top_ft_s: float = 1400.0) -> Path:
    """Predict the BAH wing's loci (transient method, reference density) into ``path``, the
    model embedded as ``flutterwatch predict`` embeds it (the monitor's model update)."""
    from flutterwatch.predictor.loci import compute_loci
    from flutterwatch.predictor.locifile import write_loci
    from flutterwatch.service.model_source import model_extra

    model = bah_model()
    loci = compute_loci(model, np.arange(0.0, top_ft_s + 1.0, 10.0))
    write_loci(path, loci, model.units, model_extra(BAH))
    return path


def schedule_dict(
    speeds_ft_s: list[float],
    dwell_s: float,
    *,
    stiffness_scale: float = 1.0,
    added_damping_ratio: float = 0.0,
    sigma_w: float = 3.0,
    acceleration_s: float = 10.0,
) -> dict[str, Any]:
    """Test points at ``speeds_ft_s`` with Dryden turbulence (the only excitation)."""
    return {
        "acceleration_s": acceleration_s,
        "turbulence": {"kind": "dryden", "sigma_w": sigma_w, "scale_length": 1750.0},
        "truth": {"stiffness_scale": stiffness_scale, "added_damping_ratio": added_damping_ratio},
        "points": [
            {"airspeed": v, "dwell_s": dwell_s, "name": f"TP{k + 1}"}
            for k, v in enumerate(speeds_ft_s)
        ],
    }


def flight_state(
    run_id: str, seq: int, time_ns: int, v_ft_s: float, rho_slug_ft3: float, test_point_id: str
) -> wire.FlightState:
    tas = v_ft_s * FT_M
    rho = rho_slug_ft3 * SLUG_FT3
    eas = tas * math.sqrt(rho / wire.SEA_LEVEL_DENSITY_KG_M3)
    return wire.FlightState(
        run_id, seq, time_ns, tas, eas, rho, tas / SPEED_OF_SOUND_M_S, 0.0, test_point_id
    )


def simulated_messages(
    schedule: dict[str, Any],
    *,
    seed: int = 1,
    fs_hz: float = 512.0,
    block_size: int = 64,
    noise_percent: float = 5.0,
    t0_ns: int = 0,
    run_id: str | None = None,
    flight_every: int = 1,
) -> Iterator[tuple[str, wire.AccelBlock | wire.FlightState]]:
    """("accel" | "flight", value) in data order: a flight state every ``flight_every`` blocks,
    at the first sample of the block, labelled with the test point's name during its dwell."""
    from flutterwatch.simulator.schedule import schedule_from_dict
    from flutterwatch.simulator.sensors import SensorConfig
    from flutterwatch.simulator.simulate import channels, model_system_factory, simulate_schedule

    model = bah_model()
    sch = schedule_from_dict(schedule)
    names = sch.point_names()
    run = run_id or wire.new_run_id()
    units = ("m/s^2",) * len(model.labels)
    sensors = SensorConfig(fs_hz=fs_hz, noise_percent_rms=noise_percent)
    blocks = simulate_schedule(
        model_system_factory(model, sch.truth),
        sch,
        channels(model.labels),
        sensors,
        seed=seed,
        block_size=block_size,
    )
    n_flight = 0
    for k, b in enumerate(blocks):
        t = t0_ns + b.start_time_ns
        if k % flight_every == 0:
            label = names[int(b.test_point[0])] if bool(b.steady[0]) else ""
            yield (
                "flight",
                flight_state(run, n_flight, t, float(b.airspeed[0]), float(b.density[0]), label),
            )
            n_flight += 1
        samples = (b.samples.astype(np.float64) * FT_M).astype(np.float32)
        yield "accel", wire.AccelBlock(run, k, t, fs_hz, b.channels, units, samples)


def truth_flutter_speed_ft_s(stiffness_scale: float = 1.0) -> float:
    """The simulated aircraft's own first flutter speed [ft/s], by bisection on its eigenvalues."""
    from flutterwatch.simulator.schedule import TruthDeviation
    from flutterwatch.simulator.simulate import model_system_factory

    system_at = model_system_factory(bah_model(), TruthDeviation(stiffness_scale=stiffness_scale))

    def unstable(v: float) -> bool:
        return bool(np.max(np.linalg.eigvals(system_at(v, None).a).real) > 0)

    lo, hi = 300.0, 2000.0
    if unstable(lo) or not unstable(hi):
        raise ValueError("no flutter crossing in 300..2000 ft/s")
    while hi - lo > 0.5:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return 0.5 * (lo + hi)
