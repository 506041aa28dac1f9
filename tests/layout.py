"""The installed layout, staged from the checkout: ``flutterwatch/<sub>`` for every mapped folder.

``pyproject.toml`` maps the top-level folders onto subpackages of ``flutterwatch``; tools that walk
a package's directory (import-linter) need them where a wheel puts them. :func:`stage` copies the
Python files there (the same tree a wheel holds), read from the same mapping.
"""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def package_dirs() -> dict[str, str]:
    """``{"flutterwatch.predictor": "predictor", ...}`` as ``pyproject.toml`` declares them."""
    with open(REPO / "pyproject.toml", "rb") as f:
        return dict(tomllib.load(f)["tool"]["setuptools"]["package-dir"])


def stage(dest: Path) -> Path:
    """Copy the packages into ``dest/flutterwatch/...``; returns ``dest`` (put it on sys.path)."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name, folder in sorted(package_dirs().items(), key=lambda kv: kv[0].count(".")):
        target = dest.joinpath(*name.split("."))
        shutil.copytree(REPO / folder, target, ignore=ignore, dirs_exist_ok=True)
    return dest
