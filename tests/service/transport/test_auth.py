"""Optional message authentication (flutterwatch.service.auth): an HMAC per value, keyed per aircraft."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from flutterwatch.service import transport, wire
from flutterwatch.service.auth import MessageAuth
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.sources.zenoh_source import ZenohSource
from tests.service.transport.test_transport import collect, endpoint, wait_for
from tests.service.transport.zenoh_peer import block

KEY_A = b"0123456789abcdef-aircraft-a"
KEY_B = b"0123456789abcdef-aircraft-b"


def test_tag_verifies_only_the_same_key_expression_payload_and_secret():
    a, b = MessageAuth(KEY_A), MessageAuth(KEY_B)
    tag = a.tag("flutterwatch/x/accel", b"payload")
    assert a.verify("flutterwatch/x/accel", b"payload", tag)
    assert not a.verify("flutterwatch/x/accel", b"payloaD", tag)  # tampered payload
    assert not a.verify("flutterwatch/y/accel", b"payload", tag)  # another aircraft's key
    assert not b.verify("flutterwatch/x/accel", b"payload", tag)  # another secret
    assert not a.verify("flutterwatch/x/accel", b"payload", None)  # unsigned
    with pytest.raises(ConfigError, match="at least 16 bytes"):
        MessageAuth(b"short")


def test_key_file(tmp_path):
    (tmp_path / "k").write_bytes(KEY_A + b"\n")
    assert MessageAuth.from_file(tmp_path / "k").tag("k", b"") == MessageAuth(KEY_A).tag("k", b"")
    (tmp_path / "short").write_text("abc\n")
    with pytest.raises(ConfigError, match="at least 16 bytes, got 3"):
        MessageAuth.from_file(tmp_path / "short")


def test_a_monitor_with_the_key_takes_only_signed_values():
    keys = wire.Keys("fwtest", "auth")
    with transport.open_session(transport.ZenohConfig(listen=(endpoint(),))) as s:
        with ZenohSource(s, keys, ("accel",), auth=MessageAuth(KEY_A)) as source:
            good = transport.Publisher(s, keys.accel, wire.AccelBlock, auth=MessageAuth(KEY_A))
            plain = transport.Publisher(s, keys.accel, wire.AccelBlock)
            wrong = transport.Publisher(s, keys.accel, wire.AccelBlock, auth=MessageAuth(KEY_B))
            raw = s.declare_publisher(keys.accel)
            signed = [block("r", k, 8, 2) for k in range(3)]
            for k, b in enumerate(signed):
                good.put(b)
                plain.put(block("x", k, 8, 2))  # unsigned: a forged stream
                wrong.put(block("y", k, 8, 2))  # signed with another aircraft's key
                # a valid tag replayed onto another payload
                raw.put(
                    wire.encode(block("z", k, 8, 2)),
                    attachment=MessageAuth(KEY_A).tag(keys.accel, wire.encode(b)),
                )
            got = collect(source, 3, timeout_s=5)
            assert wait_for(
                lambda: source.stats().decode_errors.get(("accel", "unauthenticated"), 0) == 9
            )
            time.sleep(0.2)
            assert source.get(timeout=0.2) is None
    assert [r.value for r in got] == signed


def test_a_bad_key_file_is_a_one_line_error(tmp_path):
    (tmp_path / "k").write_text("short\n")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flutterwatch.cli",
            "monitor",
            "--loci",
            str(tmp_path / "none.json"),
            "--auth-key",
            str(tmp_path / "k"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "--auth-key" in r.stderr and "at least 16 bytes" in r.stderr, r.stderr
