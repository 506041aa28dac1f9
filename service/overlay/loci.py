"""Predicted loci into rerun: one line per mode for frequency and damping against airspeed.

Used by :class:`flutterwatch.service.overlay.writer.RerunWriter` (the monitor's overlay) and by
``flutterwatch predict --rrd`` (:func:`save_loci_rrd`). Entity paths::

    predicted/frequency_hz/mode{k}   damped frequency [Hz]   (SeriesLines, one per mode)
    predicted/damping_pct/mode{k}    damping ratio [%]       (SeriesLines, one per mode)

on the ``airspeed`` timeline, a sequence timeline in whole speed units (m/s when
``speed_scale = loci.speed_m_s``; a duration timeline would be printed as minutes and seconds).
A lost mode (NaN) leaves a gap in its line.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile

# one colour per mode, shared by predicted lines, measured points and alarm lanes (Tableau 10)
MODE_COLORS: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


def mode_color(mode: int) -> tuple[int, int, int]:
    """Colour of predicted mode ``mode`` (1-based), cycling through :data:`MODE_COLORS`."""
    return MODE_COLORS[(int(mode) - 1) % len(MODE_COLORS)]


def airspeed_index(speed: float | np.ndarray) -> Any:
    """Speed(s) as ``airspeed`` sequence values: rounded to whole units, int64."""
    if np.ndim(speed) == 0:
        return int(np.rint(float(speed)))
    return np.rint(np.asarray(speed, float)).astype(np.int64)


def log_loci(
    rec: Any, loci: LociFile, speed_scale: float = 1.0, timeline: str = "airspeed"
) -> None:
    """Log predicted frequency [Hz] and damping ratio [%] of every mode on an ``airspeed`` timeline.

    Parameters
    ----------
    rec : rerun.RecordingStream
        The (explicit) recording to log to.
    loci : flutterwatch.predictor.locifile.LociFile
        Speeds shape (n_speeds,) in model units; per mode frequency [rad/s] and damping ratio [-].
    speed_scale : float
        Converts the loci speeds to the timeline's unit (``loci.speed_m_s`` for m/s).
    timeline : str
        Name of the (duration) timeline carrying the speed.

    Uses ``send_columns``: two calls per mode, plus the static series styles. Speeds that round to
    the same whole unit keep only the first.
    """
    import rerun as rr

    seq = airspeed_index(np.asarray(loci.speeds, float) * speed_scale)
    keep = np.concatenate([[True], np.diff(seq) > 0])  # one row per whole speed unit
    idx = [rr.TimeColumn(timeline, sequence=seq[keep])]
    for m in loci.modes:
        # one legend entry per mode: the overlay names every series of mode k "mode k" (rerun
        # merges equal names), so the legend ties each colour to its mode number
        style = rr.SeriesLines(names=f"mode {m.mode}", colors=[mode_color(m.mode)], widths=2.0)
        for quantity, values in (
            ("frequency_hz", np.asarray(m.frequency_rad_s, float)[keep] / (2 * np.pi)),
            ("damping_pct", 100.0 * np.asarray(m.damping_ratio, float)[keep]),
        ):
            path = f"predicted/{quantity}/mode{m.mode}"
            rr.send_columns(
                path, indexes=idx, columns=rr.Scalars.columns(scalars=values), recording=rec
            )
            rr.log(path, style, static=True, recording=rec)


def save_loci_rrd(path: str, loci: LociFile) -> None:
    """Write the predicted loci of ``loci`` (speeds in model units) to a ``.rrd`` file with its blueprint."""
    import rerun as rr
    import rerun.blueprint as rrb

    rec = rr.RecordingStream("flutterwatch_loci")
    bp = rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/predicted/frequency_hz", name="frequency [Hz] vs airspeed"),
            rrb.TimeSeriesView(
                origin="/predicted/damping_pct", name="damping ratio [%] vs airspeed"
            ),
        ),
        rrb.TimePanel(timeline="airspeed"),
        collapse_panels=False,
    )
    rec.save(path, default_blueprint=bp)
    log_loci(rec, loci)
    rec.flush()
    rec.disconnect()
