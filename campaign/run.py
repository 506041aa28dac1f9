"""``flutterwatch campaign``: every session of a campaign through the replay's pipeline, as Dask
tasks, merged into one report.

:func:`main` is everything the command does after parsing its arguments::

    sessions ─► SessionJob per file ─► client.submit(replay_session, retries=R) ─► as_completed
                                          (flutterwatch.replay.run.main, one BLAS thread)        │ progress
    campaign.json ◄─ campaign_document ◄─ outcomes in the list's order ◄────────────┘
    campaign.png, campaign.rrd

A worker that dies mid-task loses nothing: the scheduler re-runs the task elsewhere (up to its
``allowed-failures``), and a task that raises is retried ``retries`` times. A session that
FlutterWatch refuses (corrupt, not a session) is reported and skipped; the others complete.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TextIO

from flutterwatch.campaign.cluster import (
    ClusterConfig,
    dashboard_of,
    describe_local,
    n_workers,
    open_client,
)
from flutterwatch.campaign.merge import campaign_document
from flutterwatch.campaign.sessions import (
    SessionJob,
    SessionOutcome,
    flight_ids,
    list_test_points,
    merge_test_points,
    replay_session,
)
from flutterwatch.service.config import PipelineConfig
from flutterwatch.service.errors import ConfigError, RecordingError
from flutterwatch.service.outputs import check_outputs

OUTPUTS = ("campaign.json", "campaign.png", "campaign.rrd")
Split = Literal["sessions", "test-points"]


@dataclass(frozen=True, slots=True)
class CampaignConfig:
    """What a campaign does (the command line, validated).

    Attributes
    ----------
    sessions : the session MCAP files, in the report's order
    out_dir : where campaign.json, campaign.png and campaign.rrd go (created if missing)
    cluster : where the tasks run
    loci_path : loci overriding every session's recorded loci
    pipeline : configuration overriding the recorded ones (``--alarm-config``)
    config_path : that configuration's file (for the report)
    band : identification band override [Hz]
    retries : re-runs of a task that raised (a killed worker is re-run by the scheduler anyway)
    split : one task per session, or per recorded test point (see :func:`run_sessions`)
    overwrite : replace existing outputs
    plot, rrd : write campaign.png / campaign.rrd
    quiet : no progress lines
    """

    sessions: tuple[str, ...]
    out_dir: str
    cluster: ClusterConfig = ClusterConfig()
    loci_path: str | None = None
    pipeline: PipelineConfig | None = None
    config_path: str | None = None
    band: tuple[float, float] | None = None
    retries: int = 2
    split: Split = "sessions"
    overwrite: bool = False
    plot: bool = True
    rrd: bool = True
    quiet: bool = False

    def __post_init__(self) -> None:
        if not self.sessions:
            raise ConfigError("give at least one session file")
        if self.split not in ("sessions", "test-points"):
            raise ConfigError(f"--split must be sessions or test-points, got {self.split!r}")
        if not (isinstance(self.retries, int) and 0 <= self.retries <= 10):
            raise ConfigError(f"--retries must be an integer 0..10, got {self.retries!r}")

    def outputs(self) -> list[Path]:
        keep = (True, self.plot, self.rrd)
        return [Path(self.out_dir) / n for n, k in zip(OUTPUTS, keep) if k]


@dataclass(frozen=True, slots=True)
class CampaignResult:
    """The document written to campaign.json, the outcomes in the list's order, the outputs."""

    document: dict[str, Any]
    outcomes: tuple[SessionOutcome, ...]
    outputs: tuple[str, ...]


def _progress(err: TextIO, done: int, total: int, o: SessionOutcome) -> None:
    what = "ok" if o.ok else f"skipped: {o.error}"
    if err.isatty():
        n = 30 * done // total
        err.write(
            f"\r  sessions [{'#' * n}{'.' * (30 - n)}] {done}/{total}  {o.job.flight}: "
            f"{what[:60]:<60}"
        )
        if done == total:
            err.write("\n")
    else:
        err.write(f"  [{done}/{total}] {o.job.flight}: {what} ({o.wall_s:.1f} s)\n")
    err.flush()


def run_sessions(
    client: Any,
    jobs: list[SessionJob],
    retries: int,
    on_done: Any | None = None,
    split: Split = "sessions",
) -> list[SessionOutcome]:
    """Submit the tasks and gather one outcome per job, in the jobs' order.

    ``split="sessions"``: one task per session. ``"test-points"``: a task lists each session's
    recorded test points, then one task per test point (``replay --test-point``), merged back
    per session (:func:`flutterwatch.campaign.sessions.merge_test_points`); a session without recorded test
    points is one task.
    """
    from distributed import as_completed

    def submit(job: SessionJob) -> Any:
        key = f"session-{job.index}-{job.flight}"
        if job.test_point is not None:
            key += f"-{job.test_point}"
        return client.submit(replay_session, job, retries=retries, pure=False, key=key)

    def failed(job: SessionJob, exc: Exception) -> SessionOutcome:
        return SessionOutcome(job, error=f"task failed: {type(exc).__name__}: {exc}")

    pending: dict[Any, tuple[str, SessionJob]] = {}
    if split == "sessions":
        pending = {submit(job): ("session", job) for job in jobs}
    else:
        pending = {
            client.submit(
                list_test_points,
                job,
                retries=retries,
                pure=False,
                key=f"test-points-{job.index}-{job.flight}",
            ): ("list", job)
            for job in jobs
        }
    parts: dict[int, dict[str, SessionOutcome]] = {}
    wanted: dict[int, tuple[str, ...]] = {}
    outcomes: dict[int, SessionOutcome] = {}

    def done(o: SessionOutcome) -> None:
        outcomes[o.job.index] = o
        if on_done is not None:
            on_done(len(outcomes), len(jobs), o)

    queue = as_completed(list(pending))
    for fut in queue:
        kind, job = pending.pop(fut)
        try:
            value = fut.result()
        except Exception as exc:  # noqa: BLE001 - a task that failed for good is reported
            done(failed(job, exc))
            continue
        if kind == "list":
            if value.error is not None:
                done(SessionOutcome(job, error=value.error))
            elif not value.ids:
                f = submit(job)
                pending[f] = ("session", job)
                queue.add(f)
            else:
                wanted[job.index] = value.ids
                for tp in value.ids:
                    f = submit(dataclasses.replace(job, test_point=tp))
                    pending[f] = ("part", job)
                    queue.add(f)
        elif kind == "part":
            got = parts.setdefault(job.index, {})
            got[value.job.test_point] = value
            if len(got) == len(wanted[job.index]):
                done(merge_test_points(job, [got[t] for t in wanted[job.index]]))
        else:
            done(value)
    return [outcomes[j.index] for j in jobs]


