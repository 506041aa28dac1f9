"""Every bad input a clear error (issue #13, items 8, 9, 10): one line on stderr, exit 2, no
traceback, for each of the 20 cases measured; loci files validated on load; a replay whose
recorded configuration cannot be read stops unless --alarm-config / --loci are given; predict
refuses a sweep that does not fit in memory; simulate warns when nobody subscribed; no
BrokenPipe traceback when the output is piped into ``head``."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.predictor.errors import ModelError
from flutterwatch.predictor.locifile import read_loci
from tests.commands.conftest import MODEL, ROOT, assert_one_line_error, run_cli

HEADER_ONLY_MCAP = b"\x89MCAP0\r\n"  # the 8-byte magic of an MCAP file and nothing else
SPEEDS = ["--speeds", "100:1400:100"]


@pytest.fixture(scope="module")
def bad(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("bad")
    (d / "nonutf8.json").write_bytes(b'{"name": "\xff\xfe wing"}')
    (d / "nonutf8.csv").write_bytes(b"a,b\n1,\xff\n")
    (d / "nonutf8_header.csv").write_bytes(b"\xff\xfe,b\n1,2\n")
    (d / "nested.json").write_text("[" * 100_000 + "]" * 100_000)
    model = json.loads(MODEL.read_text())
    model["structure"]["mass"][0][0] = 1e308
    (d / "mass.json").write_text(json.dumps(model))
    named = json.loads(MODEL.read_text())
    named["name"] = float("inf")  # found by the fuzz test: the loci embed the model as strict JSON
    (d / "infname.json").write_text(json.dumps(named))
    noted = json.loads(MODEL.read_text())
    noted["units"]["note"] = float("nan")  # a descriptive field the loader does not read
    (d / "nannote.json").write_text(json.dumps(noted))
    with open(d / "archive.npy", "wb") as f:  # an .npz archive under an .npy name
        np.savez(f, x=np.zeros((100, 2)))
    (d / "header.mcap").write_bytes(HEADER_ONLY_MCAP)
    (d / "schedule.json").write_text((ROOT / "docker" / "schedule.json").read_text())
    (d / "afile").write_text("not a folder")
    return d


# the 20 measured cases (issue #13, item 9) and what the one error line must name
CASES = {
    "model not UTF-8": (
        ["predict", "{d}/nonutf8.json", *SPEEDS, "--out", "{o}/l.json"],
        "not UTF-8",
    ),
    "schedule not UTF-8": (
        ["simulate", MODEL, "--schedule", "{d}/nonutf8.json", "--mcap", "{o}/s.mcap"],
        "schedule file is not UTF-8",
    ),
    "loci not UTF-8 (monitor)": (
        ["monitor", "--loci", "{d}/nonutf8.json"],
        "loci file is not UTF-8",
    ),
    "loci not UTF-8 (identify)": (
        [
            "identify",
            "{d}/archive.npy",
            "--rate",
            "100",
            "--loci",
            "{d}/nonutf8.json",
            "--airspeed",
            "3",
            "--out",
            "{o}/m.json",
        ],
        "archive",
    ),
    "loci not UTF-8 (replay)": (
        ["replay", "{d}/header.mcap", "--loci", "{d}/nonutf8.json"],
        "nothing to replay",
    ),
    "CSV not UTF-8": (
        ["identify", "{d}/nonutf8.csv", "--rate", "100", "--out", "{o}/m.json"],
        "not UTF-8",
    ),
    "CSV header not UTF-8": (
        ["identify", "{d}/nonutf8_header.csv", "--rate", "100", "--out", "{o}/m.json"],
        "not UTF-8",
    ),
    "nested model": (
        ["predict", "{d}/nested.json", *SPEEDS, "--out", "{o}/l.json"],
        "nested too deeply",
    ),
    "nested schedule": (
        ["simulate", MODEL, "--schedule", "{d}/nested.json", "--mcap", "{o}/s.mcap"],
        "nested too deeply",
    ),
    "nested loci": (["monitor", "--loci", "{d}/nested.json"], "nested too deeply"),
    "nested configuration": (
        ["replay", "{d}/header.mcap", "--config", "{d}/nested.json"],
        "nested too deeply",
    ),
    "mass 1e308 (predict)": (
        ["predict", "{d}/mass.json", *SPEEDS, "--out", "{o}/l.json"],
        "structure.mass",
    ),
    "model name Infinity (predict)": (
        ["predict", "{d}/infname.json", *SPEEDS, "--out", "{o}/l.json"],
        "name must be a string",
    ),
    "model note NaN (predict)": (
        ["predict", "{d}/nannote.json", *SPEEDS, "--out", "{o}/l.json"],
        "non-finite number",
    ),
    "mass 1e308 (simulate)": (
        ["simulate", "{d}/mass.json", "--schedule", "{d}/schedule.json", "--mcap", "{o}/s.mcap"],
        "structure.mass",
    ),
    "--speeds 0:inf:1": (
        ["predict", MODEL, "--speeds", "0:inf:1", "--out", "{o}/l.json"],
        "finite",
    ),
    "--modes 0": (["predict", MODEL, *SPEEDS, "--modes", "0", "--out", "{o}/l.json"], "--modes 0"),
    "--density 1e308": (
        ["predict", MODEL, *SPEEDS, "--density", "1e308", "--out", "{o}/l.json"],
        "--density 1e+308",
    ),
    "--density inf": (
        ["predict", MODEL, *SPEEDS, "--density", "inf", "--out", "{o}/l.json"],
        "--density inf",
    ),
    ".npz named .npy": (
        ["identify", "{d}/archive.npy", "--rate", "100", "--out", "{o}/m.json"],
        ".npz archive",
    ),
    "unwritable --out": (["predict", MODEL, *SPEEDS, "--out", "{d}/afile/l.json"], "--out"),
    "unwritable --plot": (
        ["predict", MODEL, *SPEEDS, "--out", "{o}/l.json", "--plot", "/proc/x.png"],
        "--plot",
    ),
    "unwritable --rrd": (
        ["predict", MODEL, *SPEEDS, "--out", "{o}/l.json", "--rrd", "/proc/x.rrd"],
        "--rrd",
    ),
    "header-only MCAP (replay)": (["replay", "{d}/header.mcap"], "nothing to replay"),
    "header-only MCAP (recover)": (
        ["recover", "{d}/header.mcap", "{o}/r.mcap"],
        "nothing to recover",
    ),
    "header-only MCAP (identify)": (
        ["identify", "{d}/header.mcap", "--out", "{o}/m.json"],
        "header.mcap",
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_each_measured_bad_input_is_one_line_and_exit_2(name, bad, tmp_path, capsys):
    argv, needle = CASES[name]
    argv = [str(a).format(d=bad, o=tmp_path) for a in argv]
    rc, _, err = run_cli(argv, capsys)
    assert_one_line_error(rc, err, needle)
    assert list(tmp_path.iterdir()) == [], "nothing written"


@pytest.mark.parametrize("name", ["mass 1e308 (predict)", "header-only MCAP (recover)"])
def test_the_same_from_the_shell(name, bad, tmp_path):
    """As a user runs it: the installed entry point, a real stderr."""
    argv = [str(a).format(d=bad, o=tmp_path) for a in CASES[name][0]]
    r = subprocess.run(
        [sys.executable, "-m", "flutterwatch.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert_one_line_error(r.returncode, r.stderr, CASES[name][1])


# --------------------------------------------------------------------------- loci validation
def _loci_doc(loci_file: Path) -> dict:
    return json.loads(loci_file.read_text())


@pytest.mark.parametrize(
    "damage, needle",
    [
        (
            lambda d: d["modes"][1]["damping_ratio"].__setitem__(3, None),
            "modes[1].damping_ratio[3]",
        ),
        (
            lambda d: d["modes"][1].__setitem__("damping_ratio", [None] * len(d["speeds"])),
            "modes[1].damping_ratio[0]",
        ),
        (lambda d: d["modes"][0]["frequency_rad_s"].pop(), "modes[0].frequency_rad_s has"),
        (lambda d: d.__setitem__("modes", []), "no modes"),
        (lambda d: d["modes"][0].pop("shape"), "lacks 'shape'"),
        (lambda d: d["modes"][0]["shape"].append(1.0), "modes[0].shape has"),
        (lambda d: d["modes"][2].__setitem__("mode", 1), "distinct"),
        (lambda d: d["speeds"].__setitem__(0, None), "speeds[0]"),
        (lambda d: d.__setitem__("density", float("nan")), "density"),
        (lambda d: d["modes"][0]["shapes_real"].pop(), "shapes_real must be"),
        (lambda d: d["modes"][0]["shapes_imag"][0].__setitem__(0, "x"), "shapes_imag[0][0]"),
    ],
)
def test_loci_files_are_validated_on_load(loci_file, tmp_path, damage, needle, capsys):
    doc = copy.deepcopy(_loci_doc(loci_file))
    damage(doc)
    bad = tmp_path / "loci.json"
    bad.write_text(json.dumps(doc))  # NaN written as NaN: json allows it on this side
    with pytest.raises(ModelError, match=None) as info:
        read_loci(bad)
    assert needle in str(info.value) and str(bad) in str(info.value)
    rc, _, err = run_cli(["monitor", "--loci", bad, "--duration", "1"], capsys)
    assert_one_line_error(rc, err, needle)


def test_a_sound_loci_file_loads_with_every_mode(loci_file):
    loci = read_loci(loci_file)
    assert len(loci.modes) == 10 and all(np.all(np.isfinite(m.damping_ratio)) for m in loci.modes)


# --------------------------------------------------------------------------- predict memory
def test_predict_refuses_a_sweep_larger_than_the_free_memory(tmp_path, capsys, monkeypatch):
    from flutterwatch.commands import predict

    monkeypatch.setattr(predict, "available_memory_bytes", lambda: 8 * 2**20)  # 8 MiB free
    rc, _, err = run_cli(
        ["predict", MODEL, "--speeds", "100:1400:1", "--out", tmp_path / "l.json"], capsys
    )
    assert_one_line_error(rc, err, "1301 speeds need about", "GiB are free")
    assert not (tmp_path / "l.json").exists()
    monkeypatch.setattr(predict, "available_memory_bytes", lambda: 64 * 2**30)
    rc, _, err = run_cli(["predict", MODEL, *SPEEDS, "--out", tmp_path / "l.json"], capsys)
    assert rc == 0, err


# --------------------------------------------------------------------------- replay configuration
def _session(path: Path, meta: dict | None, *, loci: bytes | None = None) -> Path:
    """The replay feed's first 300 values, with ``meta`` as the recorded metadata."""
    from flutterwatch.service import wire
    from flutterwatch.service.recording.writer import SessionWriter
    from tests.replay.feed import messages

    keys = wire.Keys("flutterwatch", "t")
    att = {"loci.json": ("application/json", loci)} if loci else None
    with SessionWriter(path, metadata=meta, attachments=att) as sink:
        for i, (stream, v) in enumerate(messages(2, "pub", 10**10)):
            if i > 300:
                break
            sink.write(keys.key(stream), v, 10**10 + i)
    return path


