"""Model updating from measured modes, and the updated flutter speed with its sigma.

The flight test measures, at each test point, the damped frequency and damping ratio of some
modes (with their sigmas). Two correction parameters of the model are estimated from them,
parameters every structural form of the model file has and that the measurements can tell
apart:

* ``stiffness_scale`` ``s_K``: the structure's stiffness times ``s_K`` (a flexibility divided by
  it; a modal structure's frequencies times ``sqrt(s_K)``): it moves every frequency, in vacuo
  and in the air, by ``sqrt(s_K)`` to first order, so it is determined by the frequencies;
* ``added_damping_ratio`` ``zeta_a`` >= 0: modal viscous damping added to every in-vacuo mode
  (``flutterwatch.simulator.simulate.deviate_model``); it shifts the measured damping ratios, so it is
  determined by the dampings.

They are estimated by regularised weighted least squares (Gauss-Newton on the loci of the
corrected model at the test speeds, Jacobian by central differences): the residuals are the
measurement errors over their sigmas and the departures from the prior, ``s_K = 1 +- 0.15``
(a 15 % stiffness error is far beyond a validated finite-element model's) and
``zeta_a = 0 +- 0.02`` (structural damping of 0-2 % of critical, the range of built-up metal
structures). The parameter covariance is ``(J^T W J + P^-1)^-1`` at the solution. A parameter
whose posterior sigma is more than 90 % of its prior sigma is **not identifiable** from the
measurements given (they carry less than a fifth of the information on it): it is held at its
prior value, with the reason, instead of being fitted to noise.

The updated flutter speed of each mode is that of the corrected model's loci; its sigma is
propagated linearly from the parameter covariance (central-difference gradient); and
:func:`sampled_flutter_std` checks it by sampling the covariance.

Pure numerics: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flutterwatch.predictor.errors import ConfigError, ModelError
from flutterwatch.predictor.model import Model

PARAMETERS = ("stiffness_scale", "added_damping_ratio")
#: speeds from ``track_from`` up to the highest test speed the modes are tracked over (so they
#: are numbered as a loci file starting at ``track_from`` numbers them)
TRACK_POINTS = 16
#: a parameter whose posterior sigma exceeds this share of its prior sigma is held at the prior
IDENTIFIABLE_RATIO = 0.9


@dataclass(frozen=True, slots=True)
class ModeObservation:
    """One measured mode at one test point.

    Attributes
    ----------
    speed : airspeed in the model's speed unit, at the model's reference density (the loci's)
    mode : the loci's mode number it was matched to (1-based)
    frequency_rad_s, frequency_std_rad_s : damped frequency and its sigma [rad/s]
    damping_ratio, damping_ratio_std : damping ratio and its sigma [-]
    """

    speed: float
    mode: int
    frequency_rad_s: float
    frequency_std_rad_s: float
    damping_ratio: float
    damping_ratio_std: float

    def __post_init__(self) -> None:
        for name in ("speed", "frequency_rad_s", "frequency_std_rad_s", "damping_ratio_std"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0) and not (
                name == "speed" and v == 0
            ):
                raise ConfigError(f"observation {name} = {v!r} must be a finite number > 0")
        if not (math.isfinite(self.damping_ratio) and -1 < self.damping_ratio < 1):
            raise ConfigError(
                f"observation damping_ratio = {self.damping_ratio!r} must be in (-1, 1)"
            )
        if not (isinstance(self.mode, int) and self.mode >= 1):
            raise ConfigError(f"observation mode = {self.mode!r} must be an integer >= 1")


@dataclass(frozen=True, slots=True)
class Prior:
    """The pre-test model's parameters and their standard deviations."""

    stiffness_scale: float = 1.0
    stiffness_scale_std: float = 0.15
    added_damping_ratio: float = 0.0
    added_damping_ratio_std: float = 0.02

    @property
    def mean(self) -> NDArray[np.float64]:
        return np.array([self.stiffness_scale, self.added_damping_ratio])

    @property
    def std(self) -> NDArray[np.float64]:
        return np.array([self.stiffness_scale_std, self.added_damping_ratio_std])


@dataclass(frozen=True, slots=True)
class UpdateResult:
    """The updated parameters (``PARAMETERS`` order), their covariance and what was fitted.

    Attributes
    ----------
    parameters, std : values and one-sigma uncertainties by name
    covariance : (2, 2) posterior covariance
    identifiable : per parameter, whether the measurements determine it (else held at prior)
    reasons : why a parameter is not identifiable
    chi2 : weighted squared residual of the measurements at the solution; n_obs : their number
    iterations : Gauss-Newton iterations
    model : the corrected model
    """

    parameters: dict[str, float]
    std: dict[str, float]
    covariance: NDArray[np.float64] = field(repr=False)
    identifiable: dict[str, bool]
    reasons: dict[str, str]
    chi2: float
    n_obs: int
    iterations: int
    model: Model = field(repr=False)


def corrected_model(model: Model, stiffness_scale: float, added_damping_ratio: float) -> Model:
    """``model`` with the two corrections applied."""
    from flutterwatch.predictor.deviation import TruthDeviation, deviate_model

    return deviate_model(
        model,
        TruthDeviation(
            stiffness_scale=float(stiffness_scale),
            added_damping_ratio=max(float(added_damping_ratio), 0.0),
        ),
    )


def _predict(
    model: Model,
    theta: NDArray[np.float64],
    obs: Sequence[ModeObservation],
    n_modes: int,
    track_from: float | None = None,
) -> NDArray[np.float64]:
    """Predicted (frequency, damping) of every observation, stacked: shape (2 n_obs,)."""
    from flutterwatch.predictor.loci import compute_loci

    speeds = np.unique([o.speed for o in obs])
    if track_from is not None and 0 <= track_from < speeds[0]:
        # mode numbers are given at the first speed and followed up: start where the loci do
        speeds = np.unique(
            np.concatenate([np.linspace(track_from, speeds[-1], TRACK_POINTS), speeds])
        )
    if speeds.size == 1:
        speeds = np.array([speeds[0], speeds[0] + max(1e-3 * speeds[0], 1e-3)])
    loci = compute_loci(corrected_model(model, theta[0], theta[1]), speeds, n_modes=n_modes)
    col = {float(v): k for k, v in enumerate(loci.speeds)}
    w = np.array([loci.frequency_rad_s[o.mode - 1, col[float(o.speed)]] for o in obs])
    z = np.array([loci.damping_ratio[o.mode - 1, col[float(o.speed)]] for o in obs])
    return np.concatenate([w, z])


def update_model(
    model: Model,
    observations: Sequence[ModeObservation],
    prior: Prior | None = None,
    *,
    max_iterations: int = 20,
    tolerance: float = 1e-8,
    track_from: float | None = None,
) -> UpdateResult:
    """Estimate the corrections from the observations (see the module docstring).

    ``track_from``: the speed the observations' mode numbers refer to (the loci's first speed:
    the modes are numbered there and tracked up to the test speeds); None: the lowest test speed.

    Raises
    ------
    ConfigError
        With no observation, or one of a mode the model does not have.
    """
    prior = prior if prior is not None else Prior()
    obs = list(observations)
    if not obs:
        raise ConfigError("model update: no measured mode to update from")
    n_modes = max(o.mode for o in obs)
    from flutterwatch.predictor.structure import vibration_frequencies

    if n_modes > len(vibration_frequencies(model)):
        raise ConfigError(
            f"model update: mode {n_modes} is beyond the model's "
            f"{len(vibration_frequencies(model))} modes"
        )
    y = np.array([o.frequency_rad_s for o in obs] + [o.damping_ratio for o in obs])
    sy = np.array([o.frequency_std_rad_s for o in obs] + [o.damping_ratio_std for o in obs])
    p0, ps = prior.mean, prior.std
    h = np.array([1e-4, 1e-4])
    theta = p0.copy()
    it = 0
    for it in range(1, max_iterations + 1):
        f0 = _predict(model, theta, obs, n_modes, track_from)
        jac = np.empty((y.size, 2))
        for k in range(2):
            tp, tm = theta.copy(), theta.copy()
            tp[k] += h[k]
            tm[k] -= h[k]
            if k == 1 and tm[k] < 0:  # one-sided at the bound zeta_a = 0
                jac[:, k] = (_predict(model, tp, obs, n_modes, track_from) - f0) / h[k]
            else:
                jac[:, k] = (
                    _predict(model, tp, obs, n_modes, track_from)
                    - _predict(model, tm, obs, n_modes, track_from)
                ) / (2 * h[k])
        a = np.vstack([jac / sy[:, None], np.diag(1 / ps)])
        r = np.concatenate([(y - f0) / sy, (p0 - theta) / ps])
        step = np.linalg.lstsq(a, r, rcond=None)[0]
        new = theta + step
        new[0] = max(new[0], 0.05)
        new[1] = max(new[1], 0.0)
        done = np.all(np.abs(new - theta) <= tolerance * (1 + np.abs(theta)))
        theta = new
        if done:
            break
    data_info = (jac / sy[:, None]).T @ (jac / sy[:, None])
    cov = np.linalg.inv(data_info + np.diag(1 / ps**2))
    std = np.sqrt(np.diag(cov))
    identifiable, reasons = {}, {}
    for k, name in enumerate(PARAMETERS):
        ok = bool(std[k] < IDENTIFIABLE_RATIO * ps[k])
        identifiable[name] = ok
        if not ok:
            reasons[name] = (
                f"{name}: the measurements carry too little information (posterior "
                f"sigma {std[k]:.3g} is {std[k] / ps[k]:.0%} of the prior's "
                f"{ps[k]:.3g}); held at the prior {p0[k]:g}"
            )
    # a parameter the data cannot determine is held at its prior; the others re-fitted with it
    held = [k for k, name in enumerate(PARAMETERS) if not identifiable[name]]
    if held:
        theta[held] = p0[held]
        cov[held, :] = 0.0
        cov[:, held] = 0.0
        cov[held, held] = ps[held] ** 2
        free = [k for k in range(2) if k not in held]
        if free:
            f0 = _predict(model, theta, obs, n_modes, track_from)
            jf = jac[:, free] / sy[:, None]
            af = np.vstack([jf, np.diag(1 / ps[free])])
            rf = np.concatenate([(y - f0) / sy, (p0[free] - theta[free]) / ps[free]])
            theta[free] += np.linalg.lstsq(af, rf, rcond=None)[0]
            theta[1] = max(theta[1], 0.0)
            cov_f = np.linalg.inv(jf.T @ jf + np.diag(1 / ps[free] ** 2))
            cov[np.ix_(free, free)] = cov_f
        std = np.sqrt(np.diag(cov))
    resid = (y - _predict(model, theta, obs, n_modes, track_from)) / sy
    return UpdateResult(
        parameters=dict(zip(PARAMETERS, (float(x) for x in theta))),
        std=dict(zip(PARAMETERS, (float(x) for x in std))),
        covariance=cov,
        identifiable=identifiable,
        reasons=reasons,
        chi2=float(resid @ resid),
        n_obs=y.size,
        iterations=it,
        model=corrected_model(model, theta[0], theta[1]),
    )


@dataclass(frozen=True, slots=True)
class FlutterEstimate:
    """A mode's flutter speed of the updated model [model speed unit] and its sigma."""

    mode: int
    speed: float
    std: float
    frequency_rad_s: float


def _flutter_speeds(
    model: Model, speeds: NDArray[np.float64], n_modes: int | None
) -> dict[int, tuple[float, float]]:
    from flutterwatch.predictor.loci import compute_loci

    loci = compute_loci(model, speeds, n_modes=n_modes)
    out: dict[int, tuple[float, float]] = {}
    for c in sorted(loci.flutter, key=lambda c: c.speed):
        out.setdefault(int(c.mode), (float(c.speed), float(c.frequency_rad_s)))
    return out


def updated_flutter(
    model: Model, result: UpdateResult, speeds: NDArray[np.float64], n_modes: int | None = None
) -> tuple[FlutterEstimate, ...]:
    """Flutter speed (lowest crossing) of every mode of the updated model on the ``speeds``
    grid, with its sigma propagated linearly from ``result.covariance``."""
    theta = np.array([result.parameters[p] for p in PARAMETERS])
    base = _flutter_speeds(result.model, speeds, n_modes)
    grads: dict[int, NDArray[np.float64]] = {m: np.zeros(2) for m in base}
    for k in range(2):
        s = math.sqrt(result.covariance[k, k])
        if s == 0:
            continue
        h = 0.1 * s
        tp, tm = theta.copy(), theta.copy()
        tp[k] += h
        tm[k] = max(tm[k] - h, 0.0) if k == 1 else tm[k] - h
        fp = _flutter_speeds(corrected_model(model, *tp), speeds, n_modes)
        fm = _flutter_speeds(corrected_model(model, *tm), speeds, n_modes)
        for m in base:
            if m in fp and m in fm:
                grads[m][k] = (fp[m][0] - fm[m][0]) / (tp[k] - tm[k])
    return tuple(
        FlutterEstimate(m, v, float(math.sqrt(max(g @ result.covariance @ g, 0.0))), w)
        for m, (v, w) in sorted(base.items())
        for g in (grads[m],)
    )


def sampled_flutter_std(
    model: Model,
    result: UpdateResult,
    speeds: NDArray[np.float64],
    mode: int,
    n_samples: int = 100,
    seed: int = 0,
) -> float:
    """The standard deviation of ``mode``'s flutter speed over samples of the parameter
    covariance (the check of :func:`updated_flutter`'s linear sigma)."""
    rng = np.random.default_rng(seed)
    theta = np.array([result.parameters[p] for p in PARAMETERS])
    draws = rng.multivariate_normal(theta, result.covariance, size=n_samples)
    v = []
    for d in draws:
        f = _flutter_speeds(corrected_model(model, max(d[0], 0.05), max(d[1], 0.0)), speeds, None)
        if mode in f:
            v.append(f[mode][0])
    if len(v) < 2:
        raise ModelError(f"mode {mode} has no flutter in the speed range for the samples")
    return float(np.std(v, ddof=1))
