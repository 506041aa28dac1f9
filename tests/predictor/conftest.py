from pathlib import Path

import pytest

from predictor.model import load_model

ROOT = Path(__file__).resolve().parents[2]
BAH = ROOT.parent / "shared" / "data" / "bah_wing.json"


@pytest.fixture(scope="session")
def bah():
    if not BAH.exists():
        pytest.fail(f"reference model missing: {BAH}")
    return load_model(BAH)
