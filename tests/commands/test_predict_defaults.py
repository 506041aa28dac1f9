"""``flutterwatch predict MODEL`` with nothing else: the speed range from the model, the loci
beside it, an existing loci file refused (predictor/speeds.py, docs/predictor.md)."""

from __future__ import annotations

import hashlib
import shutil

import pytest

from flutterwatch.commands.predict import default_out
from flutterwatch.predictor.locifile import read_loci
from tests.commands.conftest import MODEL, assert_one_line_error, run_cli


def test_predict_with_only_the_model_writes_loci_past_flutter_beside_it(tmp_path, capsys):
    model = tmp_path / "wing.json"
    shutil.copy(MODEL, model)
    rc, out, err = run_cli(["predict", model], capsys)
    assert rc == 0, err
    loci_path = tmp_path / "wing.loci.json"
    assert f"wrote {loci_path}" in out
    assert "speeds 10:1450:10 ft/s" in out and "first flutter found by a scan" in out
    loci = read_loci(loci_path)
    assert loci.speeds[0] == pytest.approx(10.0) and loci.speeds[-1] == pytest.approx(1450.0)
    assert loci.flutter[0]["speed"] == pytest.approx(1154.8, abs=0.1)  # the demo's figure
    assert loci.divergence[0]["speed"] == pytest.approx(1419.9, abs=0.1)  # the paper's
    digest = hashlib.sha256(loci_path.read_bytes()).hexdigest()
    rc, out, err = run_cli(["predict", model], capsys)  # again: refused, the first kept
    assert_one_line_error(rc, err, "wing.loci.json", "--overwrite")
    assert hashlib.sha256(loci_path.read_bytes()).hexdigest() == digest


def test_given_speeds_are_used_as_given(tmp_path, capsys):
    out_path = tmp_path / "l.json"
    rc, out, err = run_cli(
        ["predict", MODEL, "--speeds", "100:1400:100", "--out", out_path], capsys
    )
    assert rc == 0, err
    assert "found by a scan" not in out
    assert read_loci(out_path).speeds[-1] == pytest.approx(1400.0)


@pytest.mark.parametrize(
    "model, want",
    [
        ("a/wing.json", "a/wing.loci.json"),
        ("wing", "wing.loci.json"),
        ("w.v2.json", "w.v2.loci.json"),
    ],
)
def test_default_out_is_beside_the_model(model, want):
    assert default_out(model) == want
