from pathlib import Path

import pytest

from predictor.model import load_model

ROOT = Path(__file__).resolve().parents[2]
BAH = ROOT / "models" / "bah_wing.json"  # the paper's example (copy of shared/data, checked in tests/deploy)


@pytest.fixture(scope="session")
def bah():
    if not BAH.exists():  # committed with the repository
        pytest.fail(f"reference model missing: {BAH}")
    return load_model(BAH)
