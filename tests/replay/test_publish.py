"""``--publish``: the recorded streams back onto zenoh (127.0.0.1, free ports).

A second `flutterwatch monitor` process fed by the replay computes the same estimates and alarms
as the monitor that recorded the session (same values, same configuration, same code: exactly
equal); with ``--new-run-id`` the values carry one fresh run id per recorded run and are
otherwise the recorded ones.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from flutterwatch import cli
from flutterwatch.replay.run import PublishConfig, ReplayConfig, main
from flutterwatch.service import transport, wire
from tests.replay.conftest import run_monitor
from tests.replay.test_replay import KEYS
from tests.service.conftest import free_port


@pytest.mark.slow
def test_publish_into_a_second_monitor_reproduces_its_estimates(live, tmp_path):
    port = free_port()
    report = tmp_path / "monitor2.json"
    # --on-full block: the replay publishes as fast as possible; the monitor's queue then
    # backpressures zenoh (and the replay, BLOCK congestion control) instead of dropping
    mon = run_monitor(
        tmp_path,
        port,
        live.loci,
        live.config,
        "monitor2",
        "--report",
        str(report),
        "--on-full",
        "block",
    )
    try:
        rc = cli.main(
            [
                "replay",
                str(live.mcap),
                "--quiet",
                "--publish",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--aircraft",
                "test",
            ]
        )
        assert rc == 0
        assert mon.wait(240) == 0, mon.stderr()[-3000:]  # generous: a loaded machine is slow
    finally:
        mon.kill()
        mon.err.close()
    r2 = json.loads(report.read_text())
    src = r2["ingest"]["source"]
    assert src["queue_drops"] == {} and src["sequence"]["accel"]["gaps"] == 0
    assert src["received"]["accel"] == live.report["ingest"]["source"]["received"]["accel"]
    # equal up to floating-point summation order: the second monitor receives the accel and
    # flight streams with its own interleaving, so the streaming covariances of a test point are
    # accumulated in other pieces (the same products, summed in another order); observed
    # differences ~1e-14 relative, amplified by the SSI at most to ~1e-12, so 1e-9 is safe and
    # still 6 orders of magnitude below the estimates' own sigma
    assert_same(r2["test_points"], live.report["test_points"])
    drop = lambda alarms: [{k: v for k, v in a.items() if k != "message"} for a in alarms]
    assert_same(drop(r2["alarms"]), drop(live.report["alarms"]))  # message: formatted floats
    assert len(r2["test_points"]) == 3 and r2["alarms"]


def assert_same(a, b, path="") -> None:
    """Equal structure, strings, ints and None exactly; floats within 1e-9 relative."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and path.endswith(".mac"):
        # the MAC compares the identified *shape*, whose direction amplifies the summation-order
        # differences of the covariances far more than the poles do (observed up to 2e-5 between
        # the two monitors, with frequencies and dampings equal to 1e-13): 1e-4 absolute
        assert b == pytest.approx(a, abs=1e-4), path
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-15), path
    else:
        assert a == b, path


def published(live, **window) -> tuple[dict[str, list], dict]:
    """What ``replay --publish`` of the live session puts on zenoh (a subscriber on a free port),
    and the replay's report; ``window``: start_s, end_s, new_run_id."""
    port = free_port()
    got: dict[str, list] = {"accel": [], "flight": [], "status": []}
    done = threading.Event()
    types = {"accel": wire.AccelBlock, "flight": wire.FlightState, "status": wire.StatusMsg}

    def on(stream):
        def cb(sample):
            got[stream].append(
                wire.decode(wire.schema_name(types[stream]), sample.payload.to_bytes())
            )
            if stream == "status":
                done.set()

        return cb

    new_run_id = window.pop("new_run_id", False)
    with transport.open_session(transport.ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",))) as s:
        subs = [s.declare_subscriber(KEYS.key(k), on(k)) for k in got]
        res = main(
            ReplayConfig(
                str(live.mcap),
                quiet=True,
                **window,
                publish=PublishConfig(
                    transport.ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",)),
                    None,
                    new_run_id=new_run_id,
                    wait_subscriber_s=10.0,
                ),
            )
        )
        assert done.wait(5.0)
        time.sleep(0.2)  # a second status message would be a bug: give it time to show
        for sub in subs:
            sub.undeclare()
    return got, res.report


def test_a_recorded_notice_naming_no_values_goes_out_naming_them(live):
    # the live session's source (feed_publisher) ends with an older-style notice that names no
    # sequence numbers; republished as recorded it could end a monitor's streams early (it may
    # arrive before the last values): the replay sends one naming the last values instead
    got, report = published(live)
    (eos,) = got["status"]
    recorded = live.report["ingest"]["source"]["received"]
    assert len(got["accel"]) == recorded["accel"] and len(got["flight"]) == recorded["flight"]
    run = got["accel"][-1].run_id
    assert eos.payload() == {
        "end_of_stream": True,
        "source": "flutterwatch replay",
        "streams": {
            "accel": {"run_id": run, "last_seq": got["accel"][-1].seq},
            "flight": {"run_id": run, "last_seq": got["flight"][-1].seq},
        },
    }
    assert report["replay"]["published"]["status"] == 1


def test_new_run_id_republishes_the_recorded_values_under_a_fresh_run(live):
    got, report = published(live, start_s=4.0, end_s=6.0, new_run_id=True)
    from flutterwatch.service.recording.reader import SessionReader

    recorded = [v for _, v in SessionReader(live.mcap).values([KEYS.accel])]
    t0 = recorded[0].t0_ns
    inside = [b for b in recorded if b.end_ns > t0 + 4 * 10**9 and b.t0_ns < t0 + 6 * 10**9]
    assert report["replay"]["published"]["accel"] == len(inside) == len(got["accel"])
    runs = {v.run_id for v in got["accel"] + got["flight"]}
    assert len(runs) == 1 and runs.isdisjoint({b.run_id for b in recorded})
    assert [b.seq for b in got["accel"]] == [b.seq for b in inside]
    assert all(
        np.array_equal(a.samples, b.samples) and a.t0_ns == b.t0_ns
        for a, b in zip(got["accel"], inside)
    )
    # the recorded status (end of stream) is outside the range: the replay sends its own
    (eos,) = got["status"]
    (new_run,) = runs
    # it names the last value published on each stream (end of stream by sequence number)
    assert eos.payload() == {
        "end_of_stream": True,
        "source": "flutterwatch replay",
        "streams": {
            "accel": {"run_id": new_run, "last_seq": got["accel"][-1].seq},
            "flight": {"run_id": new_run, "last_seq": got["flight"][-1].seq},
        },
    }
    assert eos.run_id in runs
