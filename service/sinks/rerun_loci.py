"""Predicted loci into rerun: one line per mode for frequency and damping against airspeed."""

from __future__ import annotations

import numpy as np


def log_loci(rec, loci, speed_scale: float = 1.0, timeline: str = "airspeed") -> None:
    """Log predicted frequency [Hz] and damping ratio [%] of every mode on an ``airspeed`` timeline.

    ``loci`` is a :class:`predictor.locifile.LociFile`; ``speed_scale`` converts its speeds
    (e.g. ``loci.speed_m_s`` for m/s). Uses ``send_columns`` (one call per series).
    """
    import rerun as rr

    v = np.asarray(loci.speeds, float) * speed_scale
    for m in loci.modes:
        idx = [rr.TimeColumn(timeline, duration=v)]
        rr.send_columns(f"predicted/frequency_hz/mode{m.mode}", indexes=idx,
                        columns=rr.Scalars.columns(scalars=m.frequency_rad_s / (2 * np.pi)), recording=rec)
        rr.send_columns(f"predicted/damping_pct/mode{m.mode}", indexes=idx,
                        columns=rr.Scalars.columns(scalars=100 * m.damping_ratio), recording=rec)
        rr.log(f"predicted/frequency_hz/mode{m.mode}", rr.SeriesLines(names=f"mode {m.mode} predicted"),
               static=True, recording=rec)
        rr.log(f"predicted/damping_pct/mode{m.mode}", rr.SeriesLines(names=f"mode {m.mode} predicted"),
               static=True, recording=rec)


def save_loci_rrd(path: str, loci) -> None:
    import rerun as rr
    import rerun.blueprint as rrb

    rec = rr.RecordingStream("flutterwatch_loci")
    bp = rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/predicted/frequency_hz", name="frequency [Hz] vs airspeed"),
            rrb.TimeSeriesView(origin="/predicted/damping_pct", name="damping ratio [%] vs airspeed"),
        ),
        rrb.TimePanel(timeline="airspeed"),
    )
    rec.save(path, default_blueprint=bp)
    log_loci(rec, loci)
    rec.flush()
