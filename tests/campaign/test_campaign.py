"""``flutterwatch campaign``: the replay's pipeline per session as Dask tasks.

Equality with ``replay`` is exact: the task is ``flutterwatch.replay.run.main`` with one BLAS thread, so the
same values through the same code give the same floats (only the run id differs: every replay
is a new run). The clusters are in-process (``processes=False``, inproc transport) except where
a worker process is killed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import threading
import time

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from flutterwatch import cli
from flutterwatch.campaign.cluster import ClusterConfig, open_client
from flutterwatch.campaign.run import CampaignConfig, main, run_sessions
from flutterwatch.campaign.sessions import SessionJob
from flutterwatch.replay.run import ReplayConfig
from flutterwatch.replay.run import main as replay_main
from tests.campaign.conftest import EAS_M_S

IN_PROCESS = ClusterConfig(workers=2, processes=False)


def anon(values):
    return [dataclasses.replace(v, run_id="x") for v in values]


@pytest.fixture(scope="module")
def replays(flights):
    """``flutterwatch replay --loci`` of each session (one BLAS thread, as the command)."""
    out = {}
    with threadpool_limits(limits=1, user_api="blas"):
        for p in flights.sessions:
            out[p.name] = replay_main(ReplayConfig(str(p), loci_path=str(flights.loci), quiet=True))
    return out


@pytest.fixture(scope="module")
def campaign(flights, tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    paths = [str(p) for p in flights.sessions]
    paths.insert(1, str(flights.corrupt))  # a corrupt session in the middle of the list
    res = main(
        CampaignConfig(
            tuple(paths), str(out), cluster=IN_PROCESS, loci_path=str(flights.loci), quiet=True
        )
    )
    return res, out


def test_campaign_gives_exactly_the_replay_estimates_of_each_session(campaign, replays):
    res, _ = campaign
    ok = [o for o in res.outcomes if o.ok]
    assert [o.job.flight for o in ok] == ["flight1", "flight2", "flight3"]
    for o in ok:
        rep = replays[f"{o.job.flight}.mcap"]
        ref = [e for e in rep.estimates if e.window == "test_point"]
        assert len(ref) == 2  # not vacuous: both test points identified
        assert anon(o.estimates) == anon(ref)  # bit for bit, every field
        assert o.report["test_points"] == rep.report["test_points"]
        assert o.report["alarms"] == rep.report["alarms"]
        assert anon(o.alarms) == anon(rep.alarms)
    # the merged document holds the same numbers, per mode, with flight and date
    doc = res.document
    pts = {(p["flight"], p["test_point"], m["mode"]): p for m in doc["modes"] for p in m["points"]}
    n = 0
    for o in ok:
        for tp in replays[f"{o.job.flight}.mcap"].report["test_points"]:
            for m in tp["modes"]:
                if m["predicted_mode"] is None:
                    continue
                p = pts[(o.job.flight, tp["id"], m["predicted_mode"])]
                assert p["frequency_hz"] == m["frequency_hz"]
                assert p["damping_ratio"] == m["damping_ratio"]
                assert p["damping_ratio_std"] == m["damping_ratio_std"]
                assert p["airspeed_eas_m_s"] == tp["airspeed_eas_m_s"]
                assert p["date"] == o.date and len(p["date"]) == 10
                n += 1
    assert n >= 12 and n == sum(len(m["points"]) for m in doc["modes"])
    # the estimates are right: mode 4 (11.6 Hz, zeta ~0.019-0.027 predicted) in every flight at
    # both scheduled EAS, frequency within 1.5 % and damping within 0.008 of the prediction
    # (sigma_zeta ~ zeta / sqrt(2 pi zeta f T) ~ 0.0026 for T = 40 s: about 3 sigma)
    (m4,) = [m for m in doc["modes"] if m["mode"] == 4]
    assert sorted({round(p["airspeed_eas_m_s"], 0) for p in m4["points"]}) == [
        round(v, 0) for v in EAS_M_S
    ]
    assert len(m4["points"]) == 6 and m4["flights"] == ["flight1", "flight2", "flight3"]
    for p in m4["points"]:
        assert p["frequency_hz"] == pytest.approx(p["predicted_frequency_hz"], rel=0.015)
        assert p["damping_ratio"] == pytest.approx(p["predicted_damping_ratio"], abs=0.008)


def test_a_corrupt_session_is_reported_and_skipped(campaign, flights):
    res, _ = campaign
    doc = res.document
    assert doc["summary"] == {
        **doc["summary"],
        "sessions": 4,
        "ok": 3,
        "failed": 1,
        "test_points": 6,
    }
    (bad,) = doc["failed"]
    assert bad["session"] == str(flights.corrupt) and bad["flight"] == "flight-corrupt"
    assert "flight-corrupt.mcap" in bad["error"]
    assert [s["status"] for s in doc["sessions"]] == ["ok", "failed", "ok", "ok"]


def test_outputs_json_png_rrd_and_no_overwrite(campaign, flights):
    res, out = campaign
    doc = json.loads((out / "campaign.json").read_text())
    assert doc == json.loads(json.dumps(res.document))
    assert doc["format"] == "flutterwatch-campaign" and doc["version"] == 1
    assert doc["cluster"]["workers"] == 2
    png, rrd = out / "campaign.png", out / "campaign.rrd"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert rrd.read_bytes()[:4] == b"RRF2" and rrd.stat().st_size > 2_000
    # the overlay holds every flight's measured points per mode, at their EAS, and the loci
    from tests.service.sinks.test_rerun_sink import Recording

    rec = Recording(rrd)
    (m4,) = [m for m in doc["modes"] if m["mode"] == 4]
    got = sorted(
        zip(
            rec.column("/measured/damping_pct/mode4", "airspeed"),
            rec.scalars("/measured/damping_pct/mode4").ravel(),
        )
    )
    want = sorted((round(p["airspeed_eas_m_s"]), 100 * p["damping_ratio"]) for p in m4["points"])
    assert len(got) == 6 and [g[0] for g in got] == [w[0] for w in want]
    np.testing.assert_allclose([g[1] for g in got], [w[1] for w in want], rtol=1e-15)
    assert len(rec.scalars("/predicted/damping_pct/mode4")) > 100
    # an existing output is never replaced without --overwrite: one line, exit 2
    before = (out / "campaign.json").read_bytes()
    rc = cli.main(["campaign", str(flights.sessions[0]), "--out", str(out), "--workers", "1"])
    assert rc == 2
    assert (out / "campaign.json").read_bytes() == before


@pytest.mark.parametrize(
    "argv, message",
    [
        (["campaign", "missing.mcap", "--out", "{tmp}/o"], "missing.mcap does not exist"),
        (["campaign", "{s}", "--out", "{tmp}/o", "--scheduler", "host:8786"], "tcp://host:8786"),
        (["campaign", "{s}", "--out", "{tmp}/o", "--workers", "0"], "--workers"),
        (["campaign", "{s}", "--out", "{tmp}/o", "--band", "x"], "--band"),
        (["campaign", "{s}", "--out", "{tmp}/o", "--loci", "{tmp}/none.json"], "none.json"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, flights, tmp_path, capsys):
    argv = [a.format(tmp=tmp_path, s=flights.sessions[0]) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flutterwatch campaign: error:")
    assert message in err[0]
    assert not (tmp_path / "o").exists()


def test_an_existing_scheduler_runs_the_tasks(flights, replays, tmp_path):
    from distributed import LocalCluster

    # an in-process "existing" cluster: its worker threads get one BLAS thread from the main
    # thread, as open_client does for its own in-process clusters (campaign/blas.py)
    with (
        threadpool_limits(limits=1, user_api="blas"),
        LocalCluster(n_workers=1, processes=False, dashboard_address="127.0.0.1:0") as lc,
    ):
        res = main(
            CampaignConfig(
                (str(flights.sessions[2]),),
                str(tmp_path),
                cluster=ClusterConfig(scheduler=lc.scheduler_address),
                loci_path=str(flights.loci),
                quiet=True,
                plot=False,
                rrd=False,
            )
        )
    (o,) = res.outcomes
    ref = [e for e in replays["flight3.mcap"].estimates if e.window == "test_point"]
    assert anon(o.estimates) == anon(ref)
    assert res.document["cluster"]["scheduler"] == lc.scheduler_address
    assert sorted(p.name for p in tmp_path.iterdir()) == ["campaign.json"]


def test_a_worker_killed_mid_task_loses_no_session(flights, replays):
    """Two worker processes; SIGKILL the one running a session task while it runs. The nanny
    restarts it, the scheduler re-runs the lost task, and every session's result comes back,
    identical to its replay."""
    paths = [str(p) for p in flights.sessions]
    jobs = [SessionJob(i, p, f"flight{i + 1}", str(flights.loci)) for i, p in enumerate(paths)]
    killed: list[str] = []
    with open_client(ClusterConfig(workers=2)) as client:
        pids = client.run(os.getpid)

        def killer() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not killed:
                busy = [
                    w
                    for w, keys in client.processing().items()
                    if any(str(k).startswith("session-") for k in keys)
                ]
                if busy:
                    time.sleep(0.5)  # inside the task: the imports are done, the replay runs
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])
                time.sleep(0.05)

        t = threading.Thread(target=killer)
        t.start()
        outcomes = run_sessions(client, jobs, retries=2)
        t.join()
        # the killed worker is gone (its nanny started a new one)
        assert (
            killed
            and killed[0] not in client.scheduler_info()["workers"]
            or pids[killed[0]] not in client.run(os.getpid).values()
        )
    assert [o.error for o in outcomes] == [None, None, None]
    # the killed worker was inside its first task (0.5 s in; a task takes seconds): no result
    # came from it, the lost task was re-run on the other worker or on the restarted one
    assert all(o.worker != killed[0] for o in outcomes)
    for o in outcomes:
        ref = [e for e in replays[f"{o.job.flight}.mcap"].estimates if e.window == "test_point"]
        assert anon(o.estimates) == anon(ref)


def test_the_command_line_runs_a_campaign_on_a_local_process_cluster(
    flights, replays, tmp_path, capsys
):
    out = tmp_path / "c"
    rc = cli.main(
        [
            "campaign",
            str(flights.sessions[0]),
            str(flights.corrupt),
            "--out",
            str(out),
            "--workers",
            "1",
            "--loci",
            str(flights.loci),
        ]
    )
    assert rc == 0
    cap = capsys.readouterr()
    # the dashboard: its address on 127.0.0.1 with bokeh installed, else the reason there is none
    assert re.search(
        r"2 sessions on LocalCluster \(1 worker\); dashboard: (http://127\.0\.0\.1:"
        r"\d+/status|none \(the Dask dashboard needs bokeh)",
        cap.out,
    ), cap.out
    assert "1/2 sessions, 2 test points" in cap.out
    assert "[2/2]" in cap.err and "warning: skipped" in cap.err
    doc = json.loads((out / "campaign.json").read_text())
    ref = replays["flight1.mcap"].report["test_points"]
    assert [
        {k: v for k, v in tp.items() if k not in ("flight", "date", "session")}
        for tp in doc["test_points"]
    ] == ref
    assert sorted(p.name for p in out.iterdir()) == [
        "campaign.json",
        "campaign.png",
        "campaign.rrd",
    ]


def test_split_by_test_point_gives_the_same_estimates(flights, replays, tmp_path):
    """--split test-points: one task per recorded test point (replay --test-point), merged per
    session: the same test-point estimates, exactly (a test point's replay is the live one,
    docs/replay.md)."""
    paths = (str(flights.sessions[0]), str(flights.corrupt), str(flights.sessions[1]))
    res = main(
        CampaignConfig(
            paths,
            str(tmp_path),
            cluster=IN_PROCESS,
            split="test-points",
            loci_path=str(flights.loci),
            quiet=True,
            plot=False,
            rrd=False,
        )
    )
    ok = [o for o in res.outcomes if o.ok]
    assert [o.job.flight for o in ok] == ["flight1", "flight2"]
    assert res.document["failed"][0]["flight"] == "flight-corrupt"
    for o in ok:
        rep = replays[f"{o.job.flight}.mcap"]
        ref = [e for e in rep.estimates if e.window == "test_point"]
        # a partial replay renumbers the message counter seq: compare without it
        assert [dataclasses.replace(e, seq=0) for e in anon(o.estimates)] == [
            dataclasses.replace(e, seq=0) for e in anon(ref)
        ]
        assert o.report["test_points"] == rep.report["test_points"]
        assert o.report["replay"]["split"] == ["TP1", "TP2"]
    assert res.document["cluster"]["split"] == "test-points"


def test_an_out_directory_that_cannot_be_made_is_one_line(flights, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = cli.main(
        ["campaign", str(flights.sessions[0]), "--out", str(blocker / "sub"), "--workers", "1"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot create --out" in err[0]


def test_without_out_the_outputs_go_beside_the_first_session_and_are_kept(
    flights, tmp_path, capsys
):
    import shutil

    session = tmp_path / "flights" / "flight1.mcap"
    session.parent.mkdir()
    shutil.copy(flights.sessions[0], session)
    argv = ["campaign", str(session), "--loci", str(flights.loci), "--workers", "1", "--no-rrd"]
    assert cli.main(argv) == 0
    assert f"outputs (no --out): {tmp_path / 'flights' / 'campaign'}" in capsys.readouterr().out
    doc = tmp_path / "flights" / "campaign" / "campaign.json"
    before = doc.read_bytes()
    assert json.loads(before)["format"] == "flutterwatch-campaign"
    # a second run with the same default is refused (exit 2): the first outputs stay
    assert cli.main(argv) == 2
    assert doc.read_bytes() == before
    # a directory of sessions: beside its files, i.e. inside it
    assert cli.main([*argv[:1], str(session.parent), *argv[2:], "--overwrite"]) == 0
    assert doc.read_bytes() != b""
