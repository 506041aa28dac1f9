"""docker/zenoh/router-secure.json5 and client-secure.json5, run with zenoh and real certificates.

openssl makes a throw-away CA, a router certificate for 127.0.0.1 and one client certificate
per role (common names flutterwatch-source-bah, -monitor, -station, and an unknown "intruder").
The router is the secure file with only its listen endpoint and certificate paths rewritten;
the clients are client-secure.json5 with their connect endpoint and certificate paths
rewritten. Checked: the roles can do their jobs (including the advanced publisher's late join,
whose traffic is on `<key>/@adv/**`), nobody but a source can put telemetry, only a monitor can
publish alarms, and a client without a certificate or on plain TCP cannot connect at all.
"""

from __future__ import annotations

import shutil
import time

import numpy as np
import pytest
import zenoh

from flutterwatch.service import transport, wire
from flutterwatch.service.sources.zenoh_source import ZenohSource
from tests.deploy import zenoh_configs as zc

pytestmark = pytest.mark.skipif(
    shutil.which("openssl") is None, reason="openssl is needed to make test certificates"
)

ROLES = ["flutterwatch-source-bah", "flutterwatch-monitor", "flutterwatch-station", "intruder"]
DELIVERY_S = 1.0  # a put through a loopback router arrives in < 1 ms; 1 s is generous


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pki")
    return folder / "ca.pem", zc.make_pki(folder, ROLES)


@pytest.fixture
def secure_router(pki):
    ca, certs = pki
    conf = zc.load("router-secure.json5")
    (ep,) = zc.rewrite_endpoints(conf, "listen", "127.0.0.1", zc.free_port())
    zc.put(conf, "transport/link/tls/root_ca_certificate", str(ca))
    zc.put(conf, "transport/link/tls/listen_private_key", str(certs["router"][0]))
    zc.put(conf, "transport/link/tls/listen_certificate", str(certs["router"][1]))
    session = zenoh.open(conf)
    try:
        yield ep
    finally:
        session.close()


def secure_client(pki, endpoint: str, role: str | None, retry: bool = True) -> zenoh.Session:
    ca, certs = pki
    conf = zc.load("client-secure.json5")
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    zc.rewrite_endpoints(conf, "connect", host, int(port))
    zc.put(conf, "transport/link/tls/root_ca_certificate", str(ca))
    if role is None:  # a TLS client that trusts the CA but has no certificate of its own
        zc.put(conf, "transport/link/tls/enable_mtls", False)
        zc.put(conf, "transport/link/tls/connect_private_key", None)
        zc.put(conf, "transport/link/tls/connect_certificate", None)
    else:
        zc.put(conf, "transport/link/tls/connect_private_key", str(certs[role][0]))
        zc.put(conf, "transport/link/tls/connect_certificate", str(certs[role][1]))
    return zc.open_with_retry(conf, timeout_s=5.0) if retry else zenoh.open(conf)


