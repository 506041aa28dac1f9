"""zenoh transport: configuration, two-process delivery, router topology, late join, counters."""

import hashlib
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.service import transport, wire
from flutterwatch.service.errors import ConfigError, TransportError
from flutterwatch.service.sources.zenoh_source import ZenohSource

PEER = Path(__file__).with_name("zenoh_peer.py")
ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(PEER.parent))
from zenoh_peer import block  # noqa: E402 (found through the path above)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def spawn(*args) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(PEER), *map(str, args)],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )


def collect(source: ZenohSource, count: int, timeout_s: float = 60.0) -> list:
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < count and time.monotonic() < deadline:
        item = source.get(timeout=0.5)
        if item is not None:
            got.append(item)
    return got


def check_blocks(got, count, n, c, digest_line):
    seqs = [r.value.seq for r in got]
    assert seqs == list(range(count)), "every block, in order"
    assert {r.value.run_id for r in got} == {got[0].value.run_id}
    digest = hashlib.sha256()
    for r in got:
        expected = block(r.value.run_id, r.value.seq, n, c)
        assert r.value == expected  # bit-identical samples and identical metadata
        digest.update(r.value.samples.tobytes())
    assert digest_line == f"sent {digest.hexdigest()}"
    assert [r.check.verdict for r in got] == ["first"] + ["ok"] * (count - 1)


# --- configuration ---------------------------------------------------------------------------


def test_config_is_explicit_and_loopback():
    cfg = transport.ZenohConfig(listen=("tcp/127.0.0.1:7447",))
    j = cfg.json5()
    assert j["mode"] == "peer"
    assert j["scouting/multicast/enabled"] is False and j["scouting/gossip/enabled"] is False
    assert j["listen/endpoints"] == ["tcp/127.0.0.1:7447"] and j["connect/endpoints"] == []
    assert j["connect/retry"] == {
        "period_init_ms": 100,
        "period_max_ms": 500,
        "period_increase_factor": 1.5,
    }
    assert j["connect/exit_on_failure"] is False
    assert transport.ZenohConfig("client", connect="tcp/127.0.0.1:1").json5()[
        "connect/exit_on_failure"
    ]
    cfg.to_zenoh()  # zenoh accepts every key


@pytest.mark.parametrize(
    "kwargs, text",
    [
        ({}, "needs a listen or connect"),
        ({"mode": "client", "listen": ("tcp/127.0.0.1:1",)}, "connect endpoints and no listen"),
        ({"mode": "router", "connect": ("tcp/127.0.0.1:1",)}, "listen endpoint"),
        ({"mode": "mesh", "listen": ("tcp/127.0.0.1:1",)}, "must be one of"),
        ({"listen": ("127.0.0.1:7447",)}, "must look like"),
        ({"listen": ("tcp/127.0.0.1:70000",)}, "port 0..65535"),
        ({"listen": ("tcp/x:1",), "retry_period_init_ms": 0}, "retry periods"),
    ],
)
def test_bad_configs(kwargs, text):
    with pytest.raises(ConfigError, match=text):
        transport.ZenohConfig(**kwargs)


def test_client_without_router_fails_at_open():
    cfg = transport.ZenohConfig("client", connect=(endpoint(),))
    with pytest.raises(TransportError, match="cannot open zenoh client session"):
        transport.open_session(cfg)


# --- two processes ---------------------------------------------------------------------------


def test_two_processes_every_block_in_order_bit_identical():
    count, n, c = 2000, 64, 10
    ep = endpoint()
    keys = wire.Keys("fwtest", "test")
    with transport.open_session(transport.ZenohConfig(listen=(ep,))) as session:
        # on_full="block": with a full queue zenoh backpressures the BLOCK publisher: no drops
        with ZenohSource(session, keys, ("accel",), maxsize=256, on_full="block") as source:
            child = spawn("peer", "connect", ep, "fwtest", count, n, c, 0)
            try:
                assert child.stdout.readline().strip() == "ready"
                got = collect(source, count)
                out, _err = child.communicate(timeout=60)
            finally:
                child.kill()
            stats = source.stats()
    check_blocks(got, count, n, c, out.strip())
    assert stats.queue_drops == {} and stats.decode_error_total == 0
    assert stats.sequence["accel"].gaps == 0 and stats.sequence["accel"].seen == count
    assert got[0].log_time_ns <= got[-1].log_time_ns


def test_router_topology_clients_through_a_python_router():
    count, n, c = 500, 64, 10
    ep = endpoint()
    keys = wire.Keys("fwtest", "test")
    router = transport.open_session(transport.ZenohConfig("router", listen=(ep,)))
    try:
        with transport.open_session(transport.ZenohConfig("client", connect=(ep,))) as sub_s:
            with ZenohSource(sub_s, keys, ("accel",), on_full="block") as source:
                child = spawn("client", "connect", ep, "fwtest", count, n, c, 0)
                try:
                    assert child.stdout.readline().strip() == "ready"
                    got = collect(source, count)
                    out, _ = child.communicate(timeout=60)
                finally:
                    child.kill()
    finally:
        router.close()
    check_blocks(got, count, n, c, out.strip())


