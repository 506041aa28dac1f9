"""``flutterwatch predict MODEL --monte-carlo N --vary PARAM:DIST ...``: the samples as Dask
tasks, their distribution as a report.

:func:`main` draws every sample's factors here (:func:`flutterwatch.campaign.montecarlo.sample_factors`),
splits the sample indices into chunks, submits one task per chunk
(:func:`flutterwatch.campaign.montecarlo.predict_chunk`, retried if it fails, re-run by the scheduler if its
worker dies), gathers the results in sample order and writes the report (docs/campaign.md,
"Monte-Carlo report"). The chunking does not change any number: a sample's prediction depends on
its index and factors only.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from flutterwatch.campaign.cluster import (
    ClusterConfig,
    dashboard_of,
    describe_local,
    n_workers,
    open_client,
)
from flutterwatch.campaign.montecarlo import (
    SampleResult,
    Vary,
    check_varies,
    predict_chunk,
    sample_factors,
    summarize,
)
from flutterwatch.service.errors import ConfigError, RecordingError

FORMAT = "flutterwatch-montecarlo"
VERSION = 1


@dataclass(frozen=True, slots=True)
class MonteCarloConfig:
    """A Monte-Carlo prediction (validated).

    Attributes
    ----------
    model : the loaded nominal model; model_path : its file
    speeds : the speed grid [model speed unit]
    n_samples, varies, seed : the samples
    density : nominal density (model units), None: the model's reference density
    n_modes : modes tracked (None: all)
    envelope : the speed the flutter probability is counted up to (None: the top of ``speeds``)
    cluster : where the tasks run; chunk : samples per task (None: ~4 tasks per worker)
    retries : re-runs of a task that raised
    """

    model: Any
    model_path: str
    speeds: np.ndarray
    n_samples: int
    varies: tuple[Vary, ...]
    seed: int = 0
    density: float | None = None
    n_modes: int | None = None
    method: str = "auto"
    envelope: float | None = None
    cluster: ClusterConfig = ClusterConfig()
    chunk: int | None = None
    retries: int = 2

    def __post_init__(self) -> None:
        if not self.varies:
            raise ConfigError("--monte-carlo needs at least one --vary PARAM:DIST")
        check_varies(self.model, self.varies)
        if self.envelope is not None and not (math.isfinite(self.envelope) and self.envelope > 0):
            raise ConfigError(f"--envelope must be a speed > 0, got {self.envelope!r}")
        if self.chunk is not None and not (isinstance(self.chunk, int) and self.chunk >= 1):
            raise ConfigError(f"chunk must be an integer >= 1, got {self.chunk!r}")


@dataclass(frozen=True, slots=True)
class MonteCarloResult:
    report: dict[str, Any]
    samples: tuple[SampleResult, ...]


def chunks(n: int, size: int) -> list[range]:
    return [range(i, min(n, i + size)) for i in range(0, n, size)]


def run_samples(
    client: Any,
    config: MonteCarloConfig,
    factors: np.ndarray,
    n_modes: int,
    density: float,
    on_done: Any | None = None,
) -> list[SampleResult]:
    """Submit the chunks and gather every sample's result in index order."""
    from distributed import as_completed

    workers = max(1, n_workers(client))
    size = config.chunk or max(1, math.ceil(config.n_samples / (4 * workers)))
    model = client.scatter(config.model, broadcast=True)
    futures = [
        client.submit(
            predict_chunk,
            model,
            config.speeds,
            config.varies,
            list(r),
            factors[r.start : r.stop],
            density=density,
            n_modes=n_modes,
            method=config.method,
            retries=config.retries,
            pure=False,
            key=f"montecarlo-{r.start}-{r.stop}",
        )
        for r in chunks(config.n_samples, size)
    ]
    out: list[SampleResult] = []
    for fut in as_completed(futures):
        out += fut.result()
        if on_done is not None:
            on_done(len(out), config.n_samples)
    return sorted(out, key=lambda r: r.index)


def _progress(err: TextIO, done: int, total: int) -> None:
    if not err.isatty():
        return
    n = 30 * done // total
    err.write(f"\r  samples [{'#' * n}{'.' * (30 - n)}] {done}/{total}")
    if done == total:
        err.write("\n")
    err.flush()


