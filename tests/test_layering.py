"""The layering of the packages (README "Layout"), enforced with import-linter.

The contracts are in ``pyproject.toml`` (``[tool.importlinter]``); they are checked on the
installed layout (:func:`tests.layout.stage`), and a deliberately wrong import must break them,
so the check is known to bite.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.layout import REPO, stage

LINT = Path(sys.executable).with_name("lint-imports")


def _lint(root: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run(
        [str(LINT), str(REPO / "pyproject.toml"), "--no-cache"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def staged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return stage(tmp_path_factory.mktemp("layout"))


def test_the_layering_contracts_hold(staged: Path) -> None:
    r = _lint(staged)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 kept, 0 broken" in r.stdout, r.stdout


@pytest.mark.parametrize(
    ("module", "bad_import", "contract"),
    [
        ("predictor/loci.py", "import flutterwatch.service.pipeline", "layers"),
        ("identify/ssi.py", "import zenoh", "the numerical core"),
        (
            "service/pipeline.py",
            "import flutterwatch.service.transport",
            "the pipeline and its contract",
        ),
    ],
)
def test_a_wrong_import_breaks_a_contract(
    tmp_path: Path, module: str, bad_import: str, contract: str
) -> None:
    root = stage(tmp_path)
    f = root / "flutterwatch" / module
    f.write_text(f.read_text() + f"\n{bad_import}  # deliberately wrong\n")
    r = _lint(root)
    assert r.returncode != 0
    # the contract named is broken (a transitive one may break too: the pipeline imports the
    # identification core, so zenoh in identify also breaks "the pipeline ... no transport")
    verdicts = [
        line for line in r.stdout.splitlines() if line.rstrip().endswith(("KEPT", "BROKEN"))
    ]
    assert any(contract in v and v.rstrip().endswith("BROKEN") for v in verdicts), r.stdout


def test_the_pipeline_loads_no_transport() -> None:
    code = (
        "import sys, flutterwatch.service.pipeline; "
        "bad = [m for m in ('zenoh', 'rerun', 'mcap') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
