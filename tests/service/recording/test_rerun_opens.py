"""A recorded session opens in rerun with decoded protobuf fields (rerun's own MCAP loader)."""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.service import wire
from flutterwatch.service.recording.writer import SessionWriter


def rerun_binary() -> Path | None:
    try:
        import rerun_cli
    except ImportError:
        return None
    p = Path(rerun_cli.__file__).with_name("rerun")
    return p if p.exists() else None


def test_rerun_decodes_the_recorded_fields(tmp_path):
    binary = rerun_binary()
    if binary is None:
        pytest.skip("rerun-sdk's viewer binary is not installed")
    keys = wire.Keys("flutterwatch", "bah")
    path = tmp_path / "s.mcap"
    with SessionWriter(path) as sink:
        for i in range(5):
            t = 10**9 + i * 125_000_000
            samples = np.full((64, 2), i, np.float32)
            sink.write(
                keys.accel, wire.AccelBlock("r", i, t, 512.0, ("a", "b"), ("g",) * 2, samples), t
            )
            sink.write(keys.flight, wire.FlightState("r", i, t, 100.0, 100.0, 1.225, 0.3, 0.0), t)
    # keep rerun's analytics and config out of the home directory
    env = {
        **os.environ,
        **{k: str(tmp_path) for k in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME")},
    }
    rrd = tmp_path / "s.rrd"
    run = dict(env=env, capture_output=True, text=True, timeout=120)
    subprocess.run([str(binary), "analytics", "disable"], **run)
    r = subprocess.run([str(binary), "mcap", "convert", str(path), "-o", str(rrd)], **run)
    assert r.returncode == 0, r.stderr
    out = subprocess.run([str(binary), "rrd", "print", "-vv", str(rrd)], **run).stdout
    for needle in (
        "/flutterwatch/bah/flight",
        "airspeed_eas_m_s",
        "density_kg_m3",
        "samples_f32le",
    ):
        assert needle in out, needle
