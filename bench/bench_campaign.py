"""Campaign and Monte-Carlo throughput on 1 vs 2 Dask workers (LocalCluster, worker processes on
127.0.0.1, one thread each).

* ``campaign``: N simulated sessions of the BAH wing (``flutterwatch simulate --mcap``: two test
  points x 60 s, 10 accelerometers at 512 Hz, 145 s of flight each) re-identified through the
  replay's pipeline (test points and sliding windows), one Dask task per session;
* ``monte-carlo``: S samples (stiffness, density and the first Wagner lag varied) of the BAH
  wing's transient loci, 100-1500 ft/s in steps of 10 ft/s, 6 modes tracked.

Wall times are for the tasks only (cluster started and warmed up first: each worker has
imported the pipeline and the predictor); the speed-up is time(1 worker) / time(2 workers). The
machine has 2 cores and is shared, so figures are noisy: compare the ratio within one run.

usage: python bench/bench_campaign.py [--sessions 8] [--samples 200] [--keep DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flutterwatch import cli
from flutterwatch.campaign.cluster import ClusterConfig, open_client
from flutterwatch.campaign.mc_run import MonteCarloConfig, run_samples
from flutterwatch.campaign.montecarlo import parse_vary, sample_factors
from flutterwatch.campaign.run import run_sessions
from flutterwatch.campaign.sessions import SessionJob

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "bah_wing.json"
SENSORS = "s1_h1,s1_h3,s2_h1,s2_h3,s3_h1,s3_h3,s4_h1,s4_h3,s5_h1,s5_h3"
SCHEDULE = {
    "acceleration_s": 10.0,
    "transition_steps": 5,
    "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},
    "points": [
        {"airspeed": 700.0, "dwell_s": 60.0, "name": "TP1"},
        {"airspeed": 900.0, "dwell_s": 60.0, "name": "TP2"},
    ],
}


def make_sessions(d: Path, n: int) -> tuple[list[str], str]:
    sched = d / "schedule.json"
    sched.write_text(json.dumps(SCHEDULE))
    loci = d / "loci.json"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        cli.main(["predict", str(MODEL), "--speeds", "100:1400:10", "--out", str(loci)])
        paths = []
        for k in range(n):
            p = d / f"flight{k + 1}.mcap"
            if not p.exists():
                rc = cli.main(
                    [
                        "simulate",
                        str(MODEL),
                        "--schedule",
                        str(sched),
                        "--rate",
                        "512",
                        "--sensors",
                        SENSORS,
                        "--as-fast-as-possible",
                        "--seed",
                        str(k + 1),
                        "--mcap",
                        str(p),
                    ]
                )
                assert rc == 0
            paths.append(str(p))
    return paths, str(loci)


def time_campaign(workers: int, paths: list[str], loci: str) -> float:
    jobs = [SessionJob(i, p, Path(p).stem, loci) for i, p in enumerate(paths)]
    with open_client(ClusterConfig(workers=workers)) as client:
        run_sessions(client, jobs[:workers], retries=0)  # warm-up: imports on every worker
        t0 = time.perf_counter()
        outcomes = run_sessions(client, jobs, retries=0)
        wall = time.perf_counter() - t0
    assert all(o.ok for o in outcomes), [o.error for o in outcomes]
    return wall


def time_monte_carlo(workers: int, samples: int) -> float:
    from flutterwatch.predictor.loci import parse_speeds
    from flutterwatch.predictor.model import load_model

    model = load_model(MODEL)
    varies = (
        parse_vary("stiffness:lognormal(0,0.05)"),
        parse_vary("density:uniform(0.9,1.1)"),
        parse_vary("wagner_beta1:normal(1,0.1)"),
    )
    cfg = MonteCarloConfig(
        model=model,
        model_path=str(MODEL),
        speeds=parse_speeds("100:1500:10"),
        n_samples=samples,
        varies=varies,
        seed=1,
        n_modes=6,
        cluster=ClusterConfig(workers=workers),
    )
    factors = sample_factors(varies, samples, 1)
    with open_client(cfg.cluster) as client:
        warm = dataclasses.replace(cfg, n_samples=2 * workers)
        run_samples(client, warm, factors, 6, model.reference.density)
        t0 = time.perf_counter()
        res = run_samples(client, cfg, factors, 6, model.reference.density)
        wall = time.perf_counter() - t0
    assert len(res) == samples and all(r.error is None for r in res)
    return wall


def load() -> str:
    """The machine's load (other work shares the 2 cores: a speed-up needs a free core)."""
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} / {five:.1f} over 1 / 5 min"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sessions", type=int, default=8)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--keep", help="keep the generated sessions in this directory")
    a = ap.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or ''}"
        f" python {platform.python_version()}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(a.keep) if a.keep else Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        paths, loci = make_sessions(d, a.sessions)
        print(f"{a.sessions} sessions generated in {time.perf_counter() - t:.1f} s")
        c1 = time_campaign(1, paths, loci)
        c2 = time_campaign(2, paths, loci)
        print(
            f"campaign, {a.sessions} sessions: 1 worker {c1:.1f} s, 2 workers {c2:.1f} s, "
            f"speed-up {c1 / c2:.2f}x ({load()})"
        )
    m1 = time_monte_carlo(1, a.samples)
    m2 = time_monte_carlo(2, a.samples)
    print(
        f"monte-carlo, {a.samples} samples: 1 worker {m1:.1f} s, 2 workers {m2:.1f} s, "
        f"speed-up {m1 / m2:.2f}x ({load()})"
    )


if __name__ == "__main__":
    main()
