"""The campaign's per-session task: one session file through ``replay.run.main``.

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

from service import wire
from service.errors import FlutterWatchError
from service.pipeline import PipelineConfig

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
    """

    index: int
    path: str
    flight: str
    loci_path: str | None = None
    pipeline: PipelineConfig | None = None
    band: tuple[float, float] | None = None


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
    from campaign.blas import single_threaded_blas
    from replay.run import ReplayConfig, main

    t0 = time.monotonic()
    worker = _worker_name()
    sink = io.StringIO()
    try:
        with single_threaded_blas():
            res = main(ReplayConfig(job.path, loci_path=job.loci_path, pipeline=job.pipeline,
                                    band=job.band, quiet=True), out=sink, err=sink)
    except FlutterWatchError as exc:
        return SessionOutcome(job, error=str(exc), worker=worker,
                              wall_s=time.monotonic() - t0)
    except OSError as exc:
        return SessionOutcome(job, error=f"{job.path}: {exc.strerror or exc}", worker=worker,
                              wall_s=time.monotonic() - t0)
    origin = res.report.get("replay", {}).get("origin_ns")
    date = None
    if isinstance(origin, int):
        date = dt.datetime.fromtimestamp(origin / NS, dt.UTC).date().isoformat()
    tps = tuple(e for e in res.estimates if e.window == "test_point")
    return SessionOutcome(job, report=res.report, estimates=tps, alarms=res.alarms,
                          warnings=res.warnings, date=date, worker=worker,
                          wall_s=time.monotonic() - t0)
