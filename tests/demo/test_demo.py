"""`flutterwatch demo`: the README's command end to end, Ctrl-C clean-up, child failure, pieces.

The full demo runs **exactly the command of README.md's set-up block** (parsed from the file),
with the working directory set to a temporary folder instead of the repository: the command is
unchanged (``.venv/bin/flutterwatch demo``, its default ``--out out/demo``), the folder holds a
symbolic link ``.venv`` to the repository's environment, so the relative path resolves to the same
installed console script, and the outputs land in ``TMP/out/demo`` rather than over a user's own
``out/demo`` in the checkout. (Redirecting ``--out`` would change the command; running it in the
checkout would clobber earlier results.)

Facts of the demo used below (``flutterwatch/demo.py``): the BAH wing's predicted first flutter is
mode 2 at 1154.8 ft/s (352.1 m/s EAS at the model's reference density); seven test points,
600-1100 ft/s, 90 s each with 10 s accelerations: 690 s of flight at 512 Hz in blocks of 64, i.e.
690 * 512 / 64 = 5520 accelerometer blocks of 10 channels.
"""

from __future__ import annotations

import json
import math
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.demo import (
    SPEEDS_FT_S,
    DemoConfig,
    demo_schedule,
    eas_m_s,
    final_table,
    monitor_config,
)
from flutterwatch.service.config import load_config
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.wire import SEA_LEVEL_DENSITY_KG_M3
from flutterwatch.simulator.schedule import schedule_from_dict

ROOT = Path(__file__).resolve().parents[2]
N_BLOCKS = 5520  # 690 s of flight * 512 Hz / 64 samples per block
BLOCK = 64
N_CHANNELS = 10


def readme_setup_commands() -> list[str]:
    """The command lines of the fenced block under README's 'Set up and run (fresh machine)'."""
    text = (ROOT / "README.md").read_text()
    m = re.search(
        r"^## Set up and run \(fresh machine\)\s*\n(.*?)(?=^## )", text, re.DOTALL | re.MULTILINE
    )
    assert m, "README.md has no '## Set up and run (fresh machine)' section"
    block = re.search(r"^```[^\n]*\n(.*?)^```", m.group(1), re.DOTALL | re.MULTILINE)
    assert block, "no fenced command block in the set-up section"
    return [ln.strip() for ln in block.group(1).splitlines() if ln.strip()]


def child_env(tmp: Path) -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "XDG_CONFIG_HOME": str(tmp / "xdg"),
        "XDG_DATA_HOME": str(tmp / "xdg"),
        "XDG_CACHE_HOME": str(tmp / "xdg"),
    }


def prepare_cwd(tmp: Path, argv: list[str]) -> None:
    """Make the command's relative executable resolve from ``tmp`` as from the repository."""
    exe = Path(argv[0])
    if exe.is_absolute() or len(exe.parts) == 1:
        return  # on PATH or absolute: nothing to do
    top = exe.parts[0]
    if (ROOT / top).exists():
        (tmp / top).symlink_to(ROOT / top)
    else:  # e.g. the suite runs from another environment: the same CLI through this interpreter
        (tmp / exe).parent.mkdir(parents=True)
        (tmp / exe).write_text(
            f'#!/bin/sh\nexec {shlex.quote(sys.executable)} -m flutterwatch.cli "$@"\n'
        )
        (tmp / exe).chmod(0o755)


def group_members(pgids: list[int]) -> list[str]:
    """Processes (pid, state, command) still alive in any of these process groups."""
    alive = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # state ppid pgrp ...
        if int(fields[2]) in pgids and fields[0] != "Z":
            alive.append(f"{d.name} {fields[0]} {(d / 'cmdline').read_bytes()[:120]!r}")
    return alive


def child_pids(stdout: str) -> list[int]:
    return [int(p) for p in re.findall(r"started \(pid (\d+)\)", stdout)]


# ------------------------------------------------------------------------------- the full demo


