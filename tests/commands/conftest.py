"""Helpers of the command-line robustness tests: run ``flutterwatch`` in-process or as a child."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from flutterwatch.cli import NET_MESSAGES, main

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models" / "bah_wing.json"


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``flutterwatch ARGV`` in this process: (exit code, stdout, stderr)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own usage errors (exit 2, usage + one error line)
        rc = int(exc.code or 0)
    out, err = capsys.readouterr()
    return rc, out, err


def run_child(
    argv: list[str], cwd: Path, timeout: float = 120, **kw
) -> subprocess.CompletedProcess:
    """``python -m flutterwatch.cli ARGV`` as a child process (real signals, real stdout)."""
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "XDG_CONFIG_HOME": str(cwd / ".xdg"),
        "XDG_DATA_HOME": str(cwd / ".xdg"),
        "XDG_CACHE_HOME": str(cwd / ".xdg"),
    }
    return subprocess.run(
        [sys.executable, "-m", "flutterwatch.cli", *map(str, argv)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        **kw,
    )


def assert_one_line_error(rc: int, err: str, *needles: str) -> None:
    """Exit 2, exactly one non-empty line on stderr naming ``needles``, no traceback."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert lines[0].startswith("flutterwatch "), lines
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert not any(m in lines[0] for m in NET_MESSAGES), "the CLI's last resort, not a loader"


@pytest.fixture(scope="session")
def loci_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A coarse loci file of the BAH wing (1 s to compute)."""
    path = tmp_path_factory.mktemp("loci") / "loci.json"
    assert main(["predict", str(MODEL), "--speeds", "100:1400:100", "--out", str(path)]) == 0
    return path
