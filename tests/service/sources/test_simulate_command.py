"""`flutterwatch simulate` end to end: a publisher process, a subscriber here, MCAP, truth, errors.

The publisher is the real command in a child process (``python -m flutterwatch.cli simulate``); the
subscriber is :class:`flutterwatch.service.sources.zenoh_source.ZenohSource` on 127.0.0.1 (peer mode, no
scouting). Exact comparisons (bit for bit) are between encodings of the same samples; the unit
conversion is checked against the simulator's float64 output to float32 rounding.
"""

from __future__ import annotations

import json
import math
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from flutterwatch import cli
from flutterwatch.predictor.model import load_model
from flutterwatch.service import wire
from flutterwatch.service.pipeline import is_end_of_stream
from flutterwatch.service.recording.reader import read_session
from flutterwatch.service.sources.simulator import FlightPlan, SimulatorSource, parse_sensors
from flutterwatch.service.sources.zenoh_source import ZenohSource
from flutterwatch.service.transport import ZenohConfig, open_session
from flutterwatch.simulator.schedule import TruthDeviation, schedule_from_dict, schedule_to_dict
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import (
    channels,
    model_system_factory,
    schedule_truth,
    simulate_schedule,
    truth_to_dict,
)
from tests.service.sources.conftest import (
    BAH,
    FT_M,
    SENSORS,
    SLUG_FT3_KG_M3,
    free_port,
    run_simulate,
    short_schedule,
    spawn_simulate,
)

FS = 512.0
BLOCK = 64  # the default, rate / 8
TOTAL = 5120  # 10 s of flight at 512 Hz (4 s + 2 s + 4 s)


def one_blas_thread() -> Any:
    """The BLAS thread count of the command's process (``OPENBLAS_NUM_THREADS=1``). The response
    is the same in distribution with any count, but not bit for bit: the stationary initial
    state is drawn through a factor of an ill-conditioned Lyapunov solution, which BLAS rounding
    moves by ~1e-5 relative (measured on the BAH wing: 1 against 2 threads). Without this the
    comparison depended on whether an earlier test had left this process at one thread."""
    return threadpool_limits(limits=1, user_api="blas")


def session_values(path: Path) -> list[tuple[str, Any, Any]]:
    """(stream, value, message) of a session file, in file (log-time) order."""
    reader = read_session(path, on_damage="raise")
    out = []
    for m, v in reader.values():
        out.append((m.topic.rsplit("/", 1)[1], v, m))
    return out


def of(values: list[tuple[str, Any, Any]], stream: str) -> list[Any]:
    return [v for s, v, _ in values if s == stream]


