"""The session report (JSON), shared by the live monitor, the replay and the demo.

Format (units stated in the file; times in ns, speeds EAS in m/s)::

    {"format": "flutterwatch-report", "version": 1,
     "units": {"airspeed_eas_m_s": "m/s (EAS)", "frequency_hz": "Hz", ...},
     "run_id": "...", "loci": {"file": ..., "model": ...} | null,
     "test_points": [{"id": "TP1", "airspeed_eas_m_s": 182.9, "start_ns": ..., "end_ns": ...,
                      "dynamic_pressure_pa": ..., "quality": [...],
                      "modes": [{"frequency_hz", "frequency_hz_std", "damping_ratio",
                                 "damping_ratio_std", "predicted_mode", "predicted_frequency_hz",
                                 "predicted_damping_ratio", "mac", "quality", "method"}],
                      "methods": ["ssi-cov", "io-lscf", "era"]}],
     "alarms": [{"level", "kind", "mode", "airspeed_eas_m_s", "time_ns", "message", "window",
                 "test_point_id", "quality"}],
     "decisions": [{"test_point_id", "airspeed_eas_m_s", "time_ns", "decision": "go" | "hold" |
                    "no-go", "next_eas_m_s", "check_eas_m_s",
                    "modes": [{"mode", "decision", "reasons", "damping_at_check",
                               "damping_at_check_lower", ...}]}],
     "flutter_estimates": [{"test_point", "airspeed_eas_m_s", "mode", "method": "damping_trend"
                            | "flutter_margin" | "discrete_margin" | "model_update",
                            "flutter_speed_eas_m_s", "flutter_speed_std_eas_m_s"}],
     "model_updates": [{"test_point_id", "airspeed_eas_m_s", "time_ns", "test_points",
                        "parameters": {"stiffness_scale", "added_damping_ratio"},
                        "parameters_std", "identifiable", "reasons", "covariance", "chi2",
                        "n_observations", "error"}],
     "notes": ["not applicable: ..."],
     "ingest": {health counters, see docs/monitor.md}}

A standard deviation that is unknown is ``null``; so is ``predicted_mode`` (and the predicted
values) of an unmatched mode. Test points are in the order they ended, alarms in the order raised.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from flutterwatch.service.errors import RecordingError
from flutterwatch.service.events import (
    AlarmEvent,
    DecisionEvent,
    EstimateEvent,
    Event,
    ModelUpdateEvent,
    StatusEvent,
)
from flutterwatch.service.messages import json_safe

FORMAT = "flutterwatch-report"
VERSION = 1
UNITS = {
    "airspeed_eas_m_s": "m/s (equivalent airspeed)",
    "frequency_hz": "Hz",
    "frequency_hz_std": "Hz",
    "damping_ratio": "1 (fraction of critical)",
    "damping_ratio_std": "1",
    "predicted_frequency_hz": "Hz",
    "predicted_damping_ratio": "1",
    "mac": "1",
    "dynamic_pressure_pa": "Pa",
    "start_ns": "ns",
    "end_ns": "ns",
    "time_ns": "ns (data time)",
    "next_eas_m_s": "m/s (equivalent airspeed)",
    "check_eas_m_s": "m/s (equivalent airspeed)",
    "damping_at_check": "1 (fraction of critical)",
    "flutter_speed_eas_m_s": "m/s (equivalent airspeed)",
    "flutter_speed_std_eas_m_s": "m/s (equivalent airspeed)",
}


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def report_test_point(event: EstimateEvent) -> dict[str, Any]:
    """The report entry of a test-point estimate."""
    e = event.estimate
    tp = event.test_point
    modes = []
    for m in event.modes:
        x = m.estimate
        modes.append(
            {
                "frequency_hz": float(x.frequency_hz),
                "frequency_hz_std": _num(x.frequency_hz_std),
                "damping_ratio": float(x.damping_ratio),
                "damping_ratio_std": _num(x.damping_ratio_std),
                "predicted_mode": x.predicted_mode,
                "predicted_frequency_hz": _num(m.predicted_frequency_hz),
                "predicted_damping_ratio": _num(m.predicted_damping_ratio),
                "mac": _num(x.mac),
                "quality": list(x.quality),
                "method": x.method,  # the estimator (issue 19): ssi-cov, io-lscf or era
            }
        )
    methods = sorted({m["method"] for m in modes})
    return {
        "id": e.test_point_id,
        "airspeed_eas_m_s": e.airspeed_eas_m_s,
        "start_ns": e.window_start_ns,
        "end_ns": e.window_end_ns,
        "dynamic_pressure_pa": tp.dynamic_pressure_pa if tp is not None else None,
        "quality": list(e.quality),
        "modes": modes,
        "methods": methods,
    }


def report_alarm(event: AlarmEvent) -> dict[str, Any]:
    a = event.alarm
    ev = a.evidence()
    return {
        "level": a.level,
        "kind": a.kind,
        "mode": a.mode,
        "airspeed_eas_m_s": a.airspeed_eas_m_s,
        "time_ns": a.time_ns,
        "message": a.message,
        "window": event.window,
        "test_point_id": ev.get("test_point_id", ""),
        "quality": list(a.quality),
    }


class ReportSink:
    """Collect test points and alarms; write the report after every test point and raised
    alarm, with the final ingest counters at the end of the data and at :meth:`close`.

    Parameters
    ----------
    path : where to write (atomically); None to only collect (:meth:`report`)
    run_id : the monitor's run id
    loci : description of the loci used (file, model), or None
    """

    __test__ = False

    def __init__(
        self, path: str | Path | None, *, run_id: str = "", loci: dict[str, Any] | None = None
    ) -> None:
        self.path = None if path is None else Path(path)
        self.run_id = run_id
        self.loci = loci
        self.test_points: list[dict[str, Any]] = []
        self.alarms: list[dict[str, Any]] = []
        self.decisions: list[dict[str, Any]] = []
        self.flutter_estimates: list[dict[str, Any]] = []
        self.model_updates: list[dict[str, Any]] = []
        self.notes: list[str] = []
        self.ingest: dict[str, Any] = {}
        self._final = False  # the report with the final status was written

    def handle(self, event: Event) -> None:
        if isinstance(event, EstimateEvent) and event.estimate.window == "test_point":
            self.test_points.append(report_test_point(event))
            self.write()  # after every test point: a killed monitor loses at most the next one
        elif isinstance(event, AlarmEvent) and event.action == "raised":
            self.alarms.append(report_alarm(event))
            self.write()
        elif isinstance(event, DecisionEvent):
            body = event.message.payload()
            self.decisions.append(
                {k: v for k, v in body.items() if k not in ("event", "flutter_estimates", "notes")}
            )
            self.flutter_estimates += [
                {"test_point": event.test_point_id, "airspeed_eas_m_s": event.airspeed_eas_m_s, **f}
                for f in body.get("flutter_estimates", [])
            ]
            self.notes += list(event.new_notes)
            self.write()  # the decision after a test point is on disk with it
        elif isinstance(event, ModelUpdateEvent):
            body = event.message.payload()
            if event.update is not None:
                self.model_updates.append(
                    {k: v for k, v in body.items() if k not in ("event", "flutter_estimates")}
                )
            self.flutter_estimates += [
                {
                    "test_point": event.test_point_id,
                    "airspeed_eas_m_s": event.airspeed_eas_m_s,
                    **{
                        k: f[k]
                        for k in (
                            "mode",
                            "method",
                            "flutter_speed_eas_m_s",
                            "flutter_speed_std_eas_m_s",
                        )
                    },
                }
                for f in body.get("flutter_estimates", [])
            ]
            self.notes += list(event.new_notes)
            self.write()
        elif isinstance(event, StatusEvent):
            self.ingest = dict(event.status.get("ingest", {}))
            if event.final:
                self.write()
                self._final = True

    def report(self) -> dict[str, Any]:
        return json_safe(
            {
                "format": FORMAT,
                "version": VERSION,
                "units": UNITS,
                "run_id": self.run_id,
                "loci": self.loci,
                "test_points": self.test_points,
                "alarms": self.alarms,
                "decisions": self.decisions,
                "flutter_estimates": self.flutter_estimates,
                "model_updates": self.model_updates,
                "notes": self.notes,
                "ingest": self.ingest,
            }
        )

    def write(self) -> None:
        """Write the report as it stands now (atomically: a temporary file renamed)."""
        if self.path is None:
            return
        try:
            write_atomically(self.path, json.dumps(self.report(), indent=1, allow_nan=False))
        except OSError as exc:
            raise RecordingError(f"cannot write report {self.path}: {exc.strerror}") from None

    def close(self) -> None:
        if not self._final:
            self.write()


def write_atomically(path: Path, text: str) -> None:
    """``path`` replaced by ``text`` in one rename: it is always the old or the new content.

    The text goes to ``PATH.tmp`` first, renamed over ``path`` when complete; a write that
    fails removes it. A monitor killed (SIGKILL) during a write leaves that ``.tmp`` beside a
    complete ``path``; the next write replaces it.
    """
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_report(path: str | Path) -> dict[str, Any]:
    """Read a report back, checking its format tag."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RecordingError(f"cannot read report {p}: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise RecordingError(f"{p} is not a FlutterWatch report (format != {FORMAT!r})")
    return data