@pytest.fixture(scope="module")
def readme_demo(tmp_path_factory: pytest.TempPathFactory) -> dict:
    commands = readme_setup_commands()
    assert len(commands) >= 2, commands
    line = commands[1]  # the second command of the set-up block runs the demo
    argv = shlex.split(line)
    assert argv[0].endswith("flutterwatch") and argv[1] == "demo", line
    tmp = tmp_path_factory.mktemp("readme_demo")
    prepare_cwd(tmp, argv)
    t0 = time.monotonic()
    r = subprocess.run(
        argv, check=False, cwd=tmp, env=child_env(tmp), capture_output=True, text=True, timeout=420
    )
    out = argv[argv.index("--out") + 1] if "--out" in argv else "out/demo"
    return {"line": line, "run": r, "dir": tmp / out, "wall_s": time.monotonic() - t0}


@pytest.mark.slow
def test_readme_demo_command_succeeds_and_the_trend_alarm_fires_before_flutter(readme_demo):
    r = readme_demo["run"]
    assert r.returncode == 0, (readme_demo["line"], r.stdout[-3000:], r.stderr[-3000:])
    d = readme_demo["dir"]
    for name in (
        "loci.json",
        "session.mcap",
        "session.rrd",
        "report.json",
        "monitor.log",
        "source.log",
        "schedule.json",
        "monitor-config.json",
    ):
        assert (d / name).is_file(), name
    loci = json.loads((d / "loci.json").read_text())
    first = min(loci["flutter"], key=lambda f: f["speed"])
    assert first["mode"] == 2
    # the flutter speed from the loci file, in m/s with its own conversion factor; the alarms
    # speak EAS: at the loci's density (0.002378 slug/ft^3 = 1.2256 kg/m^3) EAS = 1.00023 TAS
    rho = loci["density"] * 14.593902937206364 / 0.3048**3
    v_flutter = first["speed"] * loci["speed_m_s"] * math.sqrt(rho / SEA_LEVEL_DENSITY_KG_M3)
    assert v_flutter == pytest.approx(352.1, abs=0.5)

    report = json.loads((d / "report.json").read_text())
    assert report["format"] == "flutterwatch-report"
    assert report["units"]["airspeed_eas_m_s"].startswith("m/s")
    assert [t["id"] for t in report["test_points"]] == [f"TP{k + 1}" for k in range(7)]
    trend = [a for a in report["alarms"] if a["kind"] == "trend"]
    assert trend, report["alarms"]
    assert trend[0]["mode"] == 2
    assert trend[0]["airspeed_eas_m_s"] < v_flutter
    # and not just below: with a planned test point still to go before flutter (the TP4 caution
    # at 292.7 m/s on seeds 1-4; TP6 at 323.2 m/s is the second-last point below flutter)
    assert trend[0]["airspeed_eas_m_s"] <= 323.2 + 1.0
    # every test point identified mode 2 within 3 % of its predicted frequency (sigma_f / f is
    # ~0.5 % with 90 s of response, so 3 % is 6 sigma: a wrong mode, not noise, fails it)
    for tp in report["test_points"]:
        # every estimate names its method, and the test point lists them (issue 19); the
        # demo's 50 lbf sweep is drowned by the turbulence (coherence < 0.5): no input-output
        # fit, flagged; the output-only SSI-COV gives mode 2 once per test point
        assert tp["methods"] == sorted({m["method"] for m in tp["modes"]}), tp
        assert set(tp["methods"]) <= {"ssi-cov", "io-lscf", "era"}, tp
        assert any(q.startswith("io_low_coherence:") for q in tp["quality"]), tp["quality"]
        m2 = [m for m in tp["modes"] if m["predicted_mode"] == 2 and m["method"] == "ssi-cov"]
        assert len(m2) == 1, tp
        assert m2[0]["frequency_hz"] == pytest.approx(m2[0]["predicted_frequency_hz"], rel=0.03)
    # nothing lost between the two processes
    src = report["ingest"]["source"]
    assert src["queue_drops"] == {} and src["sequence"]["accel"]["gaps"] == 0
    # go / no-go (issue 14): go after every test point below 0.7 of the flutter speed, no-go
    # after the first trend warning
    verdict = {d["test_point_id"]: d for d in report["decisions"]}
    assert list(verdict) == [f"TP{k + 1}" for k in range(7)]
    for tp in report["test_points"]:
        if tp["airspeed_eas_m_s"] < 0.7 * v_flutter:
            assert verdict[tp["id"]]["decision"] == "go", verdict[tp["id"]]
    first_warning = next(a for a in trend if a["level"] == "warning")
    assert verdict[first_warning["test_point_id"]]["decision"] == "no-go"
    # the flutter margin: mode 2's partner (mode 1) cannot be identified, said once
    assert len(report["notes"]) == 1 and "partner mode 1 of mode 2" in report["notes"][0]
    # the model embedded in the loci updated after every point: the simulated aircraft is the
    # model, so mode 2's updated flutter speed stays within its sigma of the prediction while
    # the sigma shrinks (more measurements, nearer flutter)
    upd = [
        f for f in report["flutter_estimates"] if f["method"] == "model_update" and f["mode"] == 2
    ]
    assert [f["test_point"] for f in upd] == [f"TP{k + 1}" for k in range(7)]
    for f in upd:
        assert abs(f["flutter_speed_eas_m_s"] - v_flutter) <= f["flutter_speed_std_eas_m_s"], f
    assert upd[-1]["flutter_speed_std_eas_m_s"] < upd[0]["flutter_speed_std_eas_m_s"]

    # the printed progress and final table
    stdout = r.stdout
    assert "  source  | " in stdout and "  monitor | " in stdout
    # the final table is replay's table: a row per test point (id, end time, EAS), the alarms
    for k in range(1, 8):
        assert re.search(rf"^TP{k}\s+\d+\.\d\s+\d+\.\d\s+2\s", stdout, re.MULTILINE), (
            f"TP{k} row missing"
        )
    assert re.search(r"^(caution|warning)\s+trend\s+2\s", stdout, re.MULTILINE)
    assert "predicted flutter: mode 2 at 352.1 m/s EAS" in stdout
    # no garbled lines: every line is the demo's, a prefixed child's, or the table's
    for ln in stdout.splitlines():
        assert not ln or ln.startswith(
            (
                "flutterwatch demo:",
                "  source  | ",
                "  monitor | ",
                "  ",
                "Test points",
                "test point",
                "-----",
                "TP",
                "Alarms raised",
                "level",
                "caution",
                "warning",
                "predicted flutter",
                "first trend alarm",
                "updated flutter",
            )
        ), ln
    assert "updated flutter (model update after TP7): mode 2 at 352." in stdout
    # the children are gone
    pids = child_pids(stdout)
    assert len(pids) == 2, stdout[:2000]
    assert group_members(pids) == []


