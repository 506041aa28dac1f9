"""`flutterwatch identify` end to end on files written here."""

import json

import numpy as np
import pytest

from flutterwatch.cli import main
from tests.identify.synthetic import simulate_modal
from tests.identify.test_matching import BEND, CPS, TORS, write_loci


@pytest.fixture(scope="module")
def record():
    # modes at 9.5 Hz (bending) and 19 Hz (torsion): the loci's predictions at speed 25
    shapes = np.column_stack([BEND, TORS])
    y, truth = simulate_modal([9.5, 19.0], [0.02, 0.015], shapes, 100.0, 200.0, seed=21)
    return y, truth


def test_csv_with_loci(tmp_path, record, capsys):
    y, truth = record
    csv = tmp_path / "run.csv"
    np.savetxt(csv, y, delimiter=",", header=",".join(CPS), comments="")
    out = tmp_path / "modes.json"
    rc = main(
        [
            "identify",
            str(csv),
            "--rate",
            "100",
            "--band",
            "2:30",
            "--loci",
            str(write_loci(tmp_path / "loci.json")),
            "--speed",
            "25",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    res = json.loads(out.read_text())
    modes = res["modes"]
    assert [m["predicted_mode"] for m in modes] == [1, 2]
    for m, f in zip(modes, truth.frequency_hz):
        assert m["mac"] > 0.95
        # 200 s, zeta 0.02 at 9.5 Hz: sigma_f/f ~ 0.1 %; 1 % is a loose, certain bound
        assert m["frequency_hz"] == pytest.approx(f, rel=0.01)
        assert m["frequency_hz_std"] > 0 and m["damping_ratio_std"] > 0
    assert res["units"]["frequency_hz"] == "Hz" and res["channels"] == list(CPS)
    assert "Hz" in capsys.readouterr().out


def test_npy_with_names_and_channel_subset(tmp_path, record):
    y, _ = record
    npy = tmp_path / "run.npy"
    np.save(npy, y)
    out = tmp_path / "m.json"
    rc = main(
        [
            "identify",
            str(npy),
            "--rate",
            "100",
            "--names",
            *CPS,
            "--channels",
            "s1_h1",
            "s2_h3",
            "--band",
            "2:30",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    res = json.loads(out.read_text())
    assert res["channels"] == ["s1_h1", "s2_h3"]
    assert len(res["modes"]) == 2 and all(m["predicted_mode"] is None for m in res["modes"])


@pytest.mark.parametrize(
    "case, message",
    [
        ("nan", "non-finite"),
        ("constant", "constant channel"),
        ("short", "too short"),
        ("mcap", "not an MCAP file"),
        ("header", "header"),
    ],
)
def test_bad_data_is_a_one_line_error(tmp_path, record, capsys, case, message):
    y = record[0][:, :2].copy()
    path = tmp_path / "bad.csv"
    if case == "nan":
        y[5, 1] = np.nan
    elif case == "constant":
        y[:, 0] = 0.25
    elif case == "short":
        y = y[:300]
    if case == "mcap":
        path = tmp_path / "x.mcap"
        path.write_bytes(b"")
    elif case == "header":
        np.savetxt(path, y, delimiter=",")
    else:
        np.savetxt(path, y, delimiter=",", header="a,b", comments="")
    rc = main(
        [
            "identify",
            str(path),
            "--rate",
            "100",
            "--band",
            "2:30",
            "--out",
            str(tmp_path / "o.json"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "o.json").exists()  # nothing made up


def test_console_shows_the_sizing_flags_and_the_output_the_sub_bands(tmp_path, record, capsys):
    y, truth = record
    npy = tmp_path / "run.npy"
    np.save(npy, y)
    # hand-sized: 9 block rows at 100 Hz (band 2:30 is not decimated: 100 < 3 x 30) -> lags
    # 17 / 100 = 0.17 s, 1.6 periods of 9.5 Hz (flagged) and 3.2 of 19 Hz (not)
    out = tmp_path / "hand.json"
    assert (
        main(
            [
                "identify",
                str(npy),
                "--rate",
                "100",
                "--band",
                "2:30",
                "--max-order",
                "20",
                "--block-rows",
                "9",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    res = json.loads(out.read_text())
    by_f = {round(m["frequency_hz"]): m for m in res["modes"]}
    assert "short_lags" in by_f[9]["quality"] and "short_lags" not in by_f[19]["quality"]
    lines = capsys.readouterr().out.splitlines()
    assert any("[short_lags" in ln and ln.strip().startswith("9.") for ln in lines), lines
    assert res["bands"] == []  # one hand-sized band
    # the defaults: 0.5 Hz .. 40 Hz in two-octave sub-bands, both modes found once, unflagged;
    out = tmp_path / "auto.json"
    assert main(["identify", str(npy), "--rate", "100", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    # 6.3 octaves: tops at 40 Hz, then where the decimation lands (100 / 3q Hz): 16.7 (q = 2),
    # 8.3, 4.2, 2.1 Hz; the lowest from 0.5 Hz
    assert [round(b["hi_hz"], 2) for b in res["bands"]] == [2.08, 4.17, 8.33, 16.67, 40.0]
    assert res["band_hz"] == [0.5, 40.0]
    for f in truth.frequency_hz:
        near = [m for m in res["modes"] if abs(m["frequency_hz"] / f - 1) < 0.01]
        assert len(near) == 1
        assert not set(near[0]["quality"]) & {"short_lags", "cut_band", "near_band_edge"}


def test_with_no_out_the_modes_go_beside_the_data_and_are_never_overwritten(
    tmp_path, record, capsys
):
    # the command line as a new user types it: data and rate, nothing else
    y, truth = record
    npy = tmp_path / "run.npy"
    np.save(npy, y)
    assert main(["identify", str(npy), "--rate", "100"]) == 0
    out = tmp_path / "run.modes.json"
    res = json.loads(out.read_text())
    for f in truth.frequency_hz:
        assert sum(abs(m["frequency_hz"] / f - 1) < 0.01 for m in res["modes"]) == 1
    assert f"wrote {out}" in capsys.readouterr().err
    first = out.read_bytes()
    assert main(["identify", str(npy), "--rate", "100", "--band", "2:30"]) == 2  # exists
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already exists" in err[0] and "--overwrite" in err[0]
    assert out.read_bytes() == first  # the first result kept
    assert main(["identify", str(npy), "--rate", "100", "--band", "2:30", "--overwrite"]) == 0
    assert out.read_bytes() != first
    from flutterwatch.commands.identify import default_out

    assert default_out("s/flight3.mcap", "TP3") == "s/flight3.TP3.modes.json"
