"""Three short simulated sessions (the BAH wing, 2 test points x 40 s at 256 Hz, 6
accelerometers), written straight to MCAP by ``flutterwatch simulate --mcap`` (no zenoh), the
BAH loci, and a file that is not a session."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from flutterwatch import cli

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models" / "bah_wing.json"
SENSORS = "s1_h1,s1_h3,s3_h1,s3_h3,s5_h1,s5_h3"
SCHEDULE = {
    "acceleration_s": 5.0,
    "transition_steps": 3,
    "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},
    "points": [
        {"airspeed": 600.0, "dwell_s": 40.0, "name": "TP1"},
        {"airspeed": 800.0, "dwell_s": 40.0, "name": "TP2"},
    ],
}
# 600 and 800 ft/s TAS at sea level: EAS 182.88 and 243.84 m/s
EAS_M_S = (600.0 * 0.3048, 800.0 * 0.3048)


@dataclass(frozen=True)
class Flights:
    sessions: tuple[Path, ...]
    loci: Path
    corrupt: Path
    dir: Path


def simulate(path: Path, schedule: Path, seed: int, *extra: str) -> None:
    rc = cli.main(
        [
            "simulate",
            str(MODEL),
            "--schedule",
            str(schedule),
            "--rate",
            "256",
            "--sensors",
            SENSORS,
            "--as-fast-as-possible",
            "--seed",
            str(seed),
            "--mcap",
            str(path),
            *extra,
        ]
    )
    assert rc == 0


@pytest.fixture(scope="session")
def flights(tmp_path_factory) -> Flights:
    d = tmp_path_factory.mktemp("flights")
    schedule = d / "schedule.json"
    schedule.write_text(json.dumps(SCHEDULE))
    loci = d / "loci.json"
    assert cli.main(["predict", str(MODEL), "--speeds", "100:1400:10", "--out", str(loci)]) == 0
    sessions = []
    for k in (1, 2, 3):
        p = d / f"flight{k}.mcap"
        simulate(p, schedule, seed=k)
        sessions.append(p)
    corrupt = d / "flight-corrupt.mcap"
    corrupt.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)  # the magic, then garbage
    return Flights(tuple(sessions), loci, corrupt, d)
