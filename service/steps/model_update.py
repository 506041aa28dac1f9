"""After each test point: the model updated from every matched measurement so far, and its
flutter speed with a sigma (issue 17; the numerics are :mod:`flutterwatch.predictor.update`).

:class:`ModelUpdater` keeps the matched modes of every test point flown (one per predicted mode
and test point, :func:`~flutterwatch.service.steps.alarms.types.mode_points`), and after each test point
re-estimates the model's two corrections (``stiffness_scale``, ``added_damping_ratio``) from all
of them by :func:`flutterwatch.predictor.update.update_model` (regularised weighted least squares, prior
1 +- 0.15 and 0 +- 0.02; a parameter the data cannot determine is held at its prior, with the
reason), then the updated model's flutter speed per mode with its linearised sigma
(:func:`flutterwatch.predictor.update.updated_flutter`).

Units where the loci meet the measurements, as in :mod:`flutterwatch.service.steps.match`: the loci's (and the
model's) speeds times ``loci.speed_m_s`` are taken as equivalent airspeeds, so a test point's EAS
[m/s] is ``eas / speed_m_s`` model speed units at the model's reference density, and a flutter
speed of the updated model ``v`` is ``v * speed_m_s`` m/s EAS.

Cost: every update is a Gauss-Newton fit (a few loci of the corrected model at the test points'
speeds, tracked up from the loci's first speed so that the modes are numbered as the loci's) and
one flutter search on a coarse grid, ``0.6 ... 1.5`` times the pre-test flutter speed in 1 % steps
(5 % steps below, from the loci's first speed) (the crossing itself is refined by bisection in
:func:`flutterwatch.predictor.loci.compute_loci`, so the grid step does not limit its precision; a stiffness
scale within 3 prior sigmas moves the flutter speed by a factor sqrt(0.55 ... 1.45) = 0.74 ...
1.2). 1.6-2.9 s per test point for the BAH wing on a loaded 2-core machine (6 modes, up to 7
test points); it runs on the pipeline's thread after the test point's
identification (never on zenoh's), so a live monitor and a replay compute the same numbers at the
same point of the stream.

Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flutterwatch.predictor.errors import FlutterWatchError
from flutterwatch.service.steps.alarms.types import ModePoint, PredictedLocus, sigma_missing

#: the flutter search grid, as multiples of the lowest pre-test flutter speed (1 % steps)
GRID_LOW, GRID_HIGH, GRID_POINTS = 0.6, 1.5, 91
#: points of the updated loci drawn on the overlay (over the loci's speed range)
LOCI_POINTS = 120

SKIPPED_NOTE = (
    "model update skipped: no model (give --model MODEL.json, or predict the loci "
    "with `flutterwatch predict`, which embeds the model in the loci file)"
)


@dataclass(frozen=True, slots=True)
class UpdatedFlutter:
    """One mode's flutter speed of the updated model [m/s EAS], its sigma, and the pre-test one."""

    mode: int
    flutter_speed_eas_m_s: float
    flutter_speed_std_eas_m_s: float
    frequency_hz: float
    pretest_flutter_speed_eas_m_s: float | None


@dataclass(frozen=True, slots=True)
class ModelUpdate:
    """The model updated after a test point (see the module docstring).

    Attributes
    ----------
    test_point_id, airspeed_eas_m_s, time_ns : the test point just flown
    test_points : how many test points contributed measurements
    parameters, std, identifiable, reasons : the corrections (``flutterwatch.predictor.update.PARAMETERS``)
    covariance : their (2, 2) posterior covariance
    chi2, n_observations : the fit's weighted squared residual and the number of measured values
    flutter : the updated flutter speed of every mode that flutters on the search grid
    loci : the updated model's loci per mode, speeds EAS [m/s] (when asked for: the overlay)
    error : why the update could not be computed ("" when it was)
    """

    test_point_id: str
    airspeed_eas_m_s: float
    time_ns: int
    test_points: int
    parameters: dict[str, float] = field(default_factory=dict)
    std: dict[str, float] = field(default_factory=dict)
    identifiable: dict[str, bool] = field(default_factory=dict)
    reasons: dict[str, str] = field(default_factory=dict)
    covariance: tuple[tuple[float, ...], ...] = ()
    chi2: float | None = None
    n_observations: int = 0
    flutter: tuple[UpdatedFlutter, ...] = ()
    loci: dict[int, PredictedLocus] = field(default_factory=dict, repr=False)
    error: str = ""


def _pretest_flutter(loci: Any) -> dict[int, float]:
    """The loci's lowest flutter speed per mode [model speed unit]."""
    out: dict[int, float] = {}
    for f in getattr(loci, "flutter", ()):
        v, m = f.get("speed"), f.get("mode")
        if isinstance(v, (int, float)) and math.isfinite(v) and isinstance(m, int):
            out[m] = min(out.get(m, math.inf), float(v))
    return out


def flutter_grid(loci: Any) -> np.ndarray:
    """The speeds [model unit] the updated flutter speed is searched on (module docstring):
    from the loci's first speed (where the modes are numbered, as in the loci) in steps of
    5 % of the pre-test flutter speed, then in 1 % steps; without a pre-test flutter, the loci's
    own speed range."""
    v = np.asarray(loci.speeds, float)
    v0 = max(float(v[0]), 0.0)
    pre = _pretest_flutter(loci)
    if not pre:
        return np.linspace(v0, v[-1], GRID_POINTS)
    fine = min(pre.values()) * np.linspace(GRID_LOW, GRID_HIGH, GRID_POINTS)
    lead = np.arange(v0, fine[0], 0.05 * min(pre.values()))
    return np.unique(np.concatenate([lead, fine]))


