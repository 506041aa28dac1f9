"""The campaign document (``campaign.json``): every session's test points merged per mode.

Pure data in, data out (no I/O): :func:`campaign_document` takes the sessions' outcomes in the
campaign's order (whatever order the tasks finished in) and returns the JSON-ready document
described in docs/campaign.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from flutterwatch.campaign.sessions import SessionOutcome

FORMAT = "flutterwatch-campaign"
VERSION = 1
UNITS = {
    "airspeed_eas_m_s": "m/s (equivalent airspeed)",
    "frequency_hz": "Hz",
    "frequency_hz_std": "Hz (1 sigma)",
    "damping_ratio": "1 (fraction of critical)",
    "damping_ratio_std": "1 (1 sigma)",
    "predicted_frequency_hz": "Hz",
    "predicted_damping_ratio": "1",
    "mac": "1",
    "start_ns": "ns (data time)",
    "end_ns": "ns (data time)",
    "time_ns": "ns (data time)",
    "wall_s": "s",
}

_POINT_KEYS = (
    "frequency_hz",
    "frequency_hz_std",
    "damping_ratio",
    "damping_ratio_std",
    "predicted_frequency_hz",
    "predicted_damping_ratio",
    "mac",
    "quality",
    "method",
)  # the estimator (issue 19): ssi-cov, io-lscf or era


def _session_entry(o: SessionOutcome) -> dict[str, Any]:
    rep = o.report or {}
    rp = rep.get("replay", {})
    return {
        "flight": o.job.flight,
        "date": o.date,
        "session": o.job.path,
        "status": "ok" if o.ok else "failed",
        "error": o.error,
        "recorded_run_id": rp.get("recorded_run_id"),
        "run_id": rep.get("run_id"),
        "loci": rep.get("loci"),
        "test_points": [tp["id"] for tp in rep.get("test_points", [])],
        "alarms": [{"flight": o.job.flight, **a} for a in rep.get("alarms", [])],
        "warnings": list(o.warnings),
        "file": rp.get("file"),
        "data_s": rp.get("data_s"),
        "worker": o.worker,
        "wall_s": o.wall_s,
    }


def _sort_key(p: dict[str, Any]) -> tuple[float, str, str]:
    return (float(p["airspeed_eas_m_s"]), str(p["flight"]), str(p["test_point"]))


def campaign_document(
    outcomes: Sequence[SessionOutcome],
    *,
    cluster: dict[str, Any] | None = None,
    wall_s: float | None = None,
) -> dict[str, Any]:
    """Merge ``outcomes`` (in the campaign's order) into the campaign document."""
    outcomes = sorted(outcomes, key=lambda o: o.job.index)
    by_mode: dict[int, list[dict[str, Any]]] = {}
    unmatched: list[dict[str, Any]] = []
    test_points: list[dict[str, Any]] = []
    alarms: list[dict[str, Any]] = []
    for o in outcomes:
        if not o.ok or o.report is None:
            continue
        for tp in o.report.get("test_points", []):
            where = {
                "flight": o.job.flight,
                "date": o.date,
                "session": o.job.path,
                "test_point": tp["id"],
                "airspeed_eas_m_s": tp["airspeed_eas_m_s"],
                "dynamic_pressure_pa": tp.get("dynamic_pressure_pa"),
                "start_ns": tp["start_ns"],
                "end_ns": tp["end_ns"],
            }
            test_points.append(
                {"flight": o.job.flight, "date": o.date, "session": o.job.path, **tp}
            )
            for m in tp["modes"]:
                point = {**where, **{k: m.get(k) for k in _POINT_KEYS}}
                if m.get("predicted_mode") is None:
                    unmatched.append(point)
                else:
                    by_mode.setdefault(int(m["predicted_mode"]), []).append(point)
        alarms += [
            {"flight": o.job.flight, "date": o.date, **a} for a in o.report.get("alarms", [])
        ]
    modes = []
    for mode in sorted(by_mode):
        pts = sorted(by_mode[mode], key=_sort_key)
        modes.append(
            {
                "mode": mode,
                "flights": sorted({p["flight"] for p in pts}),
                "airspeed_eas_m_s_range": [pts[0]["airspeed_eas_m_s"], pts[-1]["airspeed_eas_m_s"]],
                "min_damping_ratio": min(p["damping_ratio"] for p in pts),
                "points": pts,
            }
        )
    failed = [
        {"flight": o.job.flight, "session": o.job.path, "error": o.error}
        for o in outcomes
        if not o.ok
    ]
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "units": UNITS,
        "sessions": [_session_entry(o) for o in outcomes],
        "summary": {
            "sessions": len(outcomes),
            "ok": sum(o.ok for o in outcomes),
            "failed": len(failed),
            "test_points": len(test_points),
            "alarms": len(alarms),
            "modes": [m["mode"] for m in modes],
        },
        "modes": modes,
        "unmatched": sorted(unmatched, key=_sort_key),
        "test_points": test_points,
        "alarms": alarms,
        "failed": failed,
        # flutter speed from flight data (the model updated from every flight together) is not
        # in FlutterWatch yet: predictor/update does not exist; null until it does
        "model_update": None,
        "cluster": cluster,
        "wall_s": wall_s,
    }
    return _finite(doc)


def _finite(x: Any) -> Any:
    """NaN/inf -> None (JSON has no NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x