@pytest.mark.slow
def test_readme_demo_session_reads_back(readme_demo):
    from flutterwatch.service.recording.reader import read_session

    assert readme_demo["run"].returncode == 0
    d = readme_demo["dir"]
    reader = read_session(d / "session.mcap", on_damage="raise")
    counts: Counter[str] = Counter()
    samples = 0
    for m, v in reader.values():
        stream = m.topic.rsplit("/", 1)[1]
        counts[stream] += 1
        if stream == "accel":
            assert v.samples.shape == (BLOCK, N_CHANNELS)
            samples += v.samples.shape[0]
    assert counts["accel"] == N_BLOCKS  # every block of the flight, exactly once
    assert counts["flight"] >= N_BLOCKS  # one per block, more at test-point changes
    assert samples == N_BLOCKS * BLOCK
    assert counts["estimate"] >= 7 and counts["alarm"] >= 1, counts  # the monitor's outputs
    assert counts["status"] >= 1  # the source's end-of-stream


@pytest.mark.slow
def test_readme_demo_rerun_recording_is_complete(readme_demo):
    from rerun.chunk import RrdReader

    assert readme_demo["run"].returncode == 0
    rows: Counter[str] = Counter()
    for chunk in RrdReader(readme_demo["dir"] / "session.rrd").stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.to_record_batch().num_rows
    assert rows["/accel"] == N_BLOCKS * BLOCK  # one row per sample (10 series per row)
    assert rows["/measured/damping_pct/mode2"] >= 7  # a point per test point (+ windows)
    assert rows["/predicted/damping_pct/mode2"] > 100  # the locus, 131 speeds + refinements
    assert rows["/alarms/log"] >= 1