class ModelUpdater:
    """Update ``model`` after every test point from all matched measurements so far.

    Parameters
    ----------
    model : the pre-test :class:`flutterwatch.predictor.model.Model` (the one the loci were predicted from)
    loci : the :class:`flutterwatch.predictor.locifile.LociFile` the modes are matched to
    want_loci : also compute the updated loci (for the overlay)
    """

    def __init__(self, model: Any, loci: Any, *, want_loci: bool = False) -> None:
        from flutterwatch.predictor.structure import vibration_frequencies

        self.model = model
        self.loci = loci
        self.want_loci = want_loci
        self.speed_m_s = float(loci.speed_m_s)
        self.n_model_modes = len(vibration_frequencies(model))
        self.pretest = _pretest_flutter(loci)
        self.grid = flutter_grid(loci)
        self._points: list[tuple[ModePoint, ...]] = []
        self.last: ModelUpdate | None = None

    def observations(self) -> list[Any]:
        """Every usable matched measurement so far as :class:`flutterwatch.predictor.update.ModeObservation`
        (a mode the model has, finite values, sigmas > 0; speed in the model's unit)."""
        from flutterwatch.predictor.update import ModeObservation

        out = []
        for tp in self._points:
            for p in tp:
                if p.mode is None or not 1 <= p.mode <= self.n_model_modes or sigma_missing(p):
                    continue
                w, sw = 2 * math.pi * p.frequency_hz, 2 * math.pi * p.frequency_hz_std
                z, sz = p.damping_ratio, p.damping_ratio_std
                if (
                    not all(math.isfinite(x) for x in (w, sw, z, sz))
                    or sw <= 0
                    or sz <= 0
                    or w <= 0
                    or not -1 < z < 1
                    or p.airspeed_eas_m_s < 0
                ):
                    continue
                out.append(
                    ModeObservation(p.airspeed_eas_m_s / self.speed_m_s, int(p.mode), w, sw, z, sz)
                )
        return out

    def add_test_point(
        self, test_point_id: str, airspeed_eas_m_s: float, time_ns: int, points: Sequence[ModePoint]
    ) -> ModelUpdate | None:
        """A test point's modes; the update from all test points so far, or None when no
        usable measurement came yet."""
        from flutterwatch.predictor.update import update_model, updated_flutter

        matched = tuple(p for p in points if p.mode is not None)
        if matched:
            self._points.append(matched)
        obs = self.observations()
        if not obs:
            return None
        base = dict(
            test_point_id=test_point_id,
            airspeed_eas_m_s=float(airspeed_eas_m_s),
            time_ns=int(time_ns),
            test_points=len(self._points),
        )
        try:
            res = update_model(self.model, obs, track_from=max(float(self.loci.speeds[0]), 0.0))
            flutter = updated_flutter(self.model, res, self.grid)
            loci = self._loci(res.model) if self.want_loci else {}
        except (FlutterWatchError, np.linalg.LinAlgError, ValueError) as exc:
            up = ModelUpdate(
                **base,
                n_observations=2 * len(obs),
                error=f"model update after {test_point_id} failed: {exc}",
            )
            self.last = up
            return up
        f = self.speed_m_s
        out = tuple(
            UpdatedFlutter(
                e.mode,
                e.speed * f,
                e.std * f,
                e.frequency_rad_s / (2 * math.pi),
                self.pretest[e.mode] * f if e.mode in self.pretest else None,
            )
            for e in flutter
            if math.isfinite(e.speed) and math.isfinite(e.std)
        )
        cov = tuple(tuple(float(x) for x in row) for row in np.asarray(res.covariance))
        up = ModelUpdate(
            **base,
            parameters=dict(res.parameters),
            std=dict(res.std),
            identifiable=dict(res.identifiable),
            reasons=dict(res.reasons),
            covariance=cov,
            chi2=res.chi2,
            n_observations=res.n_obs,
            flutter=out,
            loci=loci,
        )
        self.last = up
        return up

    def _loci(self, model: Any) -> dict[int, PredictedLocus]:
        from flutterwatch.predictor.loci import compute_loci
        from flutterwatch.service.errors import DataError

        v = np.asarray(self.loci.speeds, float)
        speeds = np.linspace(max(v[0], 0.0), v[-1], LOCI_POINTS)
        lo = compute_loci(model, speeds, n_modes=len(self.loci.modes))
        out = {}
        for j in range(lo.frequency_rad_s.shape[0]):
            try:
                out[j + 1] = PredictedLocus.from_arrays(
                    j + 1, lo.speeds * self.speed_m_s, lo.frequency_rad_s[j], lo.damping_ratio[j]
                )
            except DataError:
                continue
        return out


def model_update_to_dict(up: ModelUpdate) -> dict[str, Any]:
    """Plain JSON data (the wire message's and the status's form; speeds EAS [m/s])."""
    return {
        "event": "model_update",
        "test_point_id": up.test_point_id,
        "airspeed_eas_m_s": up.airspeed_eas_m_s,
        "time_ns": up.time_ns,
        "test_points": up.test_points,
        "parameters": up.parameters,
        "parameters_std": up.std,
        "identifiable": up.identifiable,
        "reasons": up.reasons,
        "covariance": [list(r) for r in up.covariance],
        "chi2": up.chi2,
        "n_observations": up.n_observations,
        "flutter_estimates": [
            {
                "mode": f.mode,
                "method": "model_update",
                "flutter_speed_eas_m_s": f.flutter_speed_eas_m_s,
                "flutter_speed_std_eas_m_s": f.flutter_speed_std_eas_m_s,
                "frequency_hz": f.frequency_hz,
                "pretest_flutter_speed_eas_m_s": f.pretest_flutter_speed_eas_m_s,
            }
            for f in up.flutter
        ],
        "error": up.error,
    }
