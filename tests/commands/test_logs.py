"""Log lines: text by default (``flutterwatch CMD: [warning: ]...``), one JSON object per line with
``--log-format json`` (containers), through the standard logging module."""

from __future__ import annotations

import io
import json
import logging
import subprocess
import sys

from flutterwatch import logs


def test_text_lines_name_the_command_and_the_level() -> None:
    buf = io.StringIO()
    logs.configure("monitor", "info", "text", stream=buf)
    log = logging.getLogger("flutterwatch.service.monitor")
    log.info("run1: listening on a/b/*")
    log.warning("sink X: 3 errors,\n  last: disk full")
    log.debug("not shown at info")
    assert buf.getvalue().splitlines() == [
        "flutterwatch monitor: run1: listening on a/b/*",
        "flutterwatch monitor: warning: sink X: 3 errors, last: disk full",
    ]  # one line each


def test_json_lines_carry_level_logger_and_extra_fields() -> None:
    buf = io.StringIO()
    logs.configure("simulate", "warning", "json", stream=buf)
    log = logging.getLogger("flutterwatch.service.sources.simulated_run")
    log.info("hidden below warning")
    log.warning("nobody subscribed", extra={"accel_blocks": 976})
    (line,) = buf.getvalue().splitlines()
    doc = json.loads(line)
    assert doc["level"] == "warning" and doc["command"] == "simulate"
    assert doc["logger"] == "flutterwatch.service.sources.simulated_run"
    assert doc["message"] == "nobody subscribed" and doc["accel_blocks"] == 976
    assert doc["time"].endswith("+00:00")


def test_a_command_error_as_json(tmp_path) -> None:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flutterwatch",
            "--log-format",
            "json",
            "recover",
            str(tmp_path / "missing.mcap"),
            str(tmp_path / "out.mcap"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    (line,) = r.stderr.splitlines()
    doc = json.loads(line)
    assert doc["level"] == "error" and doc["command"] == "recover"
    assert "missing.mcap" in doc["message"]