def test_secure_configs_demand_tls_mtls_and_deny_by_default():
    router = zc.load("router-secure.json5")
    assert all(e.startswith("tls/") for e in zc.get(router, "listen/endpoints"))
    assert zc.get(router, "transport/link/protocols") == ["tls"]
    assert zc.get(router, "transport/link/tls/enable_mtls") is True
    acl = zc.get(router, "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert sorted(cn for cns in subjects.values() for cn in cns) == sorted(ROLES[:3])
    client = zc.load("client-secure.json5")
    assert all(e.startswith("tls/") for e in zc.get(client, "connect/endpoints"))
    assert zc.get(client, "transport/link/tls/verify_name_on_connect") is True


def test_roles_are_enforced_by_the_router(pki, secure_router):
    ep = secure_router
    got: dict[str, list[bytes]] = {}
    sessions = {
        name: secure_client(pki, ep, role)
        for name, role in [
            ("source", "flutterwatch-source-bah"),
            ("monitor", "flutterwatch-monitor"),
            ("station", "flutterwatch-station"),
            # writers in sessions of their own: a session's own puts reach its own subscribers
            # locally, without the router, so readers and writers are kept apart
            ("monitor-w", "flutterwatch-monitor"),
            ("station-w", "flutterwatch-station"),
            ("intruder", "intruder"),
            ("intruder-w", "intruder"),
        ]
    }
    try:

        def listen(name: str, key: str):
            return sessions[name].declare_subscriber(
                key,
                lambda s: got.setdefault(f"{name}:{key.rsplit('/', 1)[1]}", []).append(
                    s.payload.to_bytes()
                ),
            )

        subs = [
            listen("monitor", "flutterwatch/bah/accel"),
            listen("monitor", "flutterwatch/bah/status"),
            listen("monitor", "flutterwatch/other/flight"),
            listen("station", "flutterwatch/bah/accel"),
            listen("station", "flutterwatch/bah/alarm"),
            listen("intruder", "flutterwatch/bah/alarm"),
        ]
        time.sleep(0.5)  # declarations reach the router
        for who in ("source", "monitor-w", "station-w", "intruder-w"):
            for i in range(3):
                sessions[who].put("flutterwatch/bah/accel", f"{who}-{i}".encode())
                sessions[who].put("flutterwatch/bah/alarm", f"{who}-alarm-{i}".encode())
        # the source publishes its end of stream; it may not publish another aircraft's data
        sessions["source"].put("flutterwatch/bah/status", b"end-of-stream")
        sessions["source"].put("flutterwatch/other/flight", b"forged")
        time.sleep(DELIVERY_S)
        good = [f"source-{i}".encode() for i in range(3)]
        assert got.get("monitor:accel") == good, "telemetry only from a source"
        assert got.get("monitor:status") == [b"end-of-stream"], "a source ends its stream"
        assert "monitor:flight" not in got, "a source publishes only its own aircraft"
        assert got.get("station:accel") == good
        assert got.get("station:alarm") == [f"monitor-w-alarm-{i}".encode() for i in range(3)], (
            "alarms only from a monitor"
        )
        assert "intruder:alarm" not in got, "an unknown certificate reads nothing"
        del subs
    finally:
        for s in sessions.values():
            s.close()


def test_monitor_late_joins_a_source_through_the_secure_router(pki, secure_router):
    """The advanced publisher/subscriber (cache, liveliness, miss detection) under the ACL."""
    ep = secure_router
    keys = wire.Keys("flutterwatch", "bah")
    count = 30
    with secure_client(pki, ep, "flutterwatch-source-bah") as src_s:
        pub = transport.Publisher(src_s, keys.accel, wire.AccelBlock, cache_samples=count)
        run_id = wire.new_run_id()
        sent = []
        for seq in range(count):
            samples = np.full((32, 2), seq, dtype=np.float32)
            sent.append(
                wire.AccelBlock(
                    run_id, seq, seq * 10**9, 512.0, ("a", "b"), ("m/s^2", "m/s^2"), samples
                )
            )
            pub.put(sent[-1])
        with (
            secure_client(pki, ep, "flutterwatch-monitor") as mon_s,
            ZenohSource(mon_s, keys, ("accel",), history=True) as source,
        ):
            got = []
            deadline = time.monotonic() + 20
            while len(got) < count and time.monotonic() < deadline:
                item = source.get(timeout=0.5)
                if item is not None:
                    got.append(item)
        pub.close()
    assert [r.value.seq for r in got] == list(range(count))
    assert all(r.value == b for r, b in zip(got, sent))


@pytest.mark.parametrize("how", ["no certificate", "plain tcp"])
def test_clients_without_a_certificate_or_tls_cannot_connect(pki, secure_router, how):
    ep = secure_router
    if how == "no certificate":
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            secure_client(pki, ep, None, retry=False)
    else:
        conf = zc.load("client.json5")
        zc.rewrite_endpoints(conf, "connect", "127.0.0.1", int(ep.rsplit(":", 1)[1]))
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(conf)


def test_zenoh_config_file_option_starts_from_the_secure_client_config(tmp_path):
    # --zenoh-config FILE: the session starts from the json5 file (TLS certificates, here the
    # committed client-secure.json5) and mode/endpoints/scouting come from the options.
    import json
    from pathlib import Path

    from flutterwatch.commands._common import zenoh_config
    from flutterwatch.service.errors import ConfigError

    base = str(Path(__file__).resolve().parents[2] / "docker" / "zenoh" / "client-secure.json5")
    cfg = zenoh_config("client", "tls/127.0.0.1:7447", None, default="connect", base_file=base)
    conf = cfg.to_zenoh()
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert (
        tls["root_ca_certificate"] == "/etc/flutterwatch/tls/ca.pem" and tls["enable_mtls"] is True
    )
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/127.0.0.1:7447"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: 'peer', nonsense_key: {")
    with pytest.raises(ConfigError, match="zenoh configuration file"):
        zenoh_config("peer", None, None, default="listen", base_file=str(bad))
