"""Fuzz the commands' inputs (issue #13, item 9): whatever the arguments and the files they name,
every command ends with exit 0 or a one-line error and exit 2, never a traceback.

Each example runs ``flutterwatch`` in-process (``flutterwatch.cli.main``, as the entry point does) on
files written for it: random bytes, random JSON, a valid model, schedule, loci file, CSV or MCAP
session with one value replaced by an arbitrary JSON value (NaN, +-inf, 1e308, nesting, wrong
types) or cut short at a random byte. An exception escaping ``main`` fails the example with its
traceback, so the error handling of the loaders is what is tested, not only the last-resort net.
"""

from __future__ import annotations

import json
import math
import socket
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flutterwatch.cli import NET_MESSAGES, main
from tests.commands.conftest import MODEL, ROOT

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

VALID_MODEL = json.loads(MODEL.read_text())
VALID_SCHEDULE = {
    "acceleration_s": 0.5,
    "points": [
        {"airspeed": 500.0, "dwell_s": 0.5, "name": "TP1"},
        {"airspeed": 650.0, "dwell_s": 0.5, "name": "TP2"},
    ],
}

json_value = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**20), 10**20)
    | st.sampled_from([0.0, -1.0, 1e308, -1e308, math.inf, -math.inf, math.nan, 1e-320])
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):  # the first entries stand for the rest
            out += _paths(v, (*prefix, i))
    return out


