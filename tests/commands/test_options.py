"""The command-line conventions of issue #16: renamed flags and their aliases, defaults in help,
--units, identify's CSV layout (delimiter, units row, time column), --fail-on, a closed pipe.

Identification runs on a synthetic two-mode record with known truth (tests/identify/synthetic.py:
9.5 Hz at 2 %, 19 Hz at 1.5 %, 100 Hz, 200 s); 1 % on the frequency is a loose, certain bound
(sigma_f/f ~ 0.1 % at this length), and every variant of the file must give the same modes as
the plain comma-separated one *exactly* (the same numbers read, the same computation).
"""

from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest

from flutterwatch.cli import main
from flutterwatch.commands._identify_input import read_csv_record
from flutterwatch.commands._options import fail_on_code
from flutterwatch.service import display
from flutterwatch.service.progress import Progress
from tests.identify.synthetic import simulate_modal
from tests.identify.test_matching import BEND, CPS, TORS, write_loci
from tests.replay.conftest import live  # noqa: F401 - the recorded live session (a fixture)

RATE = 100.0


@pytest.fixture(scope="module")
def record():
    shapes = np.column_stack([BEND, TORS])
    y, truth = simulate_modal([9.5, 19.0], [0.02, 0.015], shapes, RATE, 200.0, seed=21)
    return y, truth


@pytest.fixture
def live_session(live):  # noqa: F811 - the imported fixture
    return live.mcap, live.report


@pytest.fixture(autouse=True)
def _si():
    yield
    display.set_speed_unit("si")  # --units is process-wide: back to the default after each test


def _identify(tmp_path, csv, *extra):
    out = tmp_path / f"{csv.stem}.json"
    rc = main(["identify", str(csv), "--band", "2:30", "--out", str(out), *extra])
    return rc, (json.loads(out.read_text()) if rc == 0 else None)


