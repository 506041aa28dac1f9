"""The campaign's per-session task: one session file through ``flutterwatch.replay.run.main``.

The task is the replay itself (same source, same pipeline, same sinks for the report), run quiet
with one BLAS thread, so its estimates are the ones ``flutterwatch replay`` gives for that file,
bit for bit. It returns a small, picklable :class:`SessionOutcome`; a session FlutterWatch
refuses (not an MCAP file, nothing readable, not a session, a bad recorded configuration) is an
outcome with ``error`` set, not an exception, so the campaign reports it and goes on.
"""

from __future__ import annotations

import datetime as dt
import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flutterwatch.service import wire
from flutterwatch.service.config import PipelineConfig
from flutterwatch.service.errors import FlutterWatchError

NS = 1_000_000_000


@dataclass(frozen=True, slots=True)
class SessionJob:
    """One session to re-identify.

    Attributes
    ----------
    index : position in the campaign's list (the report keeps this order)
    path : the session MCAP
    flight : the flight id shown in the report (default: the file name without .mcap)
    loci_path : loci overriding the recorded ones (``--loci``)
    pipeline : configuration overriding the recorded one (``--alarm-config``)
    band : identification band override [Hz]
    test_point : replay only this recorded test point (``--split test-points``), None: all
    """

    index: int
    path: str
    flight: str
    loci_path: str | None = None
    pipeline: PipelineConfig | None = None
    band: tuple[float, float] | None = None
    test_point: str | None = None


@dataclass(frozen=True, slots=True)
class SessionOutcome:
    """What one session gave.

    Attributes
    ----------
    job : the job
    error : why the session was skipped (one line), or None
    report : the replay's report (``flutterwatch replay --report`` format), or None
    estimates : the test-point estimates, in emission order
    alarms : every alarm raised (test points and sliding windows)
    warnings : the replay's warning lines (damage, gaps)
    date : UTC date of the first recorded data (ISO), or None
    worker : the worker that ran the task; wall_s : its duration [s]
    """

    job: SessionJob
    error: str | None = None
    report: dict[str, Any] | None = None
    estimates: tuple[wire.EstimateMsg, ...] = ()
    alarms: tuple[wire.AlarmMsg, ...] = ()
    warnings: tuple[str, ...] = ()
    date: str | None = None
    worker: str = ""
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


def flight_ids(paths: list[str]) -> list[str]:
    """A flight id per session: the file name without ``.mcap``, made unique with the parent
    folder (then an index) when two files share a name."""
    stems = [Path(p).stem for p in paths]
    out = []
    for p, s in zip(paths, stems):
        out.append(s if stems.count(s) == 1 else f"{Path(p).parent.name}/{s}")
    seen: dict[str, int] = {}
    for i, f in enumerate(out):
        seen[f] = seen.get(f, 0) + 1
        if out.count(f) > 1:
            out[i] = f"{f}#{seen[f]}"
    return out


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except ValueError:  # not in a worker (a direct call)
        return "local"


def replay_session(job: SessionJob) -> SessionOutcome:
    """Replay ``job.path`` (see the module docstring); never raises a FlutterWatchError."""
    from flutterwatch.campaign.blas import single_threaded_blas
    from flutterwatch.replay.run import ReplayConfig, main

    t0 = time.monotonic()
    worker = _worker_name()
    sink = io.StringIO()
    try:
        with single_threaded_blas():
            res = main(
                ReplayConfig(
                    job.path,
                    loci_path=job.loci_path,
                    pipeline=job.pipeline,
                    band=job.band,
                    test_point=job.test_point,
                    quiet=True,
                    window_workers=0,  # the cluster's workers are the parallelism
                ),
                out=sink,
                err=sink,
            )
    except FlutterWatchError as exc:
        return SessionOutcome(job, error=str(exc), worker=worker, wall_s=time.monotonic() - t0)
    except OSError as exc:
        return SessionOutcome(
            job,
            error=f"{job.path}: {exc.strerror or exc}",
            worker=worker,
            wall_s=time.monotonic() - t0,
        )
    origin = res.report.get("replay", {}).get("origin_ns")
    date = None
    if isinstance(origin, int):
        date = dt.datetime.fromtimestamp(origin / NS, dt.UTC).date().isoformat()
    tps = tuple(e for e in res.estimates if e.window == "test_point")
    return SessionOutcome(
        job,
        report=res.report,
        estimates=tps,
        alarms=res.alarms,
        warnings=res.warnings,
        date=date,
        worker=worker,
        wall_s=time.monotonic() - t0,
    )


@dataclass(frozen=True, slots=True)
class TestPoints:
    """The recorded test points of a session (``--split test-points``), in time order."""

    __test__ = False
    job: SessionJob
    ids: tuple[str, ...] = ()
    error: str | None = None


def list_test_points(job: SessionJob) -> TestPoints:
    """The test points ``replay --test-point`` can replay in ``job.path``: those of the recording
    monitor's test-point estimates, else the labels of the flight states (the rule of
    :func:`flutterwatch.replay.session.test_point_range`), ordered by their start."""
    from flutterwatch.replay.session import open_recorded
    from flutterwatch.service.errors import WireError

    try:
        session = open_recorded(job.path)
    except FlutterWatchError as exc:
        return TestPoints(job, error=str(exc))
    except OSError as exc:
        return TestPoints(job, error=f"{job.path}: {exc.strerror or exc}")
    start: dict[str, int] = {}
    labels: dict[str, int] = {}
    wanted = [t for s, t in session.topics.items() if s in ("estimate", "flight")]
    for m in session.reader.messages(wanted):
        try:
            v = m.decode()
        except WireError:
            continue
        if isinstance(v, wire.EstimateMsg) and v.window == "test_point":
            start.setdefault(v.test_point_id, v.window_start_ns)
        elif isinstance(v, wire.FlightState) and v.test_point_id:
            labels[v.test_point_id] = min(labels.get(v.test_point_id, v.time_ns), v.time_ns)
    found = {**labels, **start}
    return TestPoints(job, tuple(sorted(found, key=lambda k: (found[k], k))))


def merge_test_points(job: SessionJob, parts: list[SessionOutcome]) -> SessionOutcome:
    """One session's outcome from its test points' (``--split test-points``): the test points
    and their estimates in time order, the alarms each test point's replay raised."""
    bad = [p for p in parts if not p.ok]
    wall = sum(p.wall_s for p in parts)
    workers = ",".join(dict.fromkeys(p.worker for p in parts))
    if bad:
        return SessionOutcome(
            job,
            error=f"test point {bad[0].job.test_point}: {bad[0].error}",
            worker=workers,
            wall_s=wall,
        )
    reports = [p.report or {} for p in parts]
    report = dict(reports[0])
    report["test_points"] = sorted(
        (t for r in reports for t in r.get("test_points", [])), key=lambda t: t["end_ns"]
    )
    report["alarms"] = [a for r in reports for a in r.get("alarms", [])]
    report["replay"] = {
        **report.get("replay", {}),
        "test_point": None,
        "split": [p.job.test_point for p in parts],
        "range_ns": [r.get("replay", {}).get("range_ns") for r in reports],
    }
    estimates = tuple(
        sorted((e for p in parts for e in p.estimates), key=lambda e: e.window_end_ns)
    )
    warnings = tuple(dict.fromkeys(w for p in parts for w in p.warnings))
    return SessionOutcome(
        job,
        report=report,
        estimates=estimates,
        alarms=tuple(a for p in parts for a in p.alarms),
        warnings=warnings,
        date=parts[0].date,
        worker=workers,
        wall_s=wall,
    )