def _replace(doc: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    doc = json.loads(json.dumps(doc))
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return doc


@st.composite
def mutated(draw: st.DrawFn, doc: Any) -> bytes:
    """``doc`` with one value replaced, or random JSON, or random bytes, or ``doc`` cut short."""
    kind = draw(st.sampled_from(["replace", "replace", "delete", "json", "bytes", "cut"]))
    text = json.dumps(doc).encode()
    if kind == "json":
        return json.dumps(draw(json_value)).encode()
    if kind == "bytes":
        return draw(st.binary(max_size=200))
    if kind == "cut":
        return text[: draw(st.integers(0, len(text) - 1))]
    path = draw(st.sampled_from(_paths(doc)[1:]))
    if kind == "delete":
        new = json.loads(text)
        node = new
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
        return json.dumps(new).encode()
    return json.dumps(_replace(doc, path, draw(json_value))).encode()


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """Run the command; exit 0, or 2 with exactly one line on stderr; never a traceback."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse: usage errors (exit 2)
        rc = int(exc.code or 0)
        _, err = capsys.readouterr()
        assert rc == 2 and "Traceback" not in err, err
        return
    _, err = capsys.readouterr()
    assert "Traceback" not in err, err
    errors = [ln for ln in err.splitlines() if ": error: " in ln]
    if rc == 0:
        assert not errors, err
    else:
        assert rc == 2, (rc, err)
        assert len(errors) == 1 and errors[0].startswith("flutterwatch "), err
        # a loader's own message naming the file, not the CLI's last-resort one
        assert not any(m in errors[0] for m in NET_MESSAGES), err
        assert err.count("\n") <= 1 + sum(": warning: " in ln for ln in err.splitlines()), err


speeds_arg = st.one_of(
    st.sampled_from(
        [
            "100:1400:100",
            "0:inf:1",
            "nan:1:1",
            "1:0:1",
            "0:1e300:1e-300",
            "100:1400:0",
            "a:b:c",
            "1:2",
            "",
            "100:200:50",
        ]
    ),
    st.text(max_size=12),
)


@FUZZ
@given(
    model=mutated(VALID_MODEL),
    speeds=speeds_arg,
    modes=st.one_of(st.none(), st.integers(-3, 40)),
    method=st.sampled_from(["transient", "pk"]),
    extra=st.lists(
        st.sampled_from(
            [
                ["--density", "0"],
                ["--density", "nan"],
                ["--density", "1e308"],
                ["--density", "-1"],
                ["--eigen", "dense"],
                ["--eigen", "shift-invert"],
                ["--plot-modes", "0"],
            ]
        ),
        max_size=2,
    ),
)
def test_predict(model, speeds, modes, method, extra, capsys):
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "m.json").write_bytes(model)
        argv = [
            "predict",
            f"{d}/m.json",
            "--speeds",
            speeds,
            "--out",
            f"{d}/l.json",
            "--method",
            method,
        ] + (["--modes", str(modes)] if modes is not None else [])
        run(argv + [a for e in extra for a in e], capsys)


@pytest.fixture(scope="module")
def loci_doc(loci_file: Path) -> dict:
    doc = json.loads(loci_file.read_text())
    for m in doc["modes"]:  # keep the examples small: three speeds of shapes are enough
        m["shapes_real"], m["shapes_imag"] = m["shapes_real"][:3], m["shapes_imag"][:3]
    doc["shape_speeds"] = doc["shape_speeds"][:3]
    doc["modes"] = doc["modes"][:3]
    return doc


def test_identify_with_mutated_loci(loci_doc, tmp_path, capsys):
    """Mutated loci files through identify ``--loci`` (the loader the monitor and replay use)."""
    csv = tmp_path / "rec.csv"
    import numpy as np

    rng = np.random.default_rng(0)
    np.savetxt(
        csv,
        rng.standard_normal((2000, len(loci_doc["control_points"]))),
        delimiter=",",
        header=",".join(loci_doc["control_points"]),
        comments="",
    )

    @FUZZ
    @given(data=mutated(loci_doc), speed=st.sampled_from(["500", "-1", "1e308", "nan"]))
    def check(data: bytes, speed: str) -> None:
        p = tmp_path / "loci.json"
        p.write_bytes(data)
        out = tmp_path / "m.json"
        out.unlink(missing_ok=True)
        run(
            [
                "identify",
                csv,
                "--rate",
                "100",
                "--band",
                "0.5:20",
                "--loci",
                p,
                "--airspeed",
                speed,
                "--out",
                out,
            ],
            capsys,
        )

    check()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@FUZZ
@given(
    schedule=mutated(VALID_SCHEDULE),
    rate=st.sampled_from(["512", "0", "-5", "nan", "1e9", "64"]),
    sensors=st.sampled_from(["s5_h1,s5_h3", "all", "nope", "s5_h1.acc", "", ",,"]),
    extra=st.lists(
        st.sampled_from(
            [
                ["--block", "0"],
                ["--block", "-1"],
                ["--block", "100000000"],
                ["--noise", "nan"],
                ["--noise", "-1"],
                ["--noise", "1e308"],
                ["--start-ns", "-5"],
                ["--start-ns", "9000000000000000000"],
                ["--seed", "-1"],
                ["--mass-scale", "0"],
                ["--stiffness-scale", "nan"],
                ["--added-damping", "1e308"],
                ["--quantity", "vel"],
                ["--start-at-rest"],
            ]
        ),
        max_size=2,
    ),
)
def test_simulate(schedule, rate, sensors, extra, capsys):
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "s.json").write_bytes(schedule)
        run(
            [
                "simulate",
                MODEL,
                "--schedule",
                f"{d}/s.json",
                "--rate",
                rate,
                "--sensors",
                sensors,
                "--as-fast-as-possible",
                "--mcap",
                f"{d}/s.mcap",
                *[a for e in extra for a in e],
            ],
            capsys,
        )


@pytest.fixture(scope="module")
def session_bytes(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    from flutterwatch.service import wire
    from flutterwatch.service.recording.writer import SessionWriter
    from tests.replay.feed import messages

    path = tmp_path_factory.mktemp("fuzz") / "s.mcap"
    with SessionWriter(path, chunk_size=4096) as sink:
        for i, (stream, v) in enumerate(messages(2, "pub", 10**10)):
            if i > 200:
                break
            sink.write(wire.Keys("flutterwatch", "t").key(stream), v, 10**10 + i)
    return path.read_bytes()


def test_replay_recover_identify_with_damaged_sessions(session_bytes, tmp_path, capsys):
    @FUZZ
    @given(
        cut=st.integers(0, len(session_bytes)),
        flips=st.lists(
            st.tuples(st.integers(0, len(session_bytes) - 1), st.integers(0, 255)), max_size=4
        ),
        command=st.sampled_from(["replay", "recover", "identify"]),
    )
    def check(cut: int, flips: list[tuple[int, int]], command: str) -> None:
        data = bytearray(session_bytes[:cut])
        for at, b in flips:
            if at < len(data):
                data[at] = b
        p = tmp_path / "in.mcap"
        p.write_bytes(bytes(data))
        for f in ("out.mcap", "m.json"):
            (tmp_path / f).unlink(missing_ok=True)
        argv = {
            "replay": ["replay", p, "--quiet"],
            "recover": ["recover", p, tmp_path / "out.mcap"],
            "identify": ["identify", p, "--out", tmp_path / "m.json"],
        }[command]
        run(argv, capsys)

    check()


@FUZZ
@given(
    config=mutated(
        {
            "identify": {"band": [8.0, 40.0]},
            "segment": {"window_length_s": 4.0},
            "alarms": {"threshold": {"damping_ratio_min": 0.02}},
        }
    ),
    band=st.one_of(st.none(), st.text(max_size=8), st.sampled_from(["1:2", "2:1", "nan:3"])),
)
def test_monitor_configuration(config, band, loci_file, capsys):
    """The monitor's file and option inputs; a valid one runs for a moment on loopback."""
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "c.json").write_bytes(config)
        run(
            [
                "monitor",
                "--loci",
                loci_file,
                "--alarm-config",
                f"{d}/c.json",
                "--duration",
                "0.05",
                "--listen",
                f"tcp/127.0.0.1:{_free_port()}",
            ]
            + (["--band", band] if band is not None else []),
            capsys,
        )


