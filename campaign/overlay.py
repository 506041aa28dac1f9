"""The campaign overlay as a rerun recording: the monitor's :class:`RerunWriter`, fed with every
flight's test-point estimates and alarms on the ``airspeed`` timeline (the *Overlay vs EAS* tab),
over the predicted loci when given."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from flutterwatch.campaign.sessions import SessionOutcome

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile


def write_overlay(
    path: str,
    outcomes: Sequence[SessionOutcome],
    *,
    loci: LociFile | None = None,
    damping_threshold: float | None = 0.015,
) -> None:
    from flutterwatch.service.overlay.writer import RerunWriter

    with RerunWriter(rrd_path=path, app_id="flutterwatch-campaign") as rr:
        if loci is not None:
            rr.log_predictions(loci)
            if damping_threshold is not None:
                rr.log_damping_threshold(damping_threshold)
        for o in sorted(outcomes, key=lambda o: o.job.index):
            for est in o.estimates:
                rr.log_estimate(est)
            for alarm in o.alarms:
                rr.log_alarm(alarm)