def _write(path, header, rows, delimiter=",", units=None, fmt="%.17g"):
    lines = [delimiter.join(header)] + ([delimiter.join(units)] if units else [])
    lines += [delimiter.join(fmt % v for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------------------------
# CSV: time column, units row, delimiter


def test_csv_time_column_gives_the_rate_and_is_not_a_channel(tmp_path, record):
    y, truth = record
    plain = _write(tmp_path / "plain.csv", CPS, y)
    t = np.arange(y.shape[0]) / RATE
    timed = _write(tmp_path / "timed.csv", ("time [s]", *CPS), np.column_stack([t, y]))
    rc0, ref = _identify(tmp_path, plain, "--rate", "100")
    rc1, res = _identify(tmp_path, timed)  # no --rate: 1 / median step = 100 Hz
    assert rc0 == rc1 == 0
    assert res["channels"] == list(CPS) and res["rate_hz"] == pytest.approx(RATE, rel=1e-12)
    assert res["source"]["time_column"] == "time [s]"
    assert [m["frequency_hz"] for m in res["modes"]] == [m["frequency_hz"] for m in ref["modes"]]
    for m, f in zip(res["modes"], truth.frequency_hz):
        assert m["frequency_hz"] == pytest.approx(f, rel=0.01)


@pytest.mark.parametrize("delimiter", [";", "\t", " "])
def test_csv_delimiter_and_units_row(tmp_path, record, delimiter):
    y, _ = record
    t_ms = 1000.0 * np.arange(y.shape[0]) / RATE
    units = ("ms", *("m/s^2",) * len(CPS))
    p = _write(tmp_path / "d.csv", ("t", *CPS), np.column_stack([t_ms, y]), delimiter, units)
    rec = read_csv_record(p)
    assert rec.delimiter == delimiter and rec.time_column == "t"
    assert rec.units == ("m/s^2",) * len(CPS)
    assert rec.rate_hz == pytest.approx(RATE, rel=1e-9)  # ms steps of 10.000...: 1e-9 rounding
    np.testing.assert_array_equal(rec.samples, y)  # %.17g round-trips float64 exactly


def test_csv_rate_must_agree_with_the_time_column_and_be_uniform(tmp_path, record, capsys):
    y, _ = record
    t = np.arange(y.shape[0]) / RATE
    p = _write(tmp_path / "t.csv", ("time_s", *CPS), np.column_stack([t, y]))
    rc, _ = _identify(tmp_path, p, "--rate", "200")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "differs from the time column's 100 Hz" in err[0]
    t2 = t.copy()
    t2[500:] += 0.05  # a 50 ms gap after row 500: not uniformly sampled
    p2 = _write(tmp_path / "gap.csv", ("time_s", *CPS), np.column_stack([t2, y]))
    rc, _ = _identify(tmp_path, p2)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not uniformly sampled" in err[0] and "row 500" in err[0]


# ---------------------------------------------------------------------------------------------
# renamed flags and aliases


def test_identify_airspeed_and_its_deprecated_alias(tmp_path, record, capsys):
    y, _ = record
    csv = _write(tmp_path / "r.csv", CPS, y)
    loci = str(write_loci(tmp_path / "loci.json"))
    rc, new = _identify(tmp_path, csv, "--rate", "100", "--loci", loci, "--airspeed", "25")
    assert rc == 0 and "deprecated" not in capsys.readouterr().err
    rc, old = _identify(
        tmp_path, csv, "--rate", "100", "--loci", loci, "--speed", "25", "--overwrite"
    )
    err = capsys.readouterr().err
    assert rc == 0 and "--speed is deprecated, use --airspeed" in err
    assert (
        [m["predicted_mode"] for m in old["modes"]]
        == [m["predicted_mode"] for m in new["modes"]]
        == [1, 2]
    )
    assert old["loci"]["speed"] == new["loci"]["speed"] == 25.0


def test_frequency_only_matching_is_a_visible_warning(tmp_path, record, capsys):
    y, _ = record
    csv = _write(tmp_path / "r.csv", [f"x{k}" for k in range(len(CPS))], y)  # not control points
    rc, res = _identify(
        tmp_path,
        csv,
        "--rate",
        "100",
        "--loci",
        str(write_loci(tmp_path / "loci.json")),
        "--airspeed",
        "25",
    )
    err = capsys.readouterr().err
    n = sum("matched_by_frequency_only" in m["quality"] for m in res["modes"])
    assert rc == 0 and n == 2
    assert f"warning: {n} of {len(res['modes'])} modes matched by frequency only" in err


@pytest.mark.parametrize(
    "command, new, old",
    [
        ("replay", "--speedup", "--speed"),
        ("replay", "--config", "--alarm-config"),
        ("monitor", "--config", "--alarm-config"),
        ("campaign", "--config", "--alarm-config"),
        ("identify", "--airspeed", "--speed"),
    ],
)
def test_help_lists_the_new_name_with_its_alias_and_shows_defaults(command, new, old, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert e.value.code == 0
    assert f"{new} " in out and f"{old} " in out and f"{old}: deprecated alias" in out
    assert "--units {si,knots,ft/s}" in out and "(default: si)" in out


def test_every_option_of_every_command_has_help_and_predict_method_shows_its_default(capsys):
    import argparse
    import importlib

    from flutterwatch.cli import COMMANDS
    from flutterwatch.commands._options import add_common

    for name in COMMANDS:
        p = argparse.ArgumentParser()
        importlib.import_module(f"flutterwatch.commands.{name}").add_arguments(p)
        add_common(p)
        missing = [a.option_strings for a in p._actions if not a.help]
        assert not missing, (name, missing)
    with pytest.raises(SystemExit):
        main(["predict", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "transient strip; pk: the p-k method (default: transient)" in out


# ---------------------------------------------------------------------------------------------
# --units, --fail-on, progress, a closed pipe


def test_units_convert_only_what_is_printed():
    # 1 kn = 1852/3600 m/s and 1 ft = 0.3048 m exactly (definitions)
    assert display.speed(352.0) == "352.0 m/s EAS"
    display.set_speed_unit("knots")
    assert display.speed(352.0) == f"{352.0 * 3600 / 1852:.1f} kn EAS" == "684.2 kn EAS"
    display.set_speed_unit("ft/s")
    assert display.speed(352.0, eas=False) == "1154.9 ft/s"
    assert display.pct_pm(0.0299, 0.008) == "2.99 ± 0.80 %"
    assert display.hz_rad(3.4) == "3.40 Hz (21.36 rad/s)"  # 2 pi 3.4 = 21.363


@pytest.mark.parametrize(
    "levels, fail_on, code",
    [
        ([], "caution", 0),
        (["advisory"], "caution", 0),
        (["caution"], "caution", 1),
        (["caution"], "warning", 0),
        (["advisory", "warning"], "warning", 1),
        (["warning"], "caution", 1),
        (["warning"], None, 0),
    ],
)
def test_fail_on_code(levels, fail_on, code):
    assert fail_on_code([{"level": lv} for lv in levels], fail_on) == code


def test_replay_fail_on_exit_code_follows_the_alarms_raised(live_session, capsys):
    mcap, report = live_session
    worst = max(
        (a["level"] for a in report["alarms"]),
        key={"advisory": 1, "caution": 2, "warning": 3}.get,
        default=None,
    )
    codes = {
        lv: main(["replay", str(mcap), "--quiet", "--fail-on", lv]) for lv in ("caution", "warning")
    }
    assert codes == {
        "caution": int(worst in ("caution", "warning")),
        "warning": int(worst == "warning"),
    }
    assert main(["replay", str(mcap), "--quiet"]) == 0  # without --fail-on alarms do not fail


def test_no_traceback_on_a_closed_pipe(live_session):
    mcap, _ = live_session
    p = subprocess.run(
        f"{sys.executable} -m flutterwatch.cli replay {mcap} --quiet --table | head -1",
        shell=True,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.stdout.count("\n") == 1 and "Traceback" not in p.stderr and "Error" not in p.stderr


def test_progress_bar_on_a_terminal_and_lines_otherwise():
    now = [0.0]

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    lines, tty = io.StringIO(), Tty()
    for stream in (lines, tty):
        now[0] = 0.0
        p = Progress("replay", "s", stream=stream, every_s=5.0, after_s=2.0, clock=lambda: now[0])
        for k in range(1, 101):  # 100 steps of 0.5 s: 50 s of work
            now[0] = 0.5 * k
            p.update(k, 100)
        p.close()
    text = lines.getvalue().splitlines()
    # a line every 5 s from 5 s on (nothing in the first 2 s): at 5, 10, ..., 50 s
    assert len(text) == 10 and text[0].startswith("replay: 10 % (10/100 s), 5 s, 45 s left")
    # on a terminal: redrawn every 0.5 s step from 2 s on (k = 4..100), ended by a newline
    assert tty.getvalue().count("\r") == 97 and tty.getvalue().endswith("\n")
