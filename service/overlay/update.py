"""The updated model on the rerun overlay (issue 17): its loci beside the pre-test ones, and its
flutter speed as a marker with its +-2 sigma band on the damping and frequency plots.

Called by :meth:`flutterwatch.service.overlay.writer.RerunWriter.log_model_update` with the sink's recording.
Entity paths (under the overlay views' ``/predicted/...`` contents), on the ``airspeed``
timeline [m/s EAS]::

    predicted/frequency_hz/updated/<TP>/mode{k}      the loci of the model updated after <TP>
    predicted/damping_pct/updated/<TP>/mode{k}       (the latest drawn dashed-thick, earlier
                                                      ones restyled thin: the fan converges)
    predicted/damping_pct/updated/flutter            every update's flutter speed, at zeta = 0
    predicted/damping_pct/updated/<TP>/band{k}       its +-2 sigma band (a segment at zeta = 0)
    predicted/frequency_hz/updated/flutter           the same marker at the flutter frequency
    predicted/frequency_hz/updated/<TP>/band{k}      and its band

and one line per update in ``alarms/log``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from flutterwatch.service.overlay.loci import airspeed_index, mode_color

SIGMA_BAND = 2.0
UPDATED_COLOR = (255, 255, 255)


def _path_part(text: str) -> str:
    return rr.escape_entity_path_part(text or "tp")


def _series(rec: Any, path: str, v: np.ndarray, y: np.ndarray, timeline: str) -> None:
    seq = airspeed_index(v)
    keep = np.concatenate([[True], np.diff(seq) > 0]) if seq.size > 1 else np.ones(1, bool)
    rr.send_columns(
        path,
        indexes=[rr.TimeColumn(timeline, sequence=seq[keep])],
        columns=rr.Scalars.columns(scalars=np.asarray(y, float)[keep]),
        recording=rec,
    )


def log_model_update(
    rec: Any, up: Any, previous: list[str], timeline: str = "airspeed"
) -> list[str]:
    """Draw a :class:`flutterwatch.service.steps.model_update.ModelUpdate`; ``previous`` are the line
    entities of the update before (restyled thin); returns this update's line entities."""
    for path in previous:  # the earlier update's loci: thin (a static style shadows the old)
        mode = int(path.rsplit("mode", 1)[1])
        rr.log(
            path,
            rr.SeriesLines(
                names=f"mode {mode} updated (earlier)",
                colors=[(*mode_color(mode), 90)],
                widths=0.75,
            ),
            static=True,
            recording=rec,
        )
    tp = _path_part(up.test_point_id)
    lines = []
    for m, lo in sorted(up.loci.items()):
        for quantity, values in (
            ("frequency_hz", lo.frequency_rad_s / (2 * np.pi)),
            ("damping_pct", 100.0 * lo.damping_ratio),
        ):
            path = f"predicted/{quantity}/updated/{tp}/mode{m}"
            _series(rec, path, lo.airspeed_eas_m_s, values, timeline)
            rr.log(
                path,
                rr.SeriesLines(
                    names=f"mode {m} updated after {up.test_point_id}",
                    colors=[mode_color(m)],
                    widths=2.5,
                ),
                static=True,
                recording=rec,
            )
            lines.append(path)
    for f in up.flutter:
        v, s = f.flutter_speed_eas_m_s, SIGMA_BAND * f.flutter_speed_std_eas_m_s
        for quantity, y in (("damping_pct", 0.0), ("frequency_hz", f.frequency_hz)):
            marker = f"predicted/{quantity}/updated/flutter"
            _series(rec, marker, np.array([v]), np.array([y]), timeline)
            rr.log(
                marker,
                rr.SeriesPoints(
                    names="updated flutter speed",
                    colors=[UPDATED_COLOR],
                    markers="diamond",
                    marker_sizes=7.0,
                ),
                static=True,
                recording=rec,
            )
            band = f"predicted/{quantity}/updated/{tp}/band{f.mode}"
            _series(rec, band, np.array([v - s, v + s]), np.array([y, y]), timeline)
            rr.log(
                band,
                rr.SeriesLines(
                    names=f"mode {f.mode} updated flutter ±2σ", colors=[UPDATED_COLOR], widths=3.0
                ),
                static=True,
                recording=rec,
            )
    return lines
