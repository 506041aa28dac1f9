"""``flutterwatch update SESSION``: the pre-test model the session records, found without
options (the monitor's ``model.json`` attachment is covered by tests/service/test_model_update.py;
here the model embedded in the session's loci, and a session that records none)."""

from __future__ import annotations

import numpy as np
import pytest

from flutterwatch import cli
from flutterwatch.commands.update import default_out, recorded_model_document
from flutterwatch.predictor.errors import ModelError
from flutterwatch.predictor.jsonfile import read_json
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.locifile import write_loci
from flutterwatch.predictor.model import load_model
from flutterwatch.service import wire
from flutterwatch.service.model_source import model_extra
from flutterwatch.service.monitor import MonitorConfig, open_mcap
from flutterwatch.service.sinks.adapters import McapLogSink
from flutterwatch.service.sources.sequence import SequenceTracker
from flutterwatch.service.stream import Received
from tests.service.simfeed import BAH


def _session(tmp_path, loci_path) -> str:
    """A session of four accelerometer blocks, the loci attached, no model attached."""
    keys = wire.Keys("flutterwatch", "test")
    path = tmp_path / "flight.mcap"
    cfg = MonitorConfig(loci_path=str(loci_path), keys=keys)
    sink = McapLogSink(
        open_mcap(str(path), cfg, "monitor", loci_path.read_bytes()), keys, lambda: 0
    )
    tracker = SequenceTracker()
    rng = np.random.default_rng(0)
    for k in range(4):
        v = wire.AccelBlock(
            "run",
            k,
            k * 125_000_000,
            512.0,
            ("a", "b"),
            ("m/s^2",) * 2,
            rng.standard_normal((64, 2)).astype(np.float32),
        )
        sink.handle(
            Received("accel", keys.accel, v, k + 1, wire.encode(v), tracker.check("run", k))
        )
    sink.close()
    return str(path)


@pytest.fixture(scope="module")
def model():
    return load_model(BAH)


def test_the_loci_embedded_model_is_the_default(tmp_path, model):
    loci = tmp_path / "loci.json"
    write_loci(
        loci, compute_loci(model, np.linspace(0.0, 1200.0, 7)), model.units, model_extra(BAH)
    )
    session = _session(tmp_path, loci)
    raw, where = recorded_model_document(session, None)
    assert raw == read_json(BAH, "model file", ModelError)
    assert where == "the session's loci (model_document)"
    assert default_out(session) == str(tmp_path / "flight.updated-model.json")


def test_a_session_recording_no_model_is_a_one_line_error(tmp_path, model, capsys):
    loci = tmp_path / "loci.json"
    write_loci(loci, compute_loci(model, np.linspace(0.0, 1200.0, 7)), model.units)
    session = _session(tmp_path, loci)
    assert cli.main(["update", session]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "records no model" in err[0] and "--model" in err[0], err
    assert not (tmp_path / "flight.updated-model.json").exists()