def main(
    config: MonteCarloConfig,
    nominal: Any,
    out: TextIO | None = None,
    err: TextIO | None = None,
    quiet: bool = False,
) -> MonteCarloResult:
    """Run the samples (see the module docstring); ``nominal`` is the nominal loci (for the
    mode count and the report)."""
    out = out if out is not None else sys.stdout
    err = err if err is not None else sys.stderr
    t0 = time.monotonic()
    n_modes = nominal.poles.shape[0]
    density = nominal.density
    envelope = float(config.envelope if config.envelope is not None else config.speeds[-1])
    factors = sample_factors(config.varies, config.n_samples, config.seed)
    with open_client(config.cluster) as client:
        workers = n_workers(client)
        if not quiet:
            where = config.cluster.scheduler or describe_local(workers)
            dash = dashboard_of(client, local=config.cluster.scheduler is None)
            dash = dash or "none (the Dask dashboard needs bokeh: the [dashboard] extra)"
            print(
                f"  monte-carlo: {config.n_samples} samples on {where}; dashboard: {dash}",
                file=out,
                flush=True,
            )
        samples = run_samples(
            client,
            config,
            factors,
            n_modes,
            density,
            None if quiet else (lambda d, t: _progress(err, d, t)),
        )
    stats = summarize(samples, envelope)
    nominal_flutter = {c.mode: c.speed for c in sorted(nominal.flutter, key=lambda c: -c.speed)}
    for m in stats["modes"]:
        m["nominal"] = nominal_flutter.get(m["mode"])
    stats["divergence"]["nominal"] = min((d.speed for d in nominal.divergence), default=None)
    report = {
        "format": FORMAT,
        "version": VERSION,
        "model": nominal.model_name,
        "model_file": config.model_path,
        "units": {"speed": "the model's speed unit (see speed_m_s)", "frequency": "rad/s"},
        "speed_m_s": float(config.model.units.speed_m_s),
        "speeds": [float(config.speeds[0]), float(config.speeds[-1]), int(config.speeds.size)],
        "density": density,
        "method": "transient",
        "seed": config.seed,
        "vary": [str(v) for v in config.varies],
        **stats,
        "samples_table": [
            {
                "index": r.index,
                "factors": list(r.factors),
                "flutter": [_num(x) for x in r.flutter],
                "divergence": _num(r.divergence),
                "error": r.error,
            }
            for r in samples
        ],
        "cluster": {"scheduler": config.cluster.scheduler or "LocalCluster", "workers": workers},
        "wall_s": time.monotonic() - t0,
    }
    return MonteCarloResult(report, tuple(samples))


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summary_lines(report: dict[str, Any], unit: str) -> list[str]:
    """The terminal table of the distribution."""

    def f(x: float | None) -> str:
        return "   beyond" if x is None else f"{x:9.1f}"

    lines = [
        f"  monte-carlo: {report['samples']} samples ({report['failed']} failed), seed "
        f"{report['seed']}, vary {' '.join(report['vary'])}",
        f"  {'event':<12}{'mode':>5}{'nominal':>10}{'mean':>10}{'σ':>9}{'1 %':>10}"
        f"{'5 %':>10}  P(<= {report['envelope']:g} {unit})",
    ]
    rows = [("flutter", str(m["mode"]), m) for m in report["modes"] if m["samples_in_range"]]
    if report["divergence"]["samples_in_range"]:
        rows.append(("divergence", "-", report["divergence"]))
    for name, mode, s in rows:
        std = "        -" if s["std"] is None else f"{s['std']:9.1f}"
        lines.append(
            f"  {name:<12}{mode:>5}{f(s.get('nominal')):>10}{f(s['mean']):>10}"
            f"{std}{f(s['p1']):>10}{f(s['p5']):>10}  {s['probability_in_envelope']:.3f}"
        )
    if not rows:
        lines.append("  no flutter or divergence in the speed range in any sample")
    lines.append(
        f"  probability of flutter inside the envelope: "
        f"{report['probability_flutter_in_envelope']:.3f} ± "
        f"{report['probability_flutter_in_envelope_std']:.3f}; of any instability "
        f"(flutter or divergence): {report['probability_instability_in_envelope']:.3f}"
    )
    return lines


def write_json(path: str | Path, doc: dict[str, Any]) -> None:
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(doc, indent=1, allow_nan=False))
        tmp.replace(p)
    except OSError as exc:
        raise RecordingError(f"cannot write {p}: {exc.strerror}") from None