def _loci(config: CampaignConfig, outcomes: list[SessionOutcome]) -> Any | None:
    """The loci drawn under the measurements: --loci, else the first session's recorded ones."""
    from flutterwatch.predictor.locifile import read_loci

    if config.loci_path is not None:
        return read_loci(config.loci_path)
    from flutterwatch.replay.session import load_loci, open_recorded

    for o in outcomes:
        if o.ok:
            try:
                return load_loci(open_recorded(o.job.path), None)[0]
            except (RecordingError, ConfigError, OSError):
                return None
    return None


def main(
    config: CampaignConfig, out: TextIO | None = None, err: TextIO | None = None
) -> CampaignResult:
    """Run the campaign (see the module docstring)."""
    out = out if out is not None else sys.stdout
    err = err if err is not None else sys.stderr
    t0 = time.monotonic()
    out_dir = Path(config.out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir} is not a directory")
    if out_dir.is_dir():  # a new folder holds nothing to refuse; one that cannot be made is below
        check_outputs([("--out", p) for p in config.outputs()], config.overwrite)
    missing = [p for p in config.sessions if not Path(p).is_file()]
    if missing:
        raise ConfigError(f"session file {missing[0]} does not exist")
    if config.loci_path is not None:
        from flutterwatch.predictor.locifile import read_loci

        read_loci(config.loci_path)  # a bad --loci is one error, before any task
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create --out {out_dir}: {exc.strerror}") from None
    names = flight_ids(list(config.sessions))
    jobs = [
        SessionJob(i, p, f, config.loci_path, config.pipeline, config.band)
        for i, (p, f) in enumerate(zip(config.sessions, names))
    ]
    with open_client(config.cluster) as client:
        workers = n_workers(client)
        where = config.cluster.scheduler or describe_local(workers)
        if not config.quiet:
            dash = dashboard_of(client, local=config.cluster.scheduler is None)
            dash = dash or "none (the Dask dashboard needs bokeh: the [dashboard] extra)"
            print(
                f"flutterwatch campaign: {len(jobs)} session{'s' if len(jobs) != 1 else ''} "
                f"on {where}; dashboard: {dash}",
                file=out,
                flush=True,
            )
        progress = None if config.quiet else (lambda d, t, o: _progress(err, d, t, o))
        outcomes = run_sessions(client, jobs, config.retries, progress, config.split)
        cluster = {
            "scheduler": config.cluster.scheduler or "LocalCluster",
            "workers": workers,
            "retries": config.retries,
            "split": config.split,
        }
    for o in outcomes:
        if not o.ok:
            print(
                f"flutterwatch campaign: warning: skipped {o.job.path}: {o.error}",
                file=err,
                flush=True,
            )
    doc = campaign_document(outcomes, cluster=cluster, wall_s=time.monotonic() - t0)
    doc["configuration"] = {
        "loci": config.loci_path,
        "alarm_config": config.config_path,
        "band_hz": None if config.band is None else list(config.band),
    }
    written = [str(_write_json(out_dir / "campaign.json", doc))]
    loci = _loci(config, outcomes) if (config.plot or config.rrd) else None
    threshold = _threshold(config)
    if config.plot:
        from flutterwatch.campaign.plot import plot_campaign

        written.append(
            str(
                plot_campaign(doc, out_dir / "campaign.png", loci=loci, damping_threshold=threshold)
            )
        )
    if config.rrd:
        from flutterwatch.campaign.overlay import write_overlay

        write_overlay(
            str(out_dir / "campaign.rrd"), outcomes, loci=loci, damping_threshold=threshold
        )
        written.append(str(out_dir / "campaign.rrd"))
    if not config.quiet:
        s = doc["summary"]
        print(
            f"flutterwatch campaign: {s['ok']}/{s['sessions']} sessions, {s['test_points']} "
            f"test points, modes {s['modes']}, {s['alarms']} alarms, {s['failed']} skipped; "
            f"{doc['wall_s']:.1f} s; wrote {', '.join(written)}",
            file=out,
            flush=True,
        )
    return CampaignResult(doc, tuple(outcomes), tuple(written))


def _threshold(config: CampaignConfig) -> float:
    """The damping threshold drawn: --alarm-config's, else the default configuration's."""
    if config.pipeline is not None:
        return config.pipeline.steps.alarms.threshold.damping_ratio_min
    return PipelineConfig().steps.alarms.threshold.damping_ratio_min


def _write_json(path: Path, doc: dict[str, Any]) -> Path:
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(doc, indent=1, allow_nan=False))
        tmp.replace(path)
    except OSError as exc:
        raise RecordingError(f"cannot write {path}: {exc.strerror}") from None
    return path


__all__ = ["CampaignConfig", "CampaignResult", "ClusterConfig", "main"]