def _meta(**kw: str) -> dict:
    base = {
        "run_id": "m",
        "prefix": "flutterwatch",
        "aircraft": "t",
        "loci_file": "",
        "config_file": "",
        "pipeline_json": json.dumps({}),
        "zenoh_json": "{}",
    }
    return {"flutterwatch.config": {**base, **kw}}


def test_a_replay_with_an_unreadable_recorded_configuration_stops(tmp_path, capsys):
    s = _session(tmp_path / "s.mcap", _meta(pipeline_json="{not json"))
    rc, _, err = run_cli(["replay", s, "--quiet"], capsys)
    assert_one_line_error(rc, err, "pipeline_json", "--alarm-config")
    cfg = tmp_path / "c.json"
    cfg.write_text("{}")
    rc, _, err = run_cli(["replay", s, "--quiet", "--alarm-config", cfg], capsys)
    assert rc == 0, err


def test_a_replay_whose_recorded_loci_are_lost_stops_unless_given(tmp_path, capsys, loci_file):
    s = _session(tmp_path / "s.mcap", _meta(loci_file="/data/loci.json"), loci=None)
    rc, _, err = run_cli(["replay", s, "--quiet"], capsys)
    assert_one_line_error(rc, err, "loci.json", "--loci")
    rc, _, err = run_cli(["replay", s, "--quiet", "--loci", loci_file], capsys)
    assert rc == 0, err


