"""Plain-data and wire forms of the pipeline's values (status, report, MCAP, zenoh share them)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from flutterwatch.service import wire
from flutterwatch.service.steps.match import MatchedMode
from flutterwatch.service.stream import SourceStats

MAX_QUALITY = 64  # wire limit on quality flags per message


def json_safe(value: Any) -> Any:
    """Plain JSON data: non-finite floats -> None, numpy scalars -> Python, tuples -> lists."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value)
    if hasattr(value, "dtype") and getattr(value.dtype, "kind", "") in "iu":
        return int(value)
    return x if math.isfinite(x) else None


def _finite_or(x: float, default: float) -> float:
    return float(x) if math.isfinite(x) else default


def mode_msg(m: MatchedMode) -> wire.ModeMsg:
    """The wire form of a matched mode; an unknown sigma goes out as 0 flagged "no_uncertainty"."""
    e = m.estimate
    q = tuple(e.quality)
    if (
        not (math.isfinite(e.frequency_hz_std) and math.isfinite(e.damping_ratio_std))
        and "no_uncertainty" not in q
    ):
        q = (*q, "no_uncertainty")
    return wire.ModeMsg(
        e.frequency_hz,
        _finite_or(e.frequency_hz_std, 0.0),
        min(max(e.damping_ratio, -1.0), 1.0),
        _finite_or(e.damping_ratio_std, 0.0),
        e.predicted_mode,
        e.mac,
        q[:MAX_QUALITY],
        e.method,
    )


def estimate_to_dict(e: wire.EstimateMsg) -> dict[str, Any]:
    return {
        "time_ns": e.time_ns,
        "test_point_id": e.test_point_id,
        "airspeed_eas_m_s": e.airspeed_eas_m_s,
        "window": e.window,
        "window_start_ns": e.window_start_ns,
        "window_end_ns": e.window_end_ns,
        "modes": [
            {
                "frequency_hz": m.frequency_hz,
                "frequency_hz_std": m.frequency_hz_std,
                "damping_ratio": m.damping_ratio,
                "damping_ratio_std": m.damping_ratio_std,
                "predicted_mode": m.predicted_mode,
                "mac": m.mac,
                "quality": list(m.quality),
                "method": m.method or "ssi-cov",
            }
            for m in e.modes
        ],
        "quality": list(e.quality),
    }


def alarm_to_dict(a: wire.AlarmMsg) -> dict[str, Any]:
    return {
        "level": a.level,
        "kind": a.kind,
        "mode": a.mode,
        "airspeed_eas_m_s": a.airspeed_eas_m_s,
        "time_ns": a.time_ns,
        "message": a.message,
        "quality": list(a.quality),
    }


def source_counters(stats: SourceStats) -> dict[str, Any]:
    """A source's counters as plain JSON data."""
    malformed: dict[str, dict[str, int]] = {}
    for (stream, kind), n in stats.decode_errors.items():
        malformed.setdefault(stream, {})[kind] = n
    return {
        "received": dict(stats.received),
        "queue_drops": dict(stats.queue_drops),
        "malformed": malformed,
        "malformed_total": stats.decode_error_total,
        "last_malformed": stats.last_decode_error,
        "sequence": {
            s: {
                k: getattr(q, k)
                for k in ("seen", "gaps", "missing", "duplicates", "late", "restarts", "stale")
            }
            for s, q in stats.sequence.items()
        },
        "zenoh_missed": stats.zenoh_missed,
        "queue_depth": stats.queue_depth,
        "queue_bytes": stats.queue_bytes,
        "guard": {
            s: {
                k: getattr(g, k)
                for k in ("held", "confirmed_restarts", "confirmed_jumps", "unconfirmed", "suspect")
            }
            for s, g in stats.guard.items()
        },
        "latest": {s: {"run_id": r, "seq": q} for s, (r, q) in stats.latest.items()},
    }
