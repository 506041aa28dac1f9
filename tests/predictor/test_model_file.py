"""Model files: the reference wing loads as it is; bad files give one clear error naming the field."""

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from flutterwatch.predictor.errors import ModelError
from flutterwatch.predictor.locifile import read_loci
from flutterwatch.predictor.model import load_model, parse_model

from .conftest import BAH


@pytest.fixture()
def raw():
    return json.loads(BAH.read_text())


def test_reference_wing_loads_as_is(bah):
    assert bah.n_points == 10 and len(bah.strips) == 5
    assert bah.structure.kind == "flexibility" and bah.structure.rigid_body_modes is None
    assert bah.labels[:3] == ("s1_h1", "s1_h3", "s2_h1")
    assert bah.units.speed_m_s == pytest.approx(0.3048)


def mutate(raw, path, value):
    d = copy.deepcopy(raw)
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


BAD = [
    (("units",), KeyError, "units"),
    (("units", "force"), KeyError, "units.force"),
    (("units", "mass"), "kg", "inconsistent"),
    (("units", "length"), "furlong", "units.length"),
    (("colour",), "red", "unknown keys"),
    (("strips", 0, "chord"), "floppy", "strips[0].chord"),
    (("strips", 1, "semichord"), -1.0, "strips[1].semichord"),
    (("strips", 2, "xi"), 1.5, "strips[2].xi"),
    (("strips", 0, "spam"), 1, "strips[0]: unknown keys"),
    (("structure", "kind"), "rubber", "structure.kind"),
    (("structure", "mass"), [[1.0]], "structure.mass: must be 10x10"),
    (("reference", "density"), 0.0, "reference.density"),
    (("wagner", "beta"), [0.041, -0.32], "wagner.beta"),
    (("wagner", "alpha"), [0.165], "wagner"),
]


@pytest.mark.parametrize("path,value,needle", BAD)
def test_bad_fields_are_named(raw, path, value, needle):
    with pytest.raises(ModelError) as exc:
        parse_model(mutate(raw, path, value))
    assert needle in str(exc.value)


def test_non_symmetric_and_indefinite_matrices(raw):
    m = np.array(raw["structure"]["mass"])
    m[0, 1] += 1.0
    with pytest.raises(ModelError, match="structure.mass: not symmetric"):
        parse_model(mutate(raw, ("structure", "mass"), m.tolist()))
    a = np.array(raw["structure"]["flexibility"])
    a[0, 0] = -a[0, 0]
    with pytest.raises(ModelError, match="structure.flexibility: not positive definite"):
        parse_model(mutate(raw, ("structure", "flexibility"), a.tolist()))


def test_wagner_fit_option(raw):
    m = parse_model(mutate(raw, ("wagner",), {"fit": {"terms": 3}}))
    assert len(m.wagner.alpha) == 3 and sum(m.wagner.alpha) == pytest.approx(0.5)
    with pytest.raises(ModelError, match="wagner.fit.terms"):
        parse_model(mutate(raw, ("wagner",), {"fit": {"terms": 0}}))
    with pytest.raises(ModelError, match="needs all of k, C_real, C_imag"):
        parse_model(mutate(raw, ("wagner",), {"fit": {"terms": 2, "k": [0.1, 0.2]}}))


def test_unreadable_and_invalid_json(tmp_path):
    with pytest.raises(ModelError, match="cannot read"):
        load_model(tmp_path / "nope.json")
    p = tmp_path / "bad.json"
    p.write_text("{ not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        load_model(p)


def run_cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "flutterwatch.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_predict_command_writes_loci_and_table(tmp_path):
    out = tmp_path / "loci.json"
    png = tmp_path / "loci.png"
    r = run_cli(
        "predict",
        str(BAH),
        "--speeds",
        "100:1500:20",
        "--out",
        str(out),
        "--plot",
        str(png),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "flutter" in r.stdout and "divergence" in r.stdout
    loci = read_loci(out)
    assert loci.method == "transient" and loci.speed_m_s == pytest.approx(0.3048)
    assert [m.mode for m in loci.modes] == list(range(1, 11))
    assert loci.flutter[0]["mode"] == 2 and loci.flutter[0]["speed"] == pytest.approx(
        1154.8, rel=1e-3
    )
    assert loci.divergence[0]["speed"] == pytest.approx(1419.9, rel=2e-3)
    assert png.stat().st_size > 10_000
    # at the lowest speed mode 1 is the first bending mode: predicted frequency near 12.8 rad/s
    assert loci.at_speed(100.0)[0][1] == pytest.approx(12.8, rel=0.05)


def test_predict_command_bad_model_is_one_line(tmp_path):
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"units": {"length": "ft"}}))
    r = run_cli(
        "predict", str(p), "--speeds", "1:2:1", "--out", str(tmp_path / "x.json"), cwd=tmp_path
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    assert "model: missing required keys" in r.stderr or "units" in r.stderr
    r = run_cli(
        "predict", str(BAH), "--speeds", "5:1:1", "--out", str(tmp_path / "x.json"), cwd=tmp_path
    )
    assert r.returncode == 2 and "--speeds" in r.stderr


def test_pk_method_output(tmp_path):
    out = tmp_path / "pk.json"
    r = run_cli(
        "predict",
        str(BAH),
        "--speeds",
        "100:1300:25",
        "--out",
        str(out),
        "--method",
        "pk",
        "--modes",
        "3",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    loci = read_loci(out)
    assert loci.method == "pk"
    f = [c for c in loci.flutter if c["mode"] == 2][0]
    # exact-Theodorsen p-k flutter of the 2nd mode; the Jones-Wagner transient gives 1154.8
    # (1 % lower, see test_bah); the multi-term fit converges to this value (test_pk)
    assert f["speed"] == pytest.approx(1166.0, rel=2e-3)
