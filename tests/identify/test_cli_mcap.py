"""`flutterwatch identify SESSION.mcap`: the same estimate as the same samples from .npy; refusals.

The session is written by the real source, `flutterwatch simulate --mcap` (a child process), so
the test covers the whole path: simulator -> wire (SI, float32 blocks, flight states) -> MCAP ->
flutterwatch.service.recording.reader -> identification.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.cli import main
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.locifile import write_loci
from flutterwatch.predictor.model import load_model
from flutterwatch.service import wire
from flutterwatch.service.errors import ConfigError, DataError
from flutterwatch.service.recording.extract import concatenate, span_of_test_point
from flutterwatch.service.recording.reader import read_session
from flutterwatch.service.recording.writer import SessionWriter

ROOT = Path(__file__).resolve().parents[2]
BAH = ROOT / "models" / "bah_wing.json"
FS = 32.0
BLOCK = 32  # samples per accel block (1 s)
# TP1 0..60 s, acceleration 60..70 s, TP2 70..370 s (sample indices exact at 32 Hz)
SCHEDULE = {
    "acceleration_s": 10.0,
    "transition_steps": 5,
    "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},
    "points": [
        {"airspeed": 900.0, "dwell_s": 60.0, "name": "TP1"},
        {"airspeed": 1100.0, "dwell_s": 300.0, "name": "TP2"},
    ],
}
TP2 = (70.0, 370.0)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    d = tmp_path_factory.mktemp("mcap")
    (d / "schedule.json").write_text(json.dumps(SCHEDULE))
    mcap = d / "session.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "flutterwatch.cli",
            "simulate",
            str(BAH),
            "--schedule",
            str(d / "schedule.json"),
            "--rate",
            str(FS),
            "--noise",
            "5",
            "--seed",
            "3",
            "--block",
            str(BLOCK),
            "--mcap",
            str(mcap),
            "--as-fast-as-possible",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    model = load_model(BAH)
    loci = d / "loci.json"
    write_loci(loci, compute_loci(model, np.linspace(0.0, 1200.0, 49)), model.units)
    return d, mcap, loci


def _all_samples(mcap):
    """Every recorded sample in block order, read independently of flutterwatch.identify."""
    r = read_session(mcap)
    blocks = [v for _, v in r.values() if isinstance(v, wire.AccelBlock)]
    assert [b.seq for b in blocks] == list(range(len(blocks)))
    return np.concatenate([b.samples for b in blocks]).astype(float), blocks[0].channels


def _run(tmp_path, *argv):
    out = tmp_path / f"out{len(list(tmp_path.glob('out*.json')))}.json"
    assert main(["identify", *map(str, argv), "--out", str(out)]) == 0
    return json.loads(out.read_text())


def test_mcap_test_point_equals_npy_of_the_same_samples(session, tmp_path):
    _, mcap, loci = session
    y, names = _all_samples(mcap)
    # TP2 from the schedule alone: samples 70 s .. 370 s at 32 Hz
    seg = y[round(TP2[0] * FS) : round(TP2[1] * FS)]
    np.save(tmp_path / "tp2.npy", seg)
    common = ["--band", "2:6", "--loci", loci, "--speed", "1100"]
    from_mcap = _run(tmp_path, mcap, "--test-point", "TP2", *common)
    from_npy = _run(tmp_path, tmp_path / "tp2.npy", "--rate", FS, "--names", *names, *common)
    src = from_mcap.pop("source")
    assert src["test_point"] == "TP2" and src["n_samples"] == seg.shape[0] == 9600
    assert src["fs_hz"] == FS and src["channel_units"] == ["m/s^2"] * 10
    # identical: same float64 samples, same deterministic computation
    assert from_mcap == from_npy
    # and the flutter mode is there: 3.045 Hz, zeta 0.0045 at 1100 ft/s (test_bah_wing.py;
    # 0.0025 is 2.8 sigma there). The command's match keeps match_modes' default min_mac 0.5,
    # which the loci's lowest-speed shape fails near flutter (MAC 0.27, test_bah_wing.py), so
    # predicted_mode is not asserted here.
    m2 = [m for m in from_mcap["modes"] if abs(m["frequency_hz"] / 3.045 - 1) < 0.01]
    assert len(m2) == 1 and abs(m2[0]["damping_ratio"] - 0.0045) <= 0.0025


def test_mcap_time_range_and_rate_and_channels(session, tmp_path):
    _, mcap, _ = session
    y, names = _all_samples(mcap)
    chans = [names[1], names[3], names[9]]
    seg = y[round(100 * FS) : round(300 * FS)][:, [names.index(c) for c in chans]]
    np.save(tmp_path / "r.npy", seg)
    a = _run(
        tmp_path,
        mcap,
        "--from",
        100,
        "--to",
        300,
        "--rate",
        FS,
        "--channels",
        *chans,
        "--band",
        "2:6",
    )
    b = _run(tmp_path, tmp_path / "r.npy", "--rate", FS, "--names", *chans, "--band", "2:6")
    src = a.pop("source")
    assert src["n_samples"] == seg.shape[0] and src["channel_units"] == ["m/s^2"] * 3
    assert a == b and a["channels"] == chans


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--rate", "512"], "differs from the recorded fs_hz 32 Hz"),
        (["--test-point", "TP9"], "test points: TP1, TP2"),
        (["--test-point", "TP1", "--from", "1"], "exclusive"),
        (["--from", "400"], "no accel samples"),
        (["--names", "a"], "only for .npy"),
    ],
)
def test_mcap_bad_options_are_one_line_errors(session, tmp_path, capsys, argv, message):
    _, mcap, _ = session
    rc = main(["identify", str(mcap), *argv, "--out", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err, err
    assert not (tmp_path / "o.json").exists()


def test_csv_still_needs_rate_and_refuses_mcap_options(tmp_path, capsys):
    csv = tmp_path / "x.csv"
    np.savetxt(
        csv,
        np.random.default_rng(0).standard_normal((500, 2)),
        delimiter=",",
        header="a,b",
        comments="",
    )
    assert main(["identify", str(csv), "--out", str(tmp_path / "o.json")]) == 2
    assert "--rate is required" in capsys.readouterr().err
    assert (
        main(
            [
                "identify",
                str(csv),
                "--rate",
                "10",
                "--test-point",
                "TP1",
                "--out",
                str(tmp_path / "o.json"),
            ]
        )
        == 2
    )
    assert "only for MCAP input" in capsys.readouterr().err


# --------------------------------------------------------------------------- refusals (pure)

CH = ("s1_h1.acc", "s5_h3.acc")
U = ("m/s^2", "m/s^2")


def _blocks(n=6, size=16, fs=32.0, run="r1", seed=0):
    rng = np.random.default_rng(seed)
    return [
        wire.AccelBlock(
            run,
            k,
            round(k * size * 1e9 / fs),
            fs,
            CH,
            U,
            rng.standard_normal((size, 2)).astype(np.float32),
        )
        for k in range(n)
    ]


def test_concatenate_is_seq_order_and_span_exact():
    bl = _blocks()
    rec = concatenate(reversed(bl))  # log-time order does not matter, seq does
    np.testing.assert_array_equal(rec.samples, np.concatenate([b.samples for b in bl]))
    # span [0.75 s, 2.25 s): samples 24 .. 71 of 96
    part = concatenate(bl, round(0.75e9), round(2.25e9))
    np.testing.assert_array_equal(part.samples, rec.samples[24:72])
    assert part.t0_ns == 750_000_000 and part.blocks == 4


@pytest.mark.parametrize(
    "case, message",
    [
        ("gap", "sequence gap, blocks 3..3 missing"),
        ("rate", "sample rate changes from 32 Hz to 64 Hz"),
        ("channels", "channel set changes"),
        ("units", "channel units change"),
        ("restart", "2 publisher runs"),
        ("time", "time discontinuity"),
        ("duplicate", "duplicate sequence number"),
    ],
)
def test_concatenate_refuses_what_would_corrupt_covariances(case, message):
    bl = _blocks()
    b4 = bl[4]
    if case == "gap":
        del bl[3]
    elif case == "rate":
        bl[4] = replace(b4, fs_hz=64.0)
    elif case == "channels":
        bl[4] = replace(b4, channels=("s1_h1.acc", "s4_h3.acc"))
    elif case == "units":
        bl[4] = replace(b4, units=("m/s^2", "g"))
    elif case == "restart":
        bl[4:] = [replace(b, run_id="r2", seq=b.seq - 4) for b in bl[4:]]
    elif case == "time":
        bl[4:] = [replace(b, t0_ns=b.t0_ns + 20_000_000) for b in bl[4:]]  # 0.64 samples
    elif case == "duplicate":
        bl.insert(4, bl[3])
    with pytest.raises(DataError, match=message):
        concatenate(bl)
    # a gap outside the selected span does not matter
    if case in ("gap", "rate", "channels", "units", "restart", "time"):
        ok = concatenate(bl, end_ns=bl[2].end_ns)
        assert ok.samples.shape == (48, 2)


def _state(seq, t_ns, tp, run="r1"):
    return wire.FlightState(run, seq, t_ns, 300.0, 300.0, 1.225, 0.9, 0.0, tp)


def test_test_point_span_from_flight_states():
    st = [
        _state(0, 0, "TP1"),
        _state(1, 10, "TP1"),
        _state(2, 15, ""),
        _state(3, 20, "TP2"),
        _state(4, 30, "TP2"),
    ]
    assert span_of_test_point(st, "TP1") == (0, 15)
    assert span_of_test_point(st, "TP2") == (20, None)  # to the end of the data
    with pytest.raises(ConfigError, match="test points: TP1, TP2"):
        span_of_test_point(st, "TP3")
    with pytest.raises(DataError, match="occurs 2 times"):
        span_of_test_point(st + [_state(5, 40, ""), _state(6, 50, "TP1")], "TP1")
    with pytest.raises(DataError, match="flight states seq 2..2 missing"):
        span_of_test_point([s for s in st if s.seq != 2], "TP1")


def test_session_with_lost_block_is_refused_by_the_command(tmp_path, capsys):
    path = tmp_path / "gap.mcap"
    sink = SessionWriter(path)
    for b in _blocks(n=80, size=32, seed=1):
        if b.seq != 50:
            sink.write("flutterwatch/default/accel", b, b.end_ns)
    sink.close()
    rc = main(["identify", str(path), "--band", "2:6", "--out", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "sequence gap, blocks 50..50 missing" in err and "Traceback" not in err
    # the continuous stretch before it is usable: --to 50 s (blocks 0..49)
    rc = main(
        ["identify", str(path), "--band", "2:6", "--to", "50", "--out", str(tmp_path / "o.json")]
    )
    assert rc == 0
    assert json.loads((tmp_path / "o.json").read_text())["source"]["n_samples"] == 1600