def test_late_joiner_gets_the_advanced_publisher_cache():
    count, n, c = 50, 64, 4
    ep = endpoint()
    keys = wire.Keys("fwtest", "test")
    child = spawn("peer", "listen", ep, "fwtest", count, n, c, 100)
    try:
        assert child.stdout.readline().strip() == "ready"
        sent = child.stdout.readline().strip()
        assert sent.startswith("sent ")  # everything was published before we subscribe
        with transport.open_session(transport.ZenohConfig(connect=(ep,))) as session:
            with ZenohSource(session, keys, ("accel",), history=True) as source:
                got = collect(source, count, timeout_s=20)
    finally:
        child.stdin.close()
        child.wait(timeout=20)
    check_blocks(got, count, n, c, sent)


# --- one process: counters -------------------------------------------------------------------


@pytest.fixture
def session():
    with transport.open_session(transport.ZenohConfig(listen=(endpoint(),))) as s:
        yield s


def wait_for(pred, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.01)
    return pred()


def test_malformed_payloads_are_counted_by_kind_and_good_data_flows(session):
    keys = wire.Keys("fwtest", "bad")
    good = [block("r1", s, 8, 2) for s in range(5)]
    wrong_version = bytearray(wire.encode(good[0]))
    wrong_version[1] = 9  # field 1 (schema_version) = 9
    with ZenohSource(session, keys, ("accel",)) as source:
        raw = session.declare_publisher(keys.accel)
        pub = transport.Publisher(session, keys.accel, wire.AccelBlock)
        for i, g in enumerate(good):
            pub.put(g)
            raw.put(b"\xff\xfe garbage")
            raw.put(bytes(wrong_version))
            if i == 2:
                raw.put(wire.encode(good[0])[:-5])  # truncated
        assert wait_for(lambda: source.stats().received.get("accel") == 5)
        got = collect(source, 5, timeout_s=5)
        # the last bad payload follows the last good one: wait for its count too
        want = {("accel", "malformed"): 6, ("accel", "version"): 5}
        wait_for(lambda: source.stats().decode_errors == want)
        stats = source.stats()
    assert [r.value for r in got] == good
    assert stats.decode_errors == want
    assert "accel:" in stats.last_decode_error


def test_full_queue_drops_are_counted_and_show_as_gaps(session):
    keys = wire.Keys("fwtest", "drop")
    with ZenohSource(session, keys, ("accel",), maxsize=4) as source:
        pub = transport.Publisher(session, keys.accel, wire.AccelBlock)
        for s in range(50):
            pub.put(block("r1", s, 8, 2))
        assert wait_for(lambda: source.stats().received.get("accel") == 50)
        # a value is counted received before its drop is: wait for the last drop's count
        wait_for(lambda: source.stats().queue_drops.get("accel") == 46)
        got = collect(source, 4, timeout_s=5)
        stats = source.stats()
    assert stats.queue_drops == {"accel": 46}  # 50 received, 4 fit the queue
    assert [r.value.seq for r in got] == [0, 1, 2, 3]
    # the pipeline sees every later loss as a gap once the next value arrives
    assert stats.sequence["accel"].gaps == 0 and stats.sequence["accel"].seen == 4


def test_sequence_anomalies_and_restart_over_zenoh(session):
    # duplicates and late values are dropped; a gap and a restart are believed only once the
    # stream after them is consistent for 0.5 s of receive time (StreamGuard), then delivered
    # whole; a value of the retired run is stale
    keys = wire.Keys("fwtest", "seq")
    with ZenohSource(session, keys, ("flight",)) as source:
        pub = transport.Publisher(session, keys.flight, wire.FlightState)

        def fs(run, seq):
            return wire.FlightState(run, seq, seq, 0.0, 0.0, 1.225, 0.0, 0.0)

        order = [
            ("a", 0, 0),
            ("a", 1, 0),
            ("a", 1, 0),
            ("a", 0, 0),  # duplicate, late
            ("a", 4, 0.3),
            ("a", 5, 0.3),
            ("a", 6, 0.3),  # a gap, confirmed at a6
            ("b", 0, 0.3),
            ("b", 1, 0.3),
            ("b", 2, 0.3),  # a restart, confirmed at b2
            ("a", 7, 0),
        ]  # the retired run
        for run, seq, pause in order:
            pub.put(fs(run, seq))
            time.sleep(pause)
        got = collect(source, 8, timeout_s=5)
        assert source.get(timeout=0.3) is None  # the other three were dropped, not delayed
        st = source.stats().sequence["flight"]
        guard = source.stats().guard["flight"]
    assert [(r.value.run_id, r.value.seq, r.check.verdict) for r in got] == [
        ("a", 0, "first"),
        ("a", 1, "ok"),
        ("a", 4, "gap"),
        ("a", 5, "ok"),
        ("a", 6, "ok"),
        ("b", 0, "restart"),
        ("b", 1, "ok"),
        ("b", 2, "ok"),
    ]
    assert got[2].check.missing == 2
    assert (st.duplicates, st.late, st.stale, st.restarts, st.gaps, st.missing) == (
        1,
        1,
        1,
        1,
        1,
        2,
    )
    assert (guard.confirmed_jumps, guard.confirmed_restarts) == (1, 1)


