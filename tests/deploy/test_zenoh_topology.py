"""The router topology of docker/compose.yaml, run with zenoh itself.

zenohd is not installable here; a Python session in "router" mode loaded from the very
docker/zenoh/router.json5 that compose mounts (listen endpoint rewritten to a free loopback
port) stands in for it. The monitor and source sessions are client-mode sessions loaded from
docker/zenoh/client.json5 (connect endpoint rewritten) and use the service's own publisher and
source, so the test exercises the same key expressions, encodings and advanced pub/sub (late
join) as the deployment.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest
import zenoh

from flutterwatch.service import transport, wire
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.sources.zenoh_source import ZenohSource
from tests.deploy import zenoh_configs as zc

sys.path.insert(0, str(zc.DOCKER))
import healthcheck


def accel(run_id: str, seq: int, n: int = 64, c: int = 10) -> wire.AccelBlock:
    base = np.arange(n * c, dtype=np.float64).reshape(n, c) + seq * n * c
    samples = (base % 16_777_216).astype(np.float32)  # exactly representable, distinct
    names = tuple(f"s{i // 2 + 1}_h{1 + 2 * (i % 2)}.acc" for i in range(c))
    return wire.AccelBlock(run_id, seq, seq * n * 1_953_125, 512.0, names, ("m/s^2",) * c, samples)


def collect(source: ZenohSource, count: int, timeout_s: float = 30.0) -> list:
    got: list = []
    deadline = time.monotonic() + timeout_s
    while len(got) < count and time.monotonic() < deadline:
        item = source.get(timeout=0.5)
        if item is not None:
            got.append(item)
    return got


@pytest.fixture
def router():
    """docker/zenoh/router.json5 on a free 127.0.0.1 port: (session, client endpoint)."""
    conf = zc.load("router.json5")
    port = zc.free_port()
    (ep,) = zc.rewrite_endpoints(conf, "listen", "127.0.0.1", port)
    session = zenoh.open(conf)
    try:
        yield session, ep
    finally:
        session.close()


def client(endpoint: str) -> zenoh.Session:
    conf = zc.load("client.json5")
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    zc.rewrite_endpoints(conf, "connect", host, int(port))
    return zc.open_with_retry(conf)


def test_router_config_listens_on_all_interfaces_without_discovery():
    conf = zc.load("router.json5")
    assert zc.get(conf, "mode") == "router"
    assert zc.get(conf, "listen/endpoints") == ["tcp/0.0.0.0:7447"]
    assert zc.get(conf, "connect/endpoints") == []
    assert zc.get(conf, "scouting/multicast/enabled") is False
    assert zc.get(conf, "scouting/gossip/enabled") is False
    assert zc.get(conf, "adminspace/permissions/write") is False


def test_client_config_is_exactly_what_the_cli_builds_for_connect_router():
    built = transport.ZenohConfig("client", connect=("tcp/router:7447",)).to_zenoh()
    file = zc.load("client.json5")
    a, b = zc.as_dict(file), zc.as_dict(built)
    a.pop("id", None), b.pop("id", None)  # random per session
    assert a == b


def test_every_docker_zenoh_file_is_accepted_by_zenoh():
    files = sorted(p.name for p in zc.ZENOH_DIR.glob("*.json5"))
    assert files == ["client-secure.json5", "client.json5", "router-secure.json5", "router.json5"]
    for name in files:
        conf = zc.load(name)  # raises on a syntax error or an unknown key
        assert zc.get(conf, "scouting/multicast/enabled") is False, name
    with pytest.raises(zenoh.ZError, match="unknown field"):
        zenoh.Config.from_json5('{mode: "router", listen: {endpoint: []}}')  # typo is caught


def test_source_and_monitor_clients_through_the_router_lose_nothing(router):
    _, ep = router
    keys = wire.Keys("flutterwatch", "bah")
    count = 400
    with (
        client(ep) as mon_s,
        client(ep) as src_s,
        ZenohSource(mon_s, keys, ("accel", "flight"), on_full="block") as source,
    ):
        run_id = wire.new_run_id()
        pub = transport.Publisher(src_s, keys.accel, wire.AccelBlock)
        assert pub.wait_matching(10.0), "the monitor's subscriber is seen through the router"
        sent = [accel(run_id, s) for s in range(count)]
        for b in sent:
            pub.put(b)
        got = collect(source, count)
        pub.close()
        stats = source.stats()
    assert [r.value.seq for r in got] == list(range(count)), "every block, in order"
    assert all(r.value == b for r, b in zip(got, sent)), "bit-identical"
    assert {r.key for r in got} == {"flutterwatch/bah/accel"}
    assert stats.decode_error_total == 0 and stats.sequence["accel"].gaps == 0


def test_late_monitor_gets_the_source_cache_through_the_router(router):
    _, ep = router
    keys = wire.Keys("flutterwatch", "bah")
    count = 40
    with client(ep) as src_s:
        run_id = wire.new_run_id()
        pub = transport.Publisher(src_s, keys.accel, wire.AccelBlock, cache_samples=count)
        sent = [accel(run_id, s) for s in range(count)]
        for b in sent:
            pub.put(b)  # published before any monitor exists
        with client(ep) as mon_s, ZenohSource(mon_s, keys, ("accel",), history=True) as source:
            got = collect(source, count)
        pub.close()
    assert [r.value.seq for r in got] == list(range(count))
    assert all(r.value == b for r, b in zip(got, sent))


def test_two_monitors_on_two_machines_both_receive_everything(router):
    """A ground station: one source, a monitor and a second (backup) monitor, all clients."""
    _, ep = router
    keys = wire.Keys("flutterwatch", "bah")
    count = 200
    with (
        client(ep) as m1,
        client(ep) as m2,
        client(ep) as src_s,
        ZenohSource(m1, keys, ("accel",), on_full="block") as s1,
        ZenohSource(m2, keys, ("accel",), on_full="block") as s2,
    ):
        pub = transport.Publisher(src_s, keys.accel, wire.AccelBlock)
        assert pub.wait_matching(10.0)
        # matching means one subscription reached the publisher's side: warm-up values (a run
        # of their own) until both monitors hear one, instead of sleeping for the other
        warm, k, heard = wire.new_run_id(), 0, [False, False]
        deadline = time.monotonic() + 20.0
        while not all(heard) and time.monotonic() < deadline:
            pub.put(accel(warm, k))
            k += 1
            for i, src in enumerate((s1, s2)):
                heard[i] = heard[i] or src.get(timeout=0.05) is not None
        assert all(heard), "a monitor never heard the source"
        for src in (s1, s2):  # the rest of the warm-up run
            while src.get(timeout=0.2) is not None:
                pass
        run_id = wire.new_run_id()
        for s in range(count):
            pub.put(accel(run_id, s))
        got1, got2 = collect(s1, count), collect(s2, count)
        pub.close()
    for got in (got1, got2):
        assert [r.value.seq for r in got if r.value.run_id == run_id] == list(range(count))


def test_healthcheck_reports_the_monitor_status_queryable(router):
    _, ep = router
    key = wire.Keys("flutterwatch", "bah").status
    args = ["--connect", ep, "--key", key, "--timeout", "2"]
    assert healthcheck.main(args) == 1, "no monitor yet: unhealthy"
    with client(ep) as mon_s:
        q = transport.StatusQueryable(mon_s, key, lambda: {"state": "monitoring", "blocks": 3})
        assert healthcheck.main(args) == 0
        assert q.replies >= 1
    assert healthcheck.main(args) == 1, "monitor gone: unhealthy again"


def test_healthcheck_without_a_router_is_unhealthy_not_a_traceback(capsys):
    ep = f"tcp/127.0.0.1:{zc.free_port()}"
    assert healthcheck.main(["--connect", ep, "--key", "flutterwatch/bah/status"]) == 1
    assert capsys.readouterr().out.startswith("unhealthy: cannot open zenoh client session")
    with pytest.raises(ConfigError):
        transport.ZenohConfig("client", connect=("router:7447",))  # what a typo would hit