def test_fuzz_inputs_exist():
    assert MODEL.is_file() and (ROOT / "docker" / "schedule.json").is_file()


numbers = st.sampled_from(["0", "-1", "nan", "inf", "1e308", "1e-300", "3", "100", "x", ""])


def test_identify_arguments(tmp_path, capsys):
    import numpy as np

    csv = tmp_path / "rec.csv"
    rng = np.random.default_rng(1)
    np.savetxt(csv, rng.standard_normal((3000, 3)), delimiter=",", header="a,b,c", comments="")

    @FUZZ
    @given(
        rate=numbers,
        band=st.one_of(
            st.none(),
            st.text(max_size=8),
            st.sampled_from(["1:20", "20:1", "0:0", "nan:1", "1:1e9"]),
        ),
        order=st.one_of(st.none(), st.integers(-2, 200)),
        rows=st.one_of(st.none(), st.integers(-2, 5000)),
        channels=st.one_of(
            st.none(), st.lists(st.sampled_from(["a", "b", "c", "z"]), min_size=1, max_size=4)
        ),
    )
    def check(rate, band, order, rows, channels) -> None:
        out = tmp_path / "m.json"
        out.unlink(missing_ok=True)
        argv = ["identify", csv, "--rate", rate, "--out", out]
        argv += ["--band", band] if band is not None else []
        argv += ["--max-order", str(order)] if order is not None else []
        argv += ["--block-rows", str(rows)] if rows is not None else []
        argv += ["--channels", *channels] if channels else []
        run(argv, capsys)

    check()


def test_replay_arguments(session_bytes, tmp_path, capsys):
    p = tmp_path / "s.mcap"
    p.write_bytes(session_bytes)

    @FUZZ
    @given(
        start=st.one_of(st.none(), numbers),
        end=st.one_of(st.none(), numbers),
        tp=st.one_of(st.none(), st.sampled_from(["TP1", "", "nope"])),
        band=st.one_of(st.none(), st.sampled_from(["1:20", "20:1", "a", "nan:2"])),
    )
    def check(start, end, tp, band) -> None:
        argv = ["replay", p, "--quiet"]
        argv += ["--from", start] if start is not None else []
        argv += ["--to", end] if end is not None else []
        argv += ["--test-point", tp] if tp is not None else []
        argv += ["--band", band] if band is not None else []
        run(argv, capsys)

    check()


@FUZZ
@given(
    density=st.one_of(st.none(), numbers),
    modes=st.one_of(st.none(), st.integers(-2, 30)),
    method=st.sampled_from(["transient", "pk"]),
    eigen=st.sampled_from(["auto", "dense", "shift-invert"]),
    speeds=st.sampled_from(["100:1400:100", "0:1400:200", "1399:1400:0.5", "0:10:1"]),
)
def test_predict_arguments_on_the_valid_model(density, modes, method, eigen, speeds, capsys):
    with tempfile.TemporaryDirectory() as d:
        argv = [
            "predict",
            MODEL,
            "--speeds",
            speeds,
            "--out",
            f"{d}/l.json",
            "--method",
            method,
            "--eigen",
            eigen,
        ]
        argv += ["--density", density] if density is not None else []
        argv += ["--modes", str(modes)] if modes is not None else []
        run(argv, capsys)
