"""Decision aids on the rerun overlay: damping trend with its band, planned points, notes, compaction.

Used by :class:`flutterwatch.service.overlay.writer.RerunWriter`. Entity paths (``airspeed`` timeline)::

    trend/damping_pct/mode{k}/{tp}          the fit after test point ``tp`` [%]   (SeriesLines)
    trend/damping_pct/mode{k}/{tp}/band     its lower and upper 2-sigma bounds  (2 SeriesLines)
    plan/damping_pct/points                 every planned test point, at 0 %    (SeriesPoints)
    trend/damping_pct/mode{k}/{tp}/check    the next point and the check speed (next + 15 %),
                                            at the trend's value there          (SeriesPoints)
    notes/out_of_band                       predicted modes the identification band leaves out

Each decision logs a new trend entity and hides the previous one of the mode (its static
``SeriesLines`` re-logged as ``mode k earlier trends`` with ``visible_series=False``: one shown
fit per mode, the history one click away in the viewer's legend).

:func:`compact_rrd` rewrites a closed ``.rrd`` with ``rerun rrd optimize`` (the wheel's binary):
the demo session goes from ~15 000 chunks to ~220 and from 46 to 29 MB.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from flutterwatch.service.overlay.loci import airspeed_index, mode_color
from flutterwatch.service.sinks.decision_aids import TrendCurve

PLAN_COLOR = (200, 200, 200)
CHECK_COLOR = (255, 255, 255)
COMPACT_TIMEOUT_S = 120.0


def _index(v: np.ndarray) -> list[Any]:
    return [rr.TimeColumn("airspeed", sequence=airspeed_index(np.asarray(v, float)))]


def _faded(c: tuple[int, int, int]) -> tuple[int, int, int]:
    return tuple(int(0.55 * x + 0.45 * 128) for x in c)  # type: ignore[return-value]


def log_trend(
    rec: Any,
    curve: TrendCurve,
    label: str,
    previous: str | None,
    next_eas_m_s: float | None = None,
    check_eas_m_s: float | None = None,
) -> str:
    """Log ``curve`` (damping as fraction) in % under a new entity; hide ``previous``. Returns the path.

    All of it is named ``mode k`` (one legend entry per mode); the next planned point and the
    check speed are marked on the trend (``{path}/check``).
    """
    safe = rr.escape_entity_path_part(label or "tp")
    path = f"trend/damping_pct/mode{curve.mode}/{safe}"
    seq = airspeed_index(curve.airspeed_eas_m_s)
    keep = np.concatenate([[True], np.diff(seq) > 0])  # one row per whole m/s
    idx = [rr.TimeColumn("airspeed", sequence=seq[keep])]
    c = mode_color(curve.mode)
    rr.send_columns(
        path, indexes=idx, columns=rr.Scalars.columns(scalars=100 * curve.mean[keep]), recording=rec
    )
    band = np.column_stack([100 * curve.lower[keep], 100 * curve.upper[keep]])
    rr.send_columns(
        f"{path}/band", indexes=idx, columns=rr.Scalars.columns(scalars=band), recording=rec
    )
    name = f"mode {curve.mode}"
    rr.log(path, rr.SeriesLines(names=name, colors=[c], widths=2.5), static=True, recording=rec)
    rr.log(
        f"{path}/band",
        rr.SeriesLines(names=[name, name], colors=[_faded(c)] * 2, widths=1.0),
        static=True,
        recording=rec,
    )
    if check_eas_m_s is not None:
        v = np.array([x for x in (next_eas_m_s, check_eas_m_s) if x is not None], float)
        y = 100 * np.interp(v, curve.airspeed_eas_m_s, curve.mean)
        rr.send_columns(
            f"{path}/check", indexes=_index(v), columns=rr.Scalars.columns(scalars=y), recording=rec
        )
        margin = "" if not next_eas_m_s else f" (+{100 * (check_eas_m_s / next_eas_m_s - 1):.0f} %)"
        rr.log(
            f"{path}/check",
            rr.SeriesPoints(
                names=f"next point, check speed{margin}",
                colors=[CHECK_COLOR],
                markers="diamond",
                marker_sizes=6.0,
            ),
            static=True,
            recording=rec,
        )
    if previous is not None and previous != path:
        hide_trend(rec, previous, curve.mode)
    return path


def hide_trend(rec: Any, path: str, mode: int) -> None:
    """Hide an older trend and its band: renamed ``mode k earlier trends`` (the legend merges
    equal names and shows a name's series together, so the old ones need their own name), one
    click in the legend shows them again."""
    old = f"mode {mode} earlier trends"
    rr.log(path, rr.SeriesLines(names=[old], visible_series=[False]), static=True, recording=rec)
    rr.log(
        f"{path}/band",
        rr.SeriesLines(names=[old, old], visible_series=[False, False]),
        static=True,
        recording=rec,
    )
    rr.log(
        f"{path}/check",
        rr.SeriesPoints(names=[old], visible_series=[False]),
        static=True,
        recording=rec,
    )


def log_plan(rec: Any, planned_eas_m_s: Sequence[float]) -> None:
    """Every planned test point as a marker on the 0 % line of the damping plot."""
    v = np.asarray(sorted(planned_eas_m_s), float)
    if v.size == 0:
        return
    rr.send_columns(
        "plan/damping_pct/points",
        indexes=_index(v),
        columns=rr.Scalars.columns(scalars=np.zeros(v.size)),
        recording=rec,
    )
    rr.log(
        "plan/damping_pct/points",
        rr.SeriesPoints(
            names="planned test points", colors=[PLAN_COLOR], markers="up", marker_sizes=5.0
        ),
        static=True,
        recording=rec,
    )


def log_out_of_band(
    rec: Any, modes: Sequence[tuple[int, float, float]], band_hz: tuple[float, float]
) -> None:
    """A note naming the predicted modes left out: (mode, f_min, f_max [Hz]) outside ``band_hz``."""
    if not modes:
        return
    lo, hi = band_hz
    which = ", ".join(f"mode {m} ({a:.1f}-{b:.1f} Hz)" for m, a, b in modes)
    text = (
        f"not shown: {which} - predicted outside the identification band "
        f"{lo:g}-{hi:g} Hz, so not measured"
    )
    rr.log("notes/out_of_band", rr.TextDocument(text), static=True, recording=rec)
    rr.log("alarms/log", rr.TextLog(text, level="INFO"), static=True, recording=rec)


def compact_rrd(path: str | Path, binary: Path | None = None) -> tuple[int, int] | str:
    """Rewrite ``path`` in place with ``rerun rrd optimize``: (bytes before, after) or why not."""
    p = Path(path)
    if binary is None:
        try:
            import rerun_cli

            binary = Path(rerun_cli.__file__).parent / "rerun"
        except ImportError as exc:
            return f"rerun binary unavailable ({exc})"
    if not os.access(binary, os.X_OK):
        return f"rerun binary not executable at {binary}"
    tmp = p.with_name(p.name + ".optimizing.rrd")
    before = p.stat().st_size
    env = dict(os.environ, RERUN_ANALYTICS="0", RUST_LOG="error")
    try:
        r = subprocess.run(
            [str(binary), "rrd", "optimize", str(p), "-o", str(tmp)],
            capture_output=True,
            text=True,
            timeout=COMPACT_TIMEOUT_S,
            env=env,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        tmp.unlink(missing_ok=True)
        return f"rerun rrd optimize failed: {exc}"
    if r.returncode != 0 or not tmp.exists() or tmp.stat().st_size == 0:
        tmp.unlink(missing_ok=True)
        return f"rerun rrd optimize exited {r.returncode}: {' '.join(r.stderr.split())[:200]}"
    os.replace(tmp, p)  # atomic: the file is always a complete recording
    return before, p.stat().st_size
