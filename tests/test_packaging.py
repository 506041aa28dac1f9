"""The distribution as a user installs it: one import package ``flutterwatch``, the example model
inside it, the command working from a wheel outside the repository."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

import flutterwatch
from tests.layout import REPO, package_dirs


def _declared_packages() -> set[str]:
    with open(REPO / "pyproject.toml", "rb") as f:
        return set(tomllib.load(f)["tool"]["setuptools"]["packages"])


def test_every_package_folder_is_declared_and_nothing_else() -> None:
    found = set()
    for name, folder in package_dirs().items():
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / folder)
            found.add(".".join([name, *rel.parts]))
    assert found == _declared_packages()


def test_version_is_the_package_version() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "flutterwatch", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert r.stdout.strip() == f"flutterwatch {flutterwatch.__version__}"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # built from a copy of what the distribution is made of: a build writes build/ and
    # *.egg-info beside the sources, which must not land in the checkout
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    for folder in package_dirs().values():
        shutil.copytree(
            REPO / folder,
            src / folder,
            dirs_exist_ok=True,
            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"),
        )
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        check=True,
        timeout=600,
        capture_output=True,
    )
    (whl,) = out.glob("flutterwatch-*.whl")
    return whl


def test_the_wheel_holds_only_flutterwatch_with_its_data(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"flutterwatch"}  # never the generic names service/, predictor/, replay/
    for needed in (
        "flutterwatch/models/bah_wing.json",
        "flutterwatch/py.typed",
        "flutterwatch/service/schemas/flutterwatch_v1.proto",
        "flutterwatch/predictor/loci.py",
        "flutterwatch/simulator/simulate.py",
    ):
        assert needed in names, needed
    meta = (
        zipfile.ZipFile(wheel)
        .read(next(n for n in names if n.endswith(".dist-info/METADATA")))
        .decode()
    )
    assert f"Version: {flutterwatch.__version__}" in meta and "Project-URL" in meta


@pytest.mark.slow
def test_the_wheel_installs_and_runs_the_demo_outside_the_repository(
    wheel: Path, tmp_path: Path
) -> None:
    venv = tmp_path / "fresh"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)],
        check=True,
        timeout=300,
        capture_output=True,
    )
    # the dependencies come from this environment's site-packages (no network here); only the
    # wheel provides flutterwatch: the checkout is neither on the path nor the working directory
    site = Path(
        subprocess.run(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    (site / "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    where = subprocess.run(
        [str(py), "-c", "import flutterwatch; print(flutterwatch.__file__)"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert Path(where.stdout.strip()).is_relative_to(site)
    fw = str(venv / "bin" / "flutterwatch")
    r = subprocess.run(
        [fw, "--version"], cwd=work, env=env, capture_output=True, text=True, timeout=60
    )
    assert r.stdout.strip() == f"flutterwatch {flutterwatch.__version__}"
    r = subprocess.run(
        [fw, "demo", "--out", "D"], cwd=work, env=env, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    report = json.loads((work / "D" / "report.json").read_text())
    assert len(report["test_points"]) == 7  # the demo's schedule: seven test points
    assert (work / "D" / "session.mcap").stat().st_size > 0


def test_the_readme_layout_names_the_tree() -> None:
    """Every folder the README's layout block names exists, and every package folder is named."""
    text = (REPO / "README.md").read_text()
    block = text.split("## Layout", 1)[1].split("```", 2)[1]
    top = {
        ln.split("/")[0] for ln in block.splitlines() if ln[:1].isalpha() and "/" in ln.split()[0]
    }
    assert set(package_dirs().values()) <= top, set(package_dirs().values()) - top
    for name in top:
        assert (REPO / name).is_dir(), name
    for ln in block.splitlines():
        first = ln.split()[0] if ln.strip() else ""
        if ln.startswith("  ") and first.endswith("/"):  # a subfolder of the service
            assert (REPO / "service" / first).is_dir(), first
