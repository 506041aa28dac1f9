"""The compose ``dask`` profile: a scheduler and workers on the service image, run with dask's
own CLI; checked without a docker engine (as tests/deploy does for the rest of compose.yaml)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import yaml

from tests.deploy.test_docker_files import COMPOSE, FLUTTERWATCH_IMAGE, cli_parse

DASK = Path(sys.executable).with_name("dask")


def _flags_of(sub: str) -> str:
    return subprocess.run(
        [str(DASK), sub, "--help"], capture_output=True, text=True, timeout=120, check=True
    ).stdout


def test_dask_profile_runs_dask_with_flags_it_has_on_the_service_image():
    doc = yaml.safe_load(COMPOSE.read_text())
    svc = doc["services"]
    sched, worker = svc["dask-scheduler"], svc["dask-worker"]
    for s in (sched, worker):
        assert s["profiles"] == ["dask"] and s["entrypoint"] == ["dask"]
        assert s["image"] == FLUTTERWATCH_IMAGE and "sessions:/data" in s["volumes"]
        assert set(s["networks"]) == set(svc["router"]["networks"])
    assert sched["command"][0] == "scheduler" and worker["command"][0] == "worker"
    for s in (sched, worker):
        helptext = _flags_of(s["command"][0])
        for flag in [a for a in s["command"] if a.startswith("--")]:
            assert re.search(rf"{re.escape(flag)}\b", helptext), f"dask {s['command'][0]}: {flag}"
    port = sched["command"][sched["command"].index("--port") + 1]
    assert worker["command"][1] == f"tcp://dask-scheduler:{port}"
    assert worker["depends_on"]["dask-scheduler"]["condition"] == "service_started"
    assert all(p.startswith("127.0.0.1:") for p in sched["ports"]), "not on every interface"


def test_the_documented_campaign_and_predict_lines_parse_against_the_profile():
    doc = yaml.safe_load(COMPOSE.read_text())
    port = doc["services"]["dask-scheduler"]["command"][4]
    address = f"tcp://dask-scheduler:{port}"
    camp = cli_parse(
        [
            "campaign",
            "/data/flight1.mcap",
            "/data/flight2.mcap",
            "--out",
            "/data/campaign",
            "--scheduler",
            address,
        ]
    )
    assert camp.scheduler == address and camp.sessions == [
        "/data/flight1.mcap",
        "/data/flight2.mcap",
    ]
    pred = cli_parse(
        [
            "predict",
            "/app/models/bah_wing.json",
            "--speeds",
            "100:1500:10",
            "--out",
            "/data/loci.json",
            "--monte-carlo",
            "1000",
            "--vary",
            "stiffness:normal(1,0.03)",
            "--scheduler",
            address,
        ]
    )
    assert pred.monte_carlo == 1000 and pred.scheduler == address
    text = COMPOSE.read_text()
    assert f"--scheduler {address}" in text


def test_the_image_builds_every_package_of_the_distribution_campaign_included():
    from tests.deploy.test_docker_files import (
        DOCKER,
        PYPROJECT,
        ROOT,
        _ignored,
        copies,
        dockerfile_instructions,
    )

    packages = set(PYPROJECT["tool"]["setuptools"]["package-dir"].values())  # the folders
    assert "campaign" in packages
    copied = {
        src.rstrip("/") for sources, _ in copies(dockerfile_instructions()) for src in sources
    }
    patterns = [
        ln.strip()
        for ln in (DOCKER / "Dockerfile.dockerignore").read_text().splitlines()
        if ln.strip() and not ln.strip().startswith("#")
    ]
    for pkg in packages:
        assert pkg in copied, f"the Dockerfile does not COPY {pkg}/ into the wheel build"
        for f in (ROOT / pkg).rglob("*.py"):
            rel = f.relative_to(ROOT).as_posix()
            assert not _ignored(rel, patterns), f"{rel} is excluded by the dockerignore"
