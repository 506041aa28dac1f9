"""Helpers for the deployment tests: the docker/ zenoh files loaded by zenoh itself, rewritten
for loopback, free ports, and TLS certificates made with openssl."""

from __future__ import annotations

import json
import socket
import subprocess
import time
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
ZENOH_DIR = DOCKER / "zenoh"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def load(name: str) -> zenoh.Config:
    """A docker/zenoh/*.json5 file as zenoh parses it (zenoh rejects unknown keys)."""
    return zenoh.Config.from_file(str(ZENOH_DIR / name))


def as_dict(conf: zenoh.Config) -> dict:
    """The whole configuration tree as zenoh holds it (defaults filled in)."""
    return json.loads(str(conf))


def get(conf: zenoh.Config, key: str):
    return json.loads(conf.get_json(key))


def put(conf: zenoh.Config, key: str, value) -> None:
    conf.insert_json5(key, json.dumps(value))


def rewrite_endpoints(conf: zenoh.Config, which: str, host: str, port: int) -> list[str]:
    """Replace the host and port of every ``which`` ("listen"/"connect") endpoint, keeping its
    protocol; returns the new endpoints."""
    old = get(conf, f"{which}/endpoints")
    assert old, f"no {which} endpoints to rewrite"
    new = [f"{e.split('/', 1)[0]}/{host}:{port}" for e in old]
    put(conf, f"{which}/endpoints", new)
    return new


def open_with_retry(conf: zenoh.Config, timeout_s: float = 10.0) -> zenoh.Session:
    """``zenoh.open``, retried while a just-started router is not yet accepting."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def make_pki(folder: Path, common_names: list[str]) -> dict[str, tuple[Path, Path]]:
    """A CA (``ca.pem``), a router certificate for 127.0.0.1/localhost and one client
    certificate per common name; returns {name: (key, cert)} with "router" included."""
    folder.mkdir(parents=True, exist_ok=True)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes"]
    _openssl(
        "req",
        "-x509",
        *ec,
        "-days",
        "2",
        "-subj",
        "/CN=flutterwatch-test-ca",
        "-keyout",
        "ca-key.pem",
        "-out",
        "ca.pem",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign",
        cwd=folder,
    )
    out: dict[str, tuple[Path, Path]] = {}
    for name in ["router", *common_names]:
        if name == "router":
            ext = (
                "subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth\n"
                "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
            )
            cn = "router"
        else:
            ext = (
                f"subjectAltName=DNS:{name}\nextendedKeyUsage=clientAuth\n"
                "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
            )
            cn = name
        (folder / f"{name}.ext").write_text(ext)
        _openssl(
            "req",
            *ec,
            "-subj",
            f"/CN={cn}",
            "-keyout",
            f"{name}-key.pem",
            "-out",
            f"{name}.csr",
            cwd=folder,
        )
        _openssl(
            "x509",
            "-req",
            "-in",
            f"{name}.csr",
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca-key.pem",
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            f"{name}.ext",
            "-out",
            f"{name}-cert.pem",
            cwd=folder,
        )
        out[name] = (folder / f"{name}-key.pem", folder / f"{name}-cert.pem")
    return out
