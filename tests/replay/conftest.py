"""A live session recorded once per test run: `flutterwatch monitor` fed by ``feed_publisher.py``.

Both run in their own processes over zenoh on 127.0.0.1 (the helpers of tests/service). The
monitor writes the session MCAP (with its configuration and the loci attached) and its report;
the replay tests replay that file.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.replay.feed import CONFIG, write_loci
from tests.service.conftest import Proc, free_port

FEED = Path(__file__).with_name("feed_publisher.py")


@dataclass(frozen=True)
class LiveSession:
    mcap: Path
    report: dict
    loci: Path
    config: Path
    dir: Path


def run_monitor(tmp: Path, port: int, loci: Path, config: Path, name: str, *args: str) -> Proc:
    p = Proc(
        [
            sys.executable,
            "-m",
            "flutterwatch.cli",
            "monitor",
            "--loci",
            str(loci),
            "--aircraft",
            "test",
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--alarm-config",
            str(config),
            *args,
        ],
        tmp,
        name,
    )
    p.wait_line(": listening on ", timeout=30, contains=True)
    return p


@pytest.fixture(scope="session")
def live(tmp_path_factory) -> LiveSession:
    tmp = tmp_path_factory.mktemp("live")
    loci = write_loci(tmp / "loci.json")
    config = tmp / "config.json"
    config.write_text(json.dumps(CONFIG))
    port = free_port()
    mcap, report = tmp / "session.mcap", tmp / "report.json"
    procs: list[Proc] = []
    try:
        mon = run_monitor(
            tmp, port, loci, config, "monitor", "--mcap", str(mcap), "--report", str(report)
        )
        procs.append(mon)
        pub = Proc(
            [
                sys.executable,
                str(FEED),
                "--endpoint",
                f"tcp/127.0.0.1:{port}",
                "--aircraft",
                "test",
                "--speedup",
                "6",
                "--seed",
                "1",
            ],
            tmp,
            "feed",
        )
        procs.append(pub)
        pub.wait_line("done", timeout=60)
        assert mon.wait(60) == 0, mon.stderr()[-3000:]
    finally:
        for p in procs:
            p.kill()
            p.err.close()
    return LiveSession(mcap, json.loads(report.read_text()), loci, config, tmp)