@pytest.mark.slow
def test_readme_demo_session_in_foxglove_form(readme_demo, tmp_path):
    """The demo's MCAP decoded as Foxglove would (each channel's own protobuf schema) and by
    rerun's MCAP loader: per-channel waveforms, alarms as foxglove.Log, the loci topic, and log
    times spanning the flight (690 s), not the ~30 s it took (the demo's monitor: --log-time data)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader
    from rerun.chunk import RrdReader

    from flutterwatch.service.sinks.foxglove_topics import field_name

    assert readme_demo["run"].returncode == 0
    d = readme_demo["dir"]
    report = json.loads((d / "report.json").read_text())
    fox = "flutterwatch/demo/foxglove"
    decoded: dict[str, list] = {}
    blocks, log_times = [], []
    with open(d / "session.mcap", "rb") as f:
        classes: dict[str, object] = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            log_times.append(message.log_time)
            if channel.topic == "flutterwatch/demo/accel":
                from flutterwatch.service import wire

                blocks.append(wire.decode(schema.name, message.data))
            if not channel.topic.startswith(fox):
                continue
            if channel.topic not in classes:
                pool = descriptor_pool.DescriptorPool()
                for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                    pool.Add(fd)
                classes[channel.topic] = message_factory.GetMessageClass(
                    pool.FindMessageTypeByName(schema.name)
                )
            decoded.setdefault(channel.topic, []).append(
                classes[channel.topic].FromString(message.data)
            )
    # waveforms: every sample of every block, each channel a named field, values exact
    acc = decoded[f"{fox}/waveforms"]
    assert len(acc) == N_BLOCKS * BLOCK
    names = [field_name(c) for c in blocks[0].channels]
    assert len(names) == N_CHANNELS
    for k in (0, 1, N_BLOCKS // 2, N_BLOCKS - 1):  # spot checks through the flight
        for j in (0, BLOCK - 1):
            m = acc[k * BLOCK + j]
            assert [getattr(m, n) for n in names] == blocks[k].samples[j].astype(float).tolist()
    # alarms as foxglove.Log: one per alarm raised, at WARNING (caution) or ERROR (warning)
    logs = decoded[f"{fox}/log"]
    alarm_logs = [m for m in logs if m.name.startswith("alarm")]
    assert len(alarm_logs) == len(report["alarms"])
    assert [m.level for m in alarm_logs] == [
        {"caution": 3, "warning": 4}[a["level"]] for a in report["alarms"]
    ]
    assert [m.message.split(" ", 2)[:2] for m in alarm_logs] == [
        [a["level"].upper(), a["kind"]] for a in report["alarms"]
    ]
    decisions = [m for m in logs if m.name == "decision"]
    assert [m.level for m in decisions] == [
        {"go": 2, "hold": 3, "no-go": 4}[x["decision"]] for x in report["decisions"]
    ]
    # the loci topic: the flutter crossing of mode 2 at 352.1 m/s EAS (README) is in it
    loci = decoded[f"{fox}/loci"]
    v = np.array([m.airspeed_eas_m_s for m in loci])
    z2 = np.array([m.mode2_damping_pct for m in loci])
    k = int(np.argmax(z2 < 0))
    crossing = v[k - 1] + (v[k] - v[k - 1]) * z2[k - 1] / (z2[k - 1] - z2[k])
    assert crossing == pytest.approx(352.1, abs=1.0)  # linear between 131 speeds ~4 m/s apart
    # log times follow the data time: the session spans its 690 s of flight, in order
    assert all(b >= a for a, b in zip(log_times, log_times[1:]))
    assert (max(log_times) - min(log_times)) * 1e-9 == pytest.approx(690.0, abs=1.0)
    # the shipped Foxglove layout names only topics and fields this session has
    layout = json.loads((Path(__file__).parents[2] / "docs" / "foxglove-layout.json").read_text())
    fields = {
        f"{fox}/waveforms": set(names) | {"t_s"},
        f"{fox}/loci": set(type(loci[0]).DESCRIPTOR.fields_by_name),
        "flutterwatch/demo/flight": {"airspeed_eas_m_s", "airspeed_true_m_s"},
    }
    refs = re.findall(r'"\\?"([^"\\]+)\\?"\.(\w+)', json.dumps(layout))
    assert len(refs) == 8  # the paths of the three plots
    for ref in refs:
        assert ref[0] in fields and ref[1] in fields[ref[0]], ref
    assert layout["configById"]["Log!alarms"]["topicToRender"] == f"{fox}/log"
    # rerun's MCAP loader reads the same file: foxglove.Log becomes its TextLog, the samples a
    # struct with one field per channel
    rrd = tmp_path / "fox.rrd"
    binary = Path(sys.executable).with_name("rerun")
    r = subprocess.run(
        [str(binary), "mcap", "convert", str(d / "session.mcap"), "-o", str(rrd)],
        capture_output=True,
        text=True,
        timeout=300,
        env=child_env(tmp_path),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    levels, fields, rows = [], None, 0
    for chunk in RrdReader(rrd).stream():
        rb = chunk.to_record_batch()
        if chunk.entity_path == f"/{fox}/log" and "TextLog:level" in rb.schema.names:
            levels += [x[0] for x in rb.column("TextLog:level").to_pylist()]
        if chunk.entity_path == f"/{fox}/waveforms" and not chunk.is_static:
            col = next(n for n in rb.schema.names if n.endswith(":message"))
            fields = [f.name for f in rb.column(col).type.value_type]
            rows += rb.num_rows
    assert levels.count("ERROR") + levels.count("WARN") + levels.count("WARNING") >= len(
        report["alarms"]
    )
    assert fields == ["t_s", *names] and rows == N_BLOCKS * BLOCK


@pytest.mark.slow
def test_replaying_the_demo_session_gives_the_live_report(readme_demo, tmp_path):
    assert readme_demo["run"].returncode == 0
    d = readme_demo["dir"]
    out = tmp_path / "replay.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flutterwatch.cli",
            "replay",
            str(d / "session.mcap"),
            "--report",
            str(out),
            "--quiet",
        ],
        check=False,
        cwd=tmp_path,
        env=child_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    live = json.loads((d / "report.json").read_text())
    again = json.loads(out.read_text())
    # every block processed, live and in replay (the end-of-stream notice names the last one)
    assert live["ingest"]["accel_blocks"] == again["ingest"]["accel_blocks"] == N_BLOCKS
    # the same values in the same order through the same pipeline: the same test points, modes
    # and alarms, bit for bit (to the JSON's round trip of the floats, which is exact)
    assert again["test_points"] == live["test_points"]
    assert again["alarms"] == live["alarms"]
    assert again["decisions"] == live["decisions"]
    assert again["flutter_estimates"] == live["flutter_estimates"]
    assert any(a["kind"] == "trend" for a in live["alarms"])


# ------------------------------------------------------------------------------- interruption


def test_sigint_mid_run_stops_every_child(tmp_path):
    out = tmp_path / "out"
    # 2x real time: 345 s of wall clock, so the run is surely interrupted mid-flight
    argv = [sys.executable, "-m", "flutterwatch.cli", "demo", "--out", str(out), "--speedup", "2"]
    p = subprocess.Popen(
        argv,
        cwd=tmp_path,
        env=child_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []
    try:
        assert p.stdout is not None
        deadline = time.monotonic() + 120
        for line in p.stdout:  # until the monitor has seen the first test point start
            lines.append(line)
            if "test point TP1 starts" in line or time.monotonic() > deadline:
                break
        assert any("test point TP1 starts" in ln for ln in lines), "".join(lines)[-3000:]
        pids = child_pids("".join(lines))
        assert len(pids) == 2
        assert len(group_members(pids)) >= 2  # both children running now
        p.send_signal(signal.SIGINT)  # Ctrl-C to the demo only (its own session)
        rest, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    text = "".join(lines) + rest
    assert p.returncode == 130, text[-3000:]
    assert "interrupted" in text
    assert group_members(pids) == []
    # the monitor was stopped with SIGTERM, so its session file is finished and indexed
    from flutterwatch.service.recording.reader import read_session

    reader = read_session(out / "session.mcap", on_damage="raise")
    assert reader.report.complete and reader.report.mode == "indexed", reader.report.describe()
    assert any(m.topic.endswith("/accel") for m, _ in reader.values())


# ------------------------------------------------------------------------------- failures


def test_a_failing_child_gives_one_line_error_and_exit_2(tmp_path):
    # the port is taken by a listening socket: the monitor cannot listen and exits with an error
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "flutterwatch.cli",
                "demo",
                "--out",
                str(tmp_path / "o"),
                "--port",
                str(port),
            ],
            check=False,
            cwd=tmp_path,
            env=child_env(tmp_path),
            capture_output=True,
            text=True,
            timeout=180,
        )
    assert r.returncode == 2, (r.stdout[-2000:], r.stderr[-2000:])
    err = r.stderr.strip().splitlines()
    assert len(err) == 1, r.stderr
    assert err[0].startswith("flutterwatch demo: error: the monitor exited with code")
    assert "Address already in use" in err[0] and "monitor.log" in err[0]
    assert "simulated flight test started" not in r.stdout  # the source never started
    assert group_members(child_pids(r.stdout)) == []


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--speedup", "0"], "--speedup 0.0 must be in (0, 1000]"),
        (["--speedup", "nan"], "--speedup nan must be in (0, 1000]"),
        (["--port", "70000"], "--port 70000 must be in 1..65535"),
        (["--model", "/nonexistent/wing.json"], "model file /nonexistent/wing.json not found"),
    ],
)
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, args, message):
    from flutterwatch import cli

    assert cli.main(["demo", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flutterwatch demo: error: ")
    assert message in err[0]


def test_config_defaults():
    c = DemoConfig()
    assert c.out_dir == Path("out/demo") and c.port is None and c.speedup == 25.0
    with pytest.raises(ConfigError, match="--speedup -1"):
        DemoConfig(speedup=-1)


# ------------------------------------------------------------------------------- the pieces


def test_schedule_is_valid_and_approaches_flutter_from_below():
    sch = schedule_from_dict(demo_schedule())
    speeds = [p.airspeed for p in sch.points]
    assert speeds == sorted(speeds) and len(speeds) == len(SPEEDS_FT_S) == 7
    assert speeds[0] == 600.0 and speeds[-1] == 1100.0
    assert speeds[-1] < 1154.8  # every point below the predicted flutter speed [ft/s]
    assert list(sch.point_names()) == [f"TP{k + 1}" for k in range(7)]
    # turbulence throughout, a sweep at every point, 90 s steady: the identifier's sigma_zeta of
    # mode 2 is ~0.002-0.006 (docs/demo.md), small against its fall of ~0.025 over the flight
    assert sch.turbulence is not None
    assert all(p.dwell_s == 90.0 and len(p.exciters) == 1 for p in sch.points)


def test_monitor_config_loads_and_plans_the_test_points(tmp_path):
    plan = [eas_m_s(v, 0.3048, 1.225) for v in SPEEDS_FT_S]
    path = tmp_path / "c.json"
    path.write_text(json.dumps(monitor_config(plan)))
    cfg = load_config(str(path))
    assert cfg.identify.band is None and cfg.identify.modes == (2, 3, 4, 5)
    assert cfg.plan.airspeeds_eas_m_s == pytest.approx(
        [v * 0.3048 for v in SPEEDS_FT_S], abs=1e-3
    )  # rounded to 1 mm/s
    assert cfg.steps.alarms.flutter_margin.enabled is True


def test_eas_conversion():
    # at sea-level density EAS = TAS exactly; at a quarter of it EAS = TAS / 2
    assert eas_m_s(1000.0, 0.3048, 1.225) == pytest.approx(304.8, rel=1e-15)
    assert eas_m_s(1000.0, 0.3048, 1.225 / 4) == pytest.approx(152.4, rel=1e-15)


def test_final_table_from_a_known_report():
    report = {
        "test_points": [
            {
                "id": "TP1",
                "airspeed_eas_m_s": 182.94,
                "modes": [
                    {
                        "frequency_hz": 7.283,
                        "frequency_hz_std": 0.025,
                        "damping_ratio": 0.0399,
                        "damping_ratio_std": 0.0057,
                        "predicted_mode": 3,
                        "predicted_frequency_hz": 7.27,
                        "predicted_damping_ratio": 0.0401,
                        "method": "io-lscf",
                    },
                    {
                        "frequency_hz": 3.393,
                        "frequency_hz_std": 0.018,
                        "damping_ratio": 0.0279,
                        "damping_ratio_std": None,
                        "predicted_mode": 2,
                        "predicted_frequency_hz": 3.378,
                        "predicted_damping_ratio": 0.0292,
                    },
                    {
                        "frequency_hz": 9.5,
                        "frequency_hz_std": 0.1,
                        "damping_ratio": 0.05,
                        "damping_ratio_std": 0.01,
                        "predicted_mode": None,
                        "predicted_frequency_hz": None,
                        "predicted_damping_ratio": None,
                    },
                ],
            }
        ],
        "alarms": [
            {
                "level": "caution",
                "kind": "trend",
                "mode": 2,
                "airspeed_eas_m_s": 300.0,
                "test_point_id": "TP4",
                "window": "test_point",
            }
        ],
    }
    table = final_table(report, (2, 352.0, 1154.8)).splitlines()
    rows = table[3 : table.index("")]  # the one table (replay --table's): title, header, rule
    # modes sorted by predicted mode, unmatched last; unknown sigma shown as '?'; damping in %;
    # the estimator (issue 19): a report without it (older) is output-only
    assert rows[0].split() == [
        "TP1",
        "182.9",
        "2",
        "3.393±0.018",
        "3.378",
        "2.79±?",
        "2.92",
        "ssi-cov",
    ]
    assert rows[1].split() == ["3", "7.283±0.025", "7.270", "3.99±0.57", "4.01", "io-lscf"]
    assert rows[2].split() == ["?", "9.500±0.100", "5.00±1.00", "ssi-cov"]
    assert "ζ [%] ±1σ" in table[1] and "EAS [m/s]" in table[1]
    assert any(ln.split()[:4] == ["caution", "trend", "2", "300.0"] for ln in table)
    assert (
        "first trend alarm: caution on mode 2 at 300.0 m/s EAS = 0.85 x the predicted "
        "flutter speed" in table
    )  # 300 / 352 = 0.852


def test_final_table_shows_the_updated_flutter_speed_column():
    tp = {
        "frequency_hz": 3.393,
        "frequency_hz_std": 0.018,
        "damping_ratio": 0.0279,
        "damping_ratio_std": 0.005,
        "predicted_mode": 2,
        "predicted_frequency_hz": 3.378,
        "predicted_damping_ratio": 0.0292,
    }
    report = {
        "test_points": [
            {"id": "TP1", "airspeed_eas_m_s": 182.94, "modes": [tp]},
            {"id": "TP2", "airspeed_eas_m_s": 228.7, "modes": [tp]},
        ],
        "alarms": [],
        "flutter_estimates": [
            {
                "test_point": "TP1",
                "mode": 2,
                "method": "damping_trend",
                "flutter_speed_eas_m_s": 400.0,
                "flutter_speed_std_eas_m_s": 80.0,
            },
            {
                "test_point": "TP1",
                "mode": 2,
                "method": "model_update",
                "flutter_speed_eas_m_s": 326.87,
                "flutter_speed_std_eas_m_s": 4.99,
            },
            {
                "test_point": "TP2",
                "mode": 2,
                "method": "model_update",
                "flutter_speed_eas_m_s": 327.78,
                "flutter_speed_std_eas_m_s": 3.71,
            },
        ],
    }
    table = final_table(report, (2, 352.0, 1154.8)).splitlines()
    assert "flutter updated [m/s] ±1σ" in table[1]
    assert table[3].split()[-1] == "326.9±5.0"  # the model update, not the damping trend
    assert table[4].split()[-1] == "327.8±3.7"
    assert table[-1] == "updated flutter (model update after TP2): mode 2 at 327.8 ± 3.7 m/s EAS"


def test_the_default_output_folder_never_overwrites_an_earlier_run(tmp_path):
    from flutterwatch.demo import fresh_out_dir

    base = tmp_path / "out" / "demo"
    assert fresh_out_dir(base) == base  # nothing there yet
    base.mkdir(parents=True)
    (base / "notes.txt").write_text("mine")  # not an output of a run: still usable
    assert fresh_out_dir(base) == base
    (base / "session.mcap").write_bytes(b"recorded")
    assert fresh_out_dir(base) == tmp_path / "out" / "demo-2"
    (tmp_path / "out" / "demo-2").mkdir()
    (tmp_path / "out" / "demo-2" / "report.json").write_text("{}")
    assert fresh_out_dir(base) == tmp_path / "out" / "demo-3"
    assert (base / "session.mcap").read_bytes() == b"recorded"