@pytest.fixture(scope="module")
def mcap_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The short schedule written straight to MCAP (no zenoh), seed 3, as fast as possible."""
    tmp = tmp_path_factory.mktemp("mcap_run")
    sch = tmp / "schedule.json"
    sch.write_text(json.dumps(short_schedule()))
    out = tmp / "run.mcap"
    truth = tmp / "truth.json"
    r = run_simulate(
        tmp,
        sch,
        "--mcap",
        str(out),
        "--as-fast-as-possible",
        "--seed",
        "3",
        "--truth",
        str(truth),
        "--aircraft",
        "t1",
    )
    assert r.returncode == 0, r.stderr
    return {
        "path": out,
        "values": session_values(out),
        "stdout": r.stdout,
        "stderr": r.stderr,
        "truth": truth,
        "schedule": sch,
    }


def collect_until_end(source: ZenohSource, proc: Any, timeout_s: float = 90.0) -> list[Any]:
    """Everything received until the end-of-stream status, then 0.3 s more (late stragglers)."""
    got: list[Any] = []
    deadline = time.monotonic() + timeout_s
    end_seen = None
    while time.monotonic() < deadline:
        r = source.get(timeout=0.2)
        if r is not None:
            got.append(r)
            if r.stream == "status" and is_end_of_stream(r.value):
                end_seen = time.monotonic()
        if end_seen is not None and time.monotonic() - end_seen > 0.3:
            return got
        if r is None and proc.poll() is not None and end_seen is None:
            break
    out, err = proc.communicate(timeout=10)
    pytest.fail(
        f"no end-of-stream status; got {len(got)} values; stdout {out[-500:]}; stderr {err[-2000:]}"
    )


def test_zenoh_frames_all_arrive_in_order_bit_identical_to_mcap(tmp_path, schedule_file, mcap_run):
    ep = f"tcp/127.0.0.1:{free_port()}"
    keys = wire.Keys("flutterwatch", "t1")
    both = tmp_path / "both.mcap"
    with (
        open_session(ZenohConfig(listen=(ep,))) as s,
        ZenohSource(
            s,
            keys,
            ("accel", "flight", "status"),
            maxsize=100_000,
            on_full="block",
            drop_disordered=False,
        ) as source,
    ):
        proc = spawn_simulate(
            tmp_path,
            schedule_file,
            "--speedup",
            "50",
            "--connect",
            ep,
            "--aircraft",
            "t1",
            "--seed",
            "3",
            "--mcap",
            str(both),
        )
        got = collect_until_end(source, proc)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    stats = source.stats()
    assert stats.decode_error_total == 0
    for stream in ("accel", "flight", "status"):
        seqs = [r.value.seq for r in got if r.stream == stream]
        assert seqs == list(range(len(seqs))), f"{stream}: every value, in order"
        assert stats.sequence[stream].gaps == 0
    accel = [r for r in got if r.stream == "accel"]
    assert len(accel) == TOTAL // BLOCK
    assert sum(r.value.n_samples for r in accel) == TOTAL

    # the same run written to MCAP at the same time: identical bytes, stream by stream
    recorded = session_values(both)
    for stream in ("accel", "flight", "status"):
        sent = [m.data for s_, _, m in recorded if s_ == stream]
        assert [r.payload for r in got if r.stream == stream] == sent, stream

    # a separate run with the same seed (MCAP only, unpaced): the same samples, bit for bit;
    # only the run id and the wall-clock epoch of the sample clock differ
    other = of(mcap_run["values"], "accel")
    assert len(other) == len(accel)
    t_a, t_b = accel[0].value.t0_ns, other[0].t0_ns
    for r, b in zip(accel, other):
        a = r.value
        assert a.samples.tobytes() == b.samples.tobytes()
        assert (a.seq, a.fs_hz, a.channels, a.units) == (b.seq, b.fs_hz, b.channels, b.units)
        assert a.t0_ns - t_a == b.t0_ns - t_b
    assert accel[0].value.run_id != other[0].run_id, "a new run id per start"
    assert {r.value.run_id for r in got} == {accel[0].value.run_id}


def test_samples_are_the_simulated_response_in_si_units(mcap_run):
    """ft/s^2 -> m/s^2 by 0.3048, channel order as given, block timing exact."""
    model = load_model(BAH)
    sch = schedule_from_dict(short_schedule())
    labels = SENSORS.split(",")
    with one_blas_thread():  # as the command's process (conftest.env)
        blocks = simulate_schedule(
            model_system_factory(model, sch.truth),
            sch,
            channels(labels),
            SensorConfig(fs_hz=FS),
            seed=3,
            block_size=4096,
        )
        ft = np.concatenate([b.samples for b in blocks]).astype(np.float64)
    accel = of(mcap_run["values"], "accel")
    m = np.concatenate([a.samples for a in accel]).astype(np.float64)
    assert m.shape == ft.shape == (TOTAL, len(labels))
    # one float32 rounding of (float32 ft value x 0.3048): relative error <= 2^-24
    assert np.all(np.abs(m - ft * FT_M) <= 2.0**-24 * np.abs(ft * FT_M) + 1e-30)
    assert np.max(np.abs(m)) > 0.1, "the sweep and turbulence excite the wing (m/s^2)"
    assert accel[0].channels == tuple(f"{lab}.acc" for lab in labels)
    assert set(accel[0].units) == {"m/s^2"}
    t0 = accel[0].t0_ns
    assert [a.t0_ns - t0 for a in accel] == [
        k * BLOCK * 1_000_000_000 // 512 for k in range(len(accel))
    ]


def test_flight_state_units_and_test_points_follow_the_schedule(mcap_run):
    spec = short_schedule()
    p1, p2 = spec["points"]
    flights = of(mcap_run["values"], "flight")
    accel = of(mcap_run["values"], "accel")
    t0 = accel[0].t0_ns
    assert flights[0].time_ns == t0
    seen = set()
    for f in flights:
        tau = (f.time_ns - t0) * 1e-9
        if tau < 4.0:
            v, rho, name = p1["airspeed"], p1["density"], "TP1"
        elif tau >= 6.0:
            v, rho, name = p2["airspeed"], p2["density"], "TP2"
        else:  # 4 constant-speed steps of 0.5 s at the step mid-points, density interpolated
            frac = (math.floor((tau - 4.0) / 0.5) + 0.5) / 4
            v = p1["airspeed"] + frac * (p2["airspeed"] - p1["airspeed"])
            rho = p1["density"] + frac * (p2["density"] - p1["density"])
            name = ""
        seen.add(name)
        assert f.test_point_id == name, tau
        # conversions are products of exact unit factors: agreement to rounding (1e-12)
        assert f.airspeed_true_m_s == pytest.approx(v * FT_M, rel=1e-12), tau
        assert f.density_kg_m3 == pytest.approx(rho * SLUG_FT3_KG_M3, rel=1e-12), tau
        eas = f.airspeed_true_m_s * math.sqrt(f.density_kg_m3 / 1.225)
        assert f.airspeed_eas_m_s == pytest.approx(eas, rel=1e-12)
    assert seen == {"TP1", "TP2", ""}
    # every change of condition is at its sample: flight states at 0, 4 s, 4.5 .. 6 s
    change_s = [(f.time_ns - t0) * 1e-9 for f in flights]
    for t in (4.0, 4.5, 5.0, 5.5, 6.0):
        assert any(abs(c - t) < 1e-9 for c in change_s), t
    # TP1 at the reference density 0.002378 slug/ft^3 = 1.2256 kg/m^3: ISA altitude ~ -5 m,
    # speed of sound 340.3 m/s; TP2 at 0.0015 slug/ft^3 = 0.7731 kg/m^3: ~4.5 km, a ~ 322 m/s
    f1 = next(f for f in flights if f.test_point_id == "TP1")
    f2 = next(f for f in flights if f.test_point_id == "TP2")
    assert -20 < f1.altitude_m < 0 and f1.mach == pytest.approx(152.4 / 340.3, rel=1e-3)
    assert 4000 < f2.altitude_m < 5000 and 198.12 / 325 < f2.mach < 198.12 / 320


def test_mcap_reads_back_complete_with_end_marker_metadata_and_truth(mcap_run):
    reader = read_session(mcap_run["path"], on_damage="raise")
    assert reader.report.complete
    assert set(reader.topics) == {
        "flutterwatch/t1/accel",
        "flutterwatch/t1/flight",
        "flutterwatch/t1/status",
    }
    values = mcap_run["values"]
    stream, last, _ = values[-1]
    assert stream == "status" and is_end_of_stream(last)
    payload = last.payload()
    accel = of(values, "accel")
    assert payload["event"] == "end_of_stream" and payload["complete"] is True
    assert payload["run_id"] == accel[0].run_id == reader.metadata["flutterwatch.source"]["run_id"]
    assert payload["accel_blocks"] == len(accel) and payload["samples"] == TOTAL
    assert payload["flight_states"] == len(of(values, "flight"))
    logs = [m.log_time_ns for _, _, m in values]
    assert logs == sorted(logs)
    # log time: the end of the block on the sample clock (when its last sample exists)
    for _, v, m in values:
        if isinstance(v, wire.AccelBlock):
            assert m.log_time_ns == v.end_ns and m.publish_time_ns == v.t0_ns
    att = {a.name: a.data for a in reader.attachments}
    assert json.loads(att["truth.json"]) == json.loads(mcap_run["truth"].read_text())
    # one progress line per test point
    lines = mcap_run["stderr"].splitlines()  # the log lines
    assert [ln.split("] ")[1].split(":")[0] for ln in lines if "] TP" in ln] == ["TP1", "TP2"]


def test_truth_file_is_schedule_truth_of_the_deviated_aircraft(tmp_path, schedule_file):
    out = tmp_path / "truth.json"
    r = run_simulate(
        tmp_path,
        schedule_file,
        "--mcap",
        str(tmp_path / "x.mcap"),
        "--as-fast-as-possible",
        "--truth",
        str(out),
        "--stiffness-scale",
        "0.9",
        "--added-damping",
        "0.01",
        "--block",
        "100",
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    model = load_model(BAH)
    deviation = TruthDeviation(stiffness_scale=0.9, added_damping_ratio=0.01)
    sch = schedule_from_dict(
        {**short_schedule(), "truth": {"stiffness_scale": 0.9, "added_damping_ratio": 0.01}}
    )
    expected = truth_to_dict(schedule_truth(model_system_factory(model, deviation), sch))
    assert doc["truth"] == json.loads(json.dumps(expected))  # exact, through JSON
    assert doc["schedule"] == json.loads(json.dumps(schedule_to_dict(sch)))
    assert doc["units"]["length"] == "ft" and doc["seed"] == 0
    # and it is not the predicted aircraft's truth: softer (K x 0.9), more damped (+0.01)
    nominal = truth_to_dict(schedule_truth(model_system_factory(model), sch))
    f_dev = doc["truth"][0]["modes"][0]["natural_frequency_rad_s"]
    f_nom = nominal[0]["modes"][0]["natural_frequency_rad_s"]
    assert 0.9 < f_dev / f_nom < 0.99
    # --block 100: 51 blocks of 100 and one of 20
    accel = of(session_values(tmp_path / "x.mcap"), "accel")
    assert [a.n_samples for a in accel] == [100] * 51 + [20]


def test_block_size_does_not_change_the_samples(tmp_path, schedule_file, mcap_run):
    out = tmp_path / "b100.mcap"
    r = run_simulate(
        tmp_path,
        schedule_file,
        "--mcap",
        str(out),
        "--as-fast-as-possible",
        "--seed",
        "3",
        "--block",
        "100",
    )
    assert r.returncode == 0, r.stderr
    a = np.concatenate([b.samples for b in of(session_values(out), "accel")])
    b = np.concatenate([b.samples for b in of(mcap_run["values"], "accel")])
    assert a.tobytes() == b.tobytes()


def test_in_process_source_gives_the_same_stream(mcap_run):
    model = load_model(BAH)
    plan = FlightPlan(
        model,
        schedule_from_dict(short_schedule()),
        parse_sensors(SENSORS, model),
        SensorConfig(fs_hz=FS),
        seed=3,
        block_size=BLOCK,
    )
    recorded = mcap_run["values"]
    t0 = of(recorded, "accel")[0].t0_ns
    with one_blas_thread():  # as the command's process (conftest.env)
        got = list(SimulatorSource(plan, keys=wire.Keys("flutterwatch", "t1"), t0_ns=t0))
    assert [r.stream for r in got] == [s for s, _, _ in recorded]
    assert all(r.check.verdict in ("first", "ok") for r in got)
    assert is_end_of_stream(got[-1].value)
    for r, (_, v, m) in zip(got, recorded):
        if r.stream == "accel":
            assert r.value.samples.tobytes() == v.samples.tobytes()
            assert r.log_time_ns == m.log_time_ns and r.value.t0_ns == v.t0_ns
        elif r.stream == "flight":
            assert (r.value.time_ns, r.value.airspeed_true_m_s, r.value.test_point_id) == (
                v.time_ns,
                v.airspeed_true_m_s,
                v.test_point_id,
            )


def test_interrupt_stops_cleanly_publisher_closed_mcap_finished(tmp_path):
    sch = tmp_path / "long.json"
    sch.write_text(json.dumps(short_schedule(dwell_s=60.0)))
    out = tmp_path / "cut.mcap"
    proc = spawn_simulate(
        tmp_path, sch, "--listen", f"tcp/127.0.0.1:{free_port()}", "--wait", "0", "--mcap", str(out)
    )
    assert proc.stderr is not None
    deadline = time.monotonic() + 60
    for line in proc.stderr:  # the first test point has started (a log line)
        if "] TP1:" in line or time.monotonic() > deadline:
            break
    time.sleep(0.6)  # a few blocks at real time
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "stopped" in err
    values = session_values(out)  # on_damage="raise": the file is finished and indexed
    accel = of(values, "accel")
    assert 1 <= len(accel) < 60 * FS / BLOCK
    assert [a.seq for a in accel] == list(range(len(accel)))
    stream, last, _ = values[-1]
    assert stream == "status" and is_end_of_stream(last)
    assert last.payload()["complete"] is False and last.payload()["accel_blocks"] == len(accel)


def test_unstable_test_point_is_announced(tmp_path):
    spec = {"points": [{"airspeed": 1500.0, "dwell_s": 0.5, "name": "BEYOND"}]}
    sch = tmp_path / "beyond.json"
    sch.write_text(json.dumps(spec))
    r = run_simulate(tmp_path, sch, "--mcap", str(tmp_path / "u.mcap"), "--as-fast-as-possible")
    assert "warning: test point BEYOND (1500): damping ratio -" in r.stderr


def _errors(stderr: str) -> int:
    """Error lines among the log lines; a Python or numpy warning counts as an error here."""
    lines = stderr.splitlines()
    assert not any("Warning" in ln or "Traceback" in ln for ln in lines), stderr
    assert all(ln.startswith("flutterwatch simulate: ") for ln in lines), stderr
    return sum(": error: " in ln for ln in lines)


def test_unstable_point_in_turbulence_overflows_with_one_clear_error(tmp_path):
    spec = {
        "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},
        "points": [{"airspeed": 1500.0, "dwell_s": 200.0, "name": "BEYOND"}],
    }
    sch = tmp_path / "beyond.json"
    sch.write_text(json.dumps(spec))
    out = tmp_path / "u.mcap"
    r = run_simulate(tmp_path, sch, "--mcap", str(out), "--as-fast-as-possible")
    assert r.returncode == 2
    assert _errors(r.stderr) == 1 and "use --start-at-rest" in r.stderr, r.stderr
    assert not out.exists()
    r = run_simulate(tmp_path, sch, "--mcap", str(out), "--as-fast-as-possible", "--start-at-rest")
    assert r.returncode == 2
    assert _errors(r.stderr) == 1, r.stderr  # one error line, no numpy overflow warnings either
    assert "overflowed at t = " in r.stderr and "test point BEYOND" in r.stderr
    values = session_values(out)  # finished despite the error
    stream, last, _ = values[-1]
    assert stream == "status" and last.payload()["complete"] is False
    assert "ComputationError" in last.payload()["reason"]


BAD_CASES = [
    # (arguments after the model, text expected in the one-line error)
    (["--schedule", "{missing}"], "cannot read schedule file"),
    (["--schedule", "{notjson}"], "not valid JSON"),
    (["--schedule", "{baddwell}"], "schedule.points[0].dwell_s must be > 0"),
    (["--schedule", "{badexciter}"], "s9_h3"),
    (["--schedule", "{good}", "--sensors", "s1_h1,s9_h1"], "s9_h1 not in the model"),
    (["--schedule", "{good}", "--sensors", "s1_h1.foo"], "suffix must be .acc, .vel or .disp"),
    (["--schedule", "{good}", "--sensors", ","], "--sensors is empty"),
    (["--schedule", "{good}", "--speedup", "0"], "--speedup 0.0 must be > 0"),
    (["--schedule", "{good}", "--block", "0"], "block size 0 must be an integer"),
    (["--schedule", "{good}", "--rate", "-5"], "fs_hz must be a finite number > 0"),
    (["--schedule", "{good}", "--mode", "client"], "--mode client needs --connect"),
    (["--schedule", "{good}", "--connect", "localhost"], "must look like 'tcp/HOST:PORT'"),
    (["--schedule", "{good}", "--stiffness-scale", "-1"], "truth.stiffness_scale must be"),
]


@pytest.mark.parametrize("extra,message", BAD_CASES)
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys, extra, message):
    files = {
        "missing": tmp_path / "nope.json",
        "notjson": tmp_path / "bad.json",
        "baddwell": tmp_path / "dwell.json",
        "badexciter": tmp_path / "exc.json",
        "good": tmp_path / "good.json",
    }
    files["notjson"].write_text("{points: [")
    spec = short_schedule()
    files["good"].write_text(json.dumps(spec))
    bad = json.loads(json.dumps(spec))
    bad["points"][0]["dwell_s"] = -1
    files["baddwell"].write_text(json.dumps(bad))
    bad = json.loads(json.dumps(spec))
    bad["points"][0]["excitation"]["at"] = ["s9_h3"]
    files["badexciter"].write_text(json.dumps(bad))
    argv = [
        "simulate",
        str(BAH),
        *(a.format(**files) for a in extra),
        "--mcap",
        str(tmp_path / "never.mcap"),
    ]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flutterwatch simulate: error: "), err
    assert message in err, err
    assert not (tmp_path / "never.mcap").exists(), "nothing written on bad input"


def test_bad_model_in_a_child_process_has_no_traceback(tmp_path, schedule_file):
    r = run_simulate(
        tmp_path, schedule_file, "--mcap", str(tmp_path / "m.mcap"), "--as-fast-as-possible"
    )
    assert r.returncode == 0, r.stderr  # the control: the good model runs
    argv = ["--schedule", str(schedule_file), "--mcap", str(tmp_path / "n.mcap")]
    import subprocess
    import sys

    from tests.service.sources.conftest import ROOT, env

    bad_model = tmp_path / "model.json"
    bad_model.write_text(json.dumps({"units": {"length": "ft"}}))
    for model in (tmp_path / "absent.json", bad_model):
        p = subprocess.run(
            [sys.executable, "-m", "flutterwatch.cli", "simulate", str(model), *argv],
            cwd=ROOT,
            env=env(tmp_path),
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert p.returncode == 2 and "Traceback" not in p.stderr
        assert p.stderr.count("\n") == 1 and p.stderr.startswith("flutterwatch simulate: error:")
