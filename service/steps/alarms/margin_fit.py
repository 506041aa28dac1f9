"""A flutter margin measured at test points, fitted in dynamic pressure and extrapolated to zero.

Shared by the Zimmerman-Weissenburger margin (:mod:`~flutterwatch.service.steps.alarms.zw_margin`) and the
discrete-time margin (:mod:`~flutterwatch.service.steps.alarms.discrete_margin`): the margins ``F +- sigma``
at dynamic pressures ``q`` are fitted (:func:`~flutterwatch.service.steps.alarms.fit.fit_auto`, weights
``1/sigma^2``), the fit's first zero beyond the latest q is the predicted flutter dynamic
pressure ``q_F`` (delta-method sigma) and EAS ``sqrt(2 q_F / rho_0)``, and with
``q_check = rho_0 ((1 + margin) V_next)^2 / 2``:

- warning: the latest measured margin <= 0, or the fit reaches 0 at q <= q_check;
- caution: the lower ``z`` sigma bound of the fit reaches 0 at q <= q_check.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from flutterwatch.service.config import FitKind
from flutterwatch.service.steps.alarms.fit import PolyFit, fit_auto
from flutterwatch.service.steps.alarms.types import AlarmLevel, fnum
from flutterwatch.service.steps.segment import (
    RHO0_KG_M3,
    dynamic_pressure_pa,
    eas_from_dynamic_pressure,
)


class MarginFitConfig(Protocol):
    """The fields of FlutterMarginConfig / DiscreteMarginConfig read here."""

    @property
    def fit(self) -> FitKind: ...
    @property
    def quadratic_min_points(self) -> int: ...
    @property
    def quadratic_significance(self) -> float: ...
    @property
    def scale_by_chi2(self) -> bool: ...
    @property
    def margin_fraction(self) -> float: ...
    @property
    def z(self) -> float: ...


@dataclass(frozen=True, slots=True)
class MarginExtrapolation:
    """The fit, the alarm level it calls for (None: none), why, and the evidence."""

    fit: PolyFit
    level: AlarmLevel | None
    reasons: tuple[str, ...]
    check_eas_m_s: float
    flags: tuple[str, ...]
    evidence: dict[str, object] = field(default_factory=dict)


def extrapolate_margin(
    q: NDArray[np.float64],
    f: NDArray[np.float64],
    f_std: NDArray[np.float64],
    next_eas_m_s: float | None,
    config: MarginFitConfig,
    name: str = "F",
) -> MarginExtrapolation:
    """Fit ``f +- f_std`` at ``q`` [Pa] and extrapolate to zero (see the module docstring).

    A sigma of 0 (no sigmas reported) would make the fit singular: it is floored at 1e-6 of
    ``max |f|``. ``name`` names the margin in the reasons.
    """
    fs = np.maximum(f_std, 1e-6 * np.max(np.abs(f)) + 1e-300)
    fit = fit_auto(
        q,
        f,
        fs,
        config.fit,
        config.quadratic_min_points,
        config.quadratic_significance,
        config.scale_by_chi2,
    )
    q_last = float(np.max(q))
    v_last = eas_from_dynamic_pressure(q_last)
    v_next = v_last if next_eas_m_s is None else max(float(next_eas_m_s), v_last)
    v_check = (1.0 + config.margin_fraction) * v_next
    q_check = dynamic_pressure_pa(v_check)
    q_f = fit.first_crossing(0.0, q_last)
    q_f_std = fit.crossing_std(q_f) if q_f is not None else None
    v_f = eas_from_dynamic_pressure(q_f) if q_f is not None else None
    v_f_std = q_f_std / (RHO0_KG_M3 * v_f) if (q_f_std is not None and v_f) else None
    q_b = fit.first_band_crossing(0.0, config.z, q_last, q_check)
    level: AlarmLevel | None = None
    reasons: list[str] = []
    if f[-1] <= 0:
        level = "warning"
        reasons.append(f"measured margin {name} = {f[-1]:.4g} <= 0")
    elif q_f is not None and q_f <= q_check:
        level = "warning"
        reasons.append(f"extrapolated {name} reaches 0 at q = {q_f:.0f} Pa ({v_f:.1f} m/s EAS)")
    elif q_b is not None:
        level = "caution"
        reasons.append(
            f"the {config.z:g}-sigma lower bound of {name} reaches 0 at "
            f"q = {q_b:.0f} Pa ({eas_from_dynamic_pressure(q_b):.1f} m/s EAS)"
        )
    flags = ("poor_fit",) if fit.dof > 0 and fit.reduced_chi2 > 4.0 else ()
    evidence: dict[str, object] = {
        "fit": "quadratic" if fit.degree == 2 else "linear",
        "coefficients": [float(c) for c in fit.coefficients],
        "coefficients_covariance": fit.covariance.tolist(),
        "chi2": fit.chi2,
        "dof": fit.dof,
        "covariance_scale": fit.scale,
        "n_points": int(q.size),
        "dynamic_pressures_pa": q.tolist(),
        "margins": f.tolist(),
        "margin_stds": fs.tolist(),
        "last_eas_m_s": v_last,
        "next_eas_m_s": v_next,
        "check_eas_m_s": v_check,
        "check_dynamic_pressure_pa": q_check,
        "margin_fraction": config.margin_fraction,
        "flutter_dynamic_pressure_pa": fnum(q_f),
        "flutter_dynamic_pressure_std_pa": fnum(q_f_std),
        "flutter_eas_m_s": fnum(v_f),
        "flutter_eas_std_m_s": fnum(v_f_std),
        "lower_bound_zero_dynamic_pressure_pa": fnum(q_b),
        "z": config.z,
    }
    return MarginExtrapolation(fit, level, tuple(reasons), v_check, flags, evidence)