def test_publisher_rejects_wrong_type(session):
    pub = transport.Publisher(session, "fwtest/x/accel", wire.AccelBlock)
    with pytest.raises(ConfigError, match="sends AccelBlock, got StatusMsg"):
        pub.put(wire.StatusMsg("r", 0, 0, "{}"))
    assert str(pub.encoding) == "application/protobuf;flutterwatch.v1.AccelBlock"


def test_status_queryable_round_trip(session):
    state = {"blocks": 0}
    q = transport.StatusQueryable(session, "fwtest/q/status", lambda: dict(state))
    state["blocks"] = 12
    assert transport.query_status(session, "fwtest/q/status") == [{"blocks": 12}]
    q.close()
    assert transport.query_status(session, "fwtest/q/status", timeout_s=0.5) == []


def test_a_finished_source_waits_until_the_monitor_has_its_last_values(session):
    # the monitor's status says which values its source took in (ingest.source.latest): a
    # finished publisher waits for its last ones there instead of closing with them queued
    taken = {"accel": {"run_id": "r1", "seq": 10}, "flight": {"run_id": "r1", "seq": 10}}
    status = {"ingest": {"source": {"latest": taken}}}
    q = transport.StatusQueryable(session, "fwtest/d/status", lambda: status)
    last = {"accel": ("r1", 12), "flight": ("r1", 12)}

    def arrive():
        time.sleep(0.5)
        taken["accel"] = {"run_id": "r1", "seq": 12}
        taken["flight"] = {"run_id": "r1", "seq": 13}

    threading.Thread(target=arrive).start()
    t0 = time.monotonic()
    assert transport.wait_delivered(session, "fwtest/d/status", last, 10.0, 0.05) == "delivered"
    assert 0.4 < time.monotonic() - t0 < 5.0
    # another run's values are not ours; never there: timeout
    assert transport.wait_delivered(session, "fwtest/d/status", {"accel": ("r2", 0)}, 0.6) == (
        "timeout"
    )
    q.close()
    # nobody answers: nothing to wait for (after NO_MONITOR_S)
    t0 = time.monotonic()
    assert transport.wait_delivered(session, "fwtest/d/status", last, 30.0) == "no monitor"
    assert time.monotonic() - t0 < transport.NO_MONITOR_S + 3.0


def test_status_provider_errors_are_replied(session):
    def broken():
        raise RuntimeError("no estimates yet")

    q = transport.StatusQueryable(session, "fwtest/e/status", broken)
    with pytest.raises(TransportError, match="no estimates yet"):
        transport.query_status(session, "fwtest/e/status")
    assert q.errors == 1
    nan = transport.StatusQueryable(session, "fwtest/n/status", lambda: {"x": float("nan")})
    with pytest.raises(TransportError, match="status unavailable: ValueError"):
        transport.query_status(session, "fwtest/n/status")
    nan.close()
    q.close()


def test_samples_survive_block_identity():
    b = block("r", 3, 64, 10)
    assert b.samples.dtype == np.float32 and b.samples[0, 0] == np.float32(3 * 640 * 0.5)


def test_oversize_payloads_are_refused_before_decoding_and_the_queue_is_bounded_in_bytes(session):
    # forty valid 4 MB blocks against a 1 MB message limit: refused, counted, never queued;
    # then a byte bound of 100 kB on a queue nobody reads: what does not fit is dropped and
    # counted, the memory held stays under the bound (issue 13: memory bounded by bytes)
    keys = wire.Keys("fwtest", "bytes")
    big = block("r1", 0, 65_536, 16)  # 65536 x 16 float32 = 4 MiB
    with ZenohSource(session, keys, ("accel",), max_message_bytes=1 << 20) as source:
        pub = transport.Publisher(session, keys.accel, wire.AccelBlock)
        for _ in range(40):
            pub.put(big)
        small = [block("r1", s, 64, 4) for s in range(1, 6)]
        for b in small:
            pub.put(b)
        got = collect(source, 5, timeout_s=10)
        st = source.stats()
    assert [r.value.seq for r in got] == [1, 2, 3, 4, 5]  # the real data still flow
    assert st.decode_errors == {("accel", "oversize"): 40} and "over the" in st.last_decode_error
    keys = wire.Keys("fwtest", "bytes2")
    one = len(wire.encode(block("r2", 0, 64, 4)))
    with ZenohSource(session, keys, ("accel",), max_queue_bytes=100_000) as source:
        pub = transport.Publisher(session, keys.accel, wire.AccelBlock)
        for s in range(200):
            pub.put(block("r2", s, 64, 4))
        assert wait_for(lambda: source.stats().received.get("accel") == 200)
        # a value is counted received before it is queued or dropped: wait for the last one
        wait_for(lambda: (st := source.stats()).queue_drops.get("accel", 0) + st.queue_depth == 200)
        st = source.stats()
        assert st.queue_bytes <= 100_000 and st.queue_depth == st.queue_bytes // one
        assert st.queue_drops["accel"] == 200 - st.queue_depth > 0
