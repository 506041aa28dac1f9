"""Never overwrite (issue #13, item 4): every output of every command that exists already is
refused with one line and exit 2 before any work starts, its bytes unchanged; ``--overwrite``
replaces it. The compose monitor records every run into a new folder (``--session-dir``)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from flutterwatch.commands import monitor as monitor_cmd
from tests.commands.conftest import MODEL, assert_one_line_error, run_cli

ORIGINAL = b"\x89recorded flight: must survive\x00" * 100


def existing(path: Path) -> Path:
    path.write_bytes(ORIGINAL)
    return path


def cases(tmp: Path, loci: Path) -> list[tuple[str, list[str], Path]]:
    """(name, argv, the existing output it names)."""
    csv = tmp / "rec.csv"
    csv.write_text("a,b\n" + "\n".join(f"{i % 7},{i % 5}" for i in range(200)) + "\n")
    sched = tmp / "schedule.json"
    sched.write_text("{}")
    fresh = tmp / "fresh"
    fresh.mkdir()
    out = {
        n: tmp / n
        for n in (
            "loci2.json",
            "p.png",
            "l.rrd",
            "modes.json",
            "s.mcap",
            "truth.json",
            "m.mcap",
            "m.rrd",
            "m.json",
            "r.json",
            "r.rrd",
            "r.png",
            "rec.mcap",
            "shot.png",
            "u.json",
            "ul.json",
        )
    }
    demo = tmp / "demo"
    demo.mkdir()
    return [
        (
            "predict --out",
            ["predict", MODEL, "--speeds", "100:1400:100", "--out", out["loci2.json"]],
            out["loci2.json"],
        ),
        (
            "predict --plot",
            [
                "predict",
                MODEL,
                "--speeds",
                "100:1400:100",
                "--out",
                fresh / "a.json",
                "--plot",
                out["p.png"],
            ],
            out["p.png"],
        ),
        (
            "predict --rrd",
            [
                "predict",
                MODEL,
                "--speeds",
                "100:1400:100",
                "--out",
                fresh / "b.json",
                "--rrd",
                out["l.rrd"],
            ],
            out["l.rrd"],
        ),
        (
            "identify --out",
            ["identify", csv, "--rate", "100", "--out", out["modes.json"]],
            out["modes.json"],
        ),
        (
            "simulate --mcap",
            ["simulate", MODEL, "--schedule", sched, "--mcap", out["s.mcap"]],
            out["s.mcap"],
        ),
        (
            "simulate --truth",
            [
                "simulate",
                MODEL,
                "--schedule",
                sched,
                "--mcap",
                fresh / "c.mcap",
                "--truth",
                out["truth.json"],
            ],
            out["truth.json"],
        ),
        ("monitor --mcap", ["monitor", "--loci", loci, "--mcap", out["m.mcap"]], out["m.mcap"]),
        ("monitor --rrd", ["monitor", "--loci", loci, "--rrd", out["m.rrd"]], out["m.rrd"]),
        ("monitor --report", ["monitor", "--loci", loci, "--report", out["m.json"]], out["m.json"]),
        (
            "replay --report",
            ["replay", tmp / "none.mcap", "--report", out["r.json"]],
            out["r.json"],
        ),
        ("replay --rrd", ["replay", tmp / "none.mcap", "--rrd", out["r.rrd"]], out["r.rrd"]),
        ("replay --plot", ["replay", tmp / "none.mcap", "--plot", out["r.png"]], out["r.png"]),
        (
            "update --out",
            ["update", tmp / "none.mcap", "--model", MODEL, "--out", out["u.json"]],
            out["u.json"],
        ),
        (
            "update --loci-out",
            [
                "update",
                tmp / "none.mcap",
                "--model",
                MODEL,
                "--out",
                fresh / "u.json",
                "--loci-out",
                out["ul.json"],
            ],
            out["ul.json"],
        ),
        ("recover OUT", ["recover", tmp / "none.mcap", out["rec.mcap"]], out["rec.mcap"]),
        ("screenshot OUT", ["screenshot", tmp / "none.rrd", out["shot.png"]], out["shot.png"]),
        ("demo --out", ["demo", "--out", demo], demo / "session.mcap"),
    ]


NAMES = [
    "predict --out",
    "predict --plot",
    "predict --rrd",
    "identify --out",
    "simulate --mcap",
    "simulate --truth",
    "monitor --mcap",
    "monitor --rrd",
    "monitor --report",
    "replay --report",
    "replay --rrd",
    "replay --plot",
    "recover OUT",
    "screenshot OUT",
    "demo --out",
]


@pytest.mark.parametrize("name", NAMES)
def test_an_existing_output_is_refused_and_left_unchanged(name, tmp_path, loci_file, capsys):
    table = {c[0]: c for c in cases(tmp_path, loci_file)}
    _, argv, target = table[name]
    existing(target)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    rc, out, err = run_cli(argv, capsys)
    assert_one_line_error(
        rc,
        err,
        "already exist",
        "--overwrite",
        target.name if name != "demo --out" else "session.mcap",
    )
    assert target.read_bytes() == ORIGINAL
    assert sorted(p.name for p in tmp_path.rglob("*")) == before, "no work was started"


def test_overwrite_replaces_a_predict_output(tmp_path, capsys):
    out = existing(tmp_path / "loci.json")
    rc, _, err = run_cli(
        ["predict", MODEL, "--speeds", "100:1400:100", "--out", out, "--overwrite"], capsys
    )
    assert rc == 0, err
    assert out.read_bytes() != ORIGINAL and out.read_text().startswith("{")


def test_refused_outputs_name_what_is_wrong(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    for target, needle in (
        (tmp_path / "adir", "is a directory"),
        (tmp_path / "afile" / "x.png", "is not a folder"),
        (tmp_path / "no" / "x.png", "does not exist"),
    ):
        rc, _, err = run_cli(
            [
                "predict",
                MODEL,
                "--speeds",
                "100:1400:100",
                "--out",
                tmp_path / "l.json",
                "--plot",
                target,
            ],
            capsys,
        )
        assert_one_line_error(rc, err, "--plot", needle)
    rc, _, err = run_cli(
        [
            "predict",
            MODEL,
            "--speeds",
            "100:1400:100",
            "--out",
            tmp_path / "l.json",
            "--plot",
            tmp_path / "l.json",
        ],
        capsys,
    )
    assert_one_line_error(rc, err, "the same file")
    assert not (tmp_path / "l.json").exists()


def _monitor_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    monitor_cmd.add_arguments(p)
    return p.parse_args(argv)


def test_session_dir_gives_every_run_a_new_folder(tmp_path, loci_file):
    argv = [
        "--loci",
        str(loci_file),
        "--session-dir",
        str(tmp_path / "sessions"),
        "--mcap",
        "session.mcap",
        "--rrd",
        "session.rrd",
        "--report",
        "report.json",
    ]
    first = monitor_cmd.config_from_args(_monitor_args(argv))
    Path(first.mcap_path).parent.mkdir(parents=True)
    existing(Path(first.mcap_path))  # the first run recorded a flight, then crashed
    second = monitor_cmd.config_from_args(_monitor_args(argv))  # the restart
    assert first.run_id != second.run_id
    for a, b in (
        (first.mcap_path, second.mcap_path),
        (first.rrd_path, second.rrd_path),
        (first.report_path, second.report_path),
    ):
        assert Path(a).parent != Path(b).parent and Path(a).name == Path(b).name
        assert Path(b).parent.parent == tmp_path / "sessions"
        assert second.run_id in Path(b).parent.name
    assert Path(first.mcap_path).read_bytes() == ORIGINAL


def test_an_output_that_is_an_input_is_refused_even_with_overwrite(tmp_path, loci_file, capsys):
    model = tmp_path / "model.json"
    model.write_bytes(MODEL.read_bytes())
    loci = tmp_path / "loci.json"
    loci.write_bytes(loci_file.read_bytes())
    for argv, flag in (
        (["predict", model, "--speeds", "100:1400:100", "--out", model], "--out"),
        (["monitor", "--loci", loci, "--report", loci], "--report"),
        (["replay", loci, "--report", loci], "--report"),
    ):
        rc, _, err = run_cli([*argv, "--overwrite"], capsys)
        assert_one_line_error(rc, err, flag, "is the input file")
    assert model.read_bytes() == MODEL.read_bytes() and loci.read_bytes() == loci_file.read_bytes()