def test_a_monitor_session_without_its_metadata_stops(tmp_path, capsys):
    from flutterwatch.service import wire
    from flutterwatch.service.recording.writer import SessionWriter
    from tests.replay.feed import messages

    path = tmp_path / "s.mcap"
    with SessionWriter(path) as sink:  # a monitor's session whose configuration record is lost
        for i, (stream, v) in enumerate(messages(2, "pub", 10**10)):
            if i > 300:
                break
            sink.write(f"flutterwatch/t/{stream}", v, 10**10 + i)
        est = wire.EstimateMsg(
            run_id="m",
            seq=0,
            time_ns=10**10,
            test_point_id="",
            airspeed_eas_m_s=80.0,
            window="sliding",
            window_start_ns=10**10,
            window_end_ns=10**10 + 1,
            modes=(),
            quality=(),
        )
        sink.write("flutterwatch/t/estimate", est, 10**10 + 400)
    rc, _, err = run_cli(["replay", path, "--quiet"], capsys)
    assert_one_line_error(rc, err, "recorded by a monitor", "--alarm-config")


def test_a_session_never_seen_by_a_monitor_replays_with_the_defaults(tmp_path, capsys):
    s = _session(tmp_path / "s.mcap", None)  # e.g. written by `simulate --mcap`
    rc, _, err = run_cli(["replay", s, "--quiet"], capsys)
    assert rc == 0, err


# --------------------------------------------------------------------------- simulate, pipes
def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_simulate_warns_when_nobody_subscribed(tmp_path):
    from tests.service.sources.conftest import short_schedule

    sched = tmp_path / "schedule.json"
    sched.write_text(json.dumps(short_schedule(dwell_s=1.0, acceleration_s=0.5)))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flutterwatch.cli",
            "simulate",
            str(MODEL),
            "--schedule",
            str(sched),
            "--sensors",
            "s5_h1,s5_h3",
            "--wait",
            "0",
            "--as-fast-as-possible",
            "--listen",
            f"tcp/127.0.0.1:{_free_port()}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"},
    )
    assert r.returncode == 0, r.stderr
    assert "warning: nobody subscribed" in r.stderr and "Traceback" not in r.stderr


def test_no_broken_pipe_traceback_into_head(tmp_path):
    cmd = (
        f"{sys.executable} -m flutterwatch.cli predict {MODEL} --speeds 100:1400:10 --out "
        f"{tmp_path}/l.json | head -1"
    )
    r = subprocess.run(
        ["bash", "-o", "pipefail", "-c", cmd],
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert r.stdout.startswith("BAH") and r.stdout.count("\n") == 1
    assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr, r.stderr
    assert r.returncode == 0
