"""The house style, enforced: ruff's formatter (100 columns) and lint rules (pyproject.toml)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.layout import REPO

RUFF = Path(sys.executable).with_name("ruff")


def test_ruff_lint_is_clean() -> None:
    r = subprocess.run(
        [str(RUFF), "check", "--no-cache", "."],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


def test_ruff_format_is_applied() -> None:
    r = subprocess.run(
        [str(RUFF), "format", "--check", "--no-cache", "."],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
