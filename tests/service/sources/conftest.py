"""Helpers for the source tests: the BAH wing, short schedules, and the command as a child process."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[3]
BAH = ROOT / "models" / "bah_wing.json"
SENSORS = "s1_h1,s1_h3,s3_h1,s3_h3,s5_h1,s5_h3"
FT_M = 0.3048  # exact by definition
SLUG_FT3_KG_M3 = 14.593902937206364 / FT_M**3  # 515.3788 (kg/m^3)/(slug/ft^3)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def short_schedule(dwell_s: float = 4.0, acceleration_s: float = 2.0) -> dict[str, Any]:
    """Two BAH test points with turbulence and a sweep, an acceleration between them; the
    second point at a density other than the reference (its own ISA altitude)."""
    return {
        "acceleration_s": acceleration_s,
        "transition_steps": 4,
        "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},
        "points": [
            {
                "airspeed": 500.0,
                "dwell_s": dwell_s,
                "name": "TP1",
                "density": 0.002378,
                "excitation": {
                    "kind": "sweep",
                    "at": ["s5_h3"],
                    "f0_hz": 1.0,
                    "f1_hz": 15.0,
                    "duration_s": dwell_s / 2,
                    "amplitude": 200.0,
                },
            },
            {"airspeed": 650.0, "dwell_s": dwell_s, "name": "TP2", "density": 0.0015},
        ],
    }


@pytest.fixture
def schedule_file(tmp_path: Path) -> Path:
    p = tmp_path / "schedule.json"
    p.write_text(json.dumps(short_schedule()))
    return p


def env(tmp: Path) -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "OPENBLAS_NUM_THREADS": "1",
        "XDG_CONFIG_HOME": str(tmp / "xdg"),
        "XDG_CACHE_HOME": str(tmp / "xdg"),
    }


def simulate_argv(schedule: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "flutterwatch.cli",
        "simulate",
        str(BAH),
        "--schedule",
        str(schedule),
        "--sensors",
        SENSORS,
        *extra,
    ]


def run_simulate(
    tmp: Path, schedule: Path, *extra: str, timeout: float = 120.0
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        simulate_argv(schedule, *extra),
        cwd=ROOT,
        env=env(tmp),
        check=False,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def spawn_simulate(tmp: Path, schedule: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        simulate_argv(schedule, *extra),
        cwd=ROOT,
        env=env(tmp),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
