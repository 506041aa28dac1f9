"""Process helpers for the monitor tests: a `flutterwatch monitor` and publishers on loopback."""

from __future__ import annotations

import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PUBLISHER = Path(__file__).with_name("sim_publisher.py")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Proc:
    """A child process whose stdout lines are collected by a thread."""

    def __init__(self, argv: list[str], tmp: Path, name: str) -> None:
        env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "OPENBLAS_NUM_THREADS": "1",
            "XDG_CONFIG_HOME": str(tmp / "xdg"),
            "XDG_DATA_HOME": str(tmp / "xdg"),
            "XDG_CACHE_HOME": str(tmp / "xdg"),
        }
        self.name = name
        self.err = open(tmp / f"{name}.stderr", "w+")  # noqa: SIM115 - closed in wait()
        self.p = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=self.err,
            text=True,
            cwd=ROOT,
            env=env,
            stdin=subprocess.PIPE,
        )
        self.lines: list[str] = []
        self._q: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))
            self._q.put(line.rstrip("\n"))

    def wait_line(self, prefix: str, timeout: float = 30.0, *, contains: bool = False) -> str:
        """The first line starting with ``prefix`` (``contains``: holding it anywhere) on stdout
        (the console report) or stderr (the log lines: ``flutterwatch monitor: RUN: listening
        on ...``)."""
        hit = (lambda ln: prefix in ln) if contains else (lambda ln: ln.startswith(prefix))
        deadline = time.monotonic() + timeout
        seen_err = 0
        while time.monotonic() < deadline:
            # whole lines only: a line still being written is looked at again when complete
            err_lines = self.stderr().split("\n")[:-1]
            for line in err_lines[seen_err:]:
                if hit(line):
                    return line
            seen_err = len(err_lines)
            try:
                line = self._q.get(timeout=0.1)
            except queue.Empty:
                if self.p.poll() is not None and self._q.empty():
                    if any(hit(ln) for ln in self.stderr().splitlines()[seen_err:]):
                        continue
                    break
                continue
            if hit(line):
                return line
        pytest.fail(
            f"{self.name}: no line starting {prefix!r} within {timeout} s; "
            f"stdout: {self.lines[-10:]}; stderr: {self.stderr()[-2000:]}"
        )

    def stderr(self) -> str:
        self.err.flush()
        return Path(self.err.name).read_text()

    def wait(self, timeout: float = 60.0) -> int:
        try:
            rc = self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            pytest.fail(
                f"{self.name} did not exit within {timeout} s; stdout: "
                f"{self.lines[-10:]}; stderr: {self.stderr()[-2000:]}"
            )
        return rc

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


@pytest.fixture
def procs():
    started: list[Proc] = []
    yield started
    for p in started:
        p.kill()
        p.err.close()


@pytest.fixture(scope="session")
def bah_loci(tmp_path_factory) -> Path:
    from tests.service.simfeed import write_bah_loci

    return write_bah_loci(tmp_path_factory.mktemp("loci") / "bah_loci.json")


def start_monitor(
    procs: list[Proc],
    tmp: Path,
    port: int,
    loci: Path,
    *args: str,
    config: dict | None = None,
    name: str = "monitor",
) -> Proc:
    argv = [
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
        *args,
    ]
    if config is not None:
        path = tmp / f"{name}-config.json"
        path.write_text(json.dumps(config))
        argv += ["--alarm-config", str(path)]
    p = Proc(argv, tmp, name)
    procs.append(p)
    p.wait_line(": listening on ", timeout=30, contains=True)
    return p


def start_simulate(
    procs: list[Proc], tmp: Path, port: int, model: Path, schedule: dict, *args: str
) -> Proc:
    """``flutterwatch simulate MODEL --schedule`` (``schedule`` written to ``tmp``), 5 % noise,
    seed 1 and 25x real time unless ``args`` say otherwise, connected to a monitor on ``port``."""
    path = tmp / "schedule.json"
    path.write_text(json.dumps(schedule))
    argv = [sys.executable, "-m", "flutterwatch.cli", "simulate", str(model)]
    argv += ["--schedule", str(path), "--noise", "5", "--seed", "1", "--speedup", "25"]
    argv += ["--connect", f"tcp/127.0.0.1:{port}", "--aircraft", "test", "--wait", "20", *args]
    p = Proc(argv, tmp, "simulate")
    procs.append(p)
    return p


def start_publisher(
    procs: list[Proc], tmp: Path, port: int, *args: str, name: str = "publisher"
) -> Proc:
    argv = [
        sys.executable,
        str(PUBLISHER),
        "--endpoint",
        f"tcp/127.0.0.1:{port}",
        "--aircraft",
        "test",
        *args,
    ]
    p = Proc(argv, tmp, name)
    procs.append(p)
    p.wait_line("ready", timeout=30)
    return p
