"""Monte-Carlo flutter prediction: model parameters sampled, the predictor run on each sample.

Pure numerics (numpy, and the predictor), no I/O; the Dask orchestration is in
:mod:`flutterwatch.campaign.mc_run`.

Parameters (``--vary PARAM:DIST``), each a *factor* on the model's nominal value:

==================  =============================================================================
``stiffness``       K -> s K (a flexibility matrix divided by s; ``simulate.deviate_model``)
``mass``            M -> s M
``damping``         structural damping matrix (or modal damping ratios) -> s C
``density``         air density -> s rho (the model's reference density, or ``--density``)
``frequency<k>``    in-vacuo frequency of mode k -> s omega_k (modal structures only)
``wagner_alpha<n>`` the n-th Wagner coefficient alpha_n -> s alpha_n (Eq. 11; their sum moves too)
``wagner_beta<n>``  the n-th Wagner lag beta_n -> s beta_n
==================  =============================================================================

Distributions: ``normal(MEAN,SD)``, ``uniform(LO,HI)``, ``lognormal(MU,SIGMA)`` (the factor is
exp(N(MU, SIGMA^2))). A factor must stay > 0: a normal needs MEAN > 5 SD, a uniform LO > 0.

Seeding: sample i draws its factors, in the order the parameters were given, from
``numpy.random.default_rng(SeedSequence(seed).spawn(N)[i])``, so the samples (and every
prediction made from them) are the same however they are split among tasks and workers.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from flutterwatch.predictor.errors import ConfigError, FlutterWatchError
from flutterwatch.predictor.model import Model

DistKind = Literal["normal", "uniform", "lognormal"]
_PARAM = re.compile(r"^(stiffness|mass|damping|density|frequency(\d+)|wagner_(alpha|beta)(\d+))$")
_DIST = re.compile(r"^(normal|uniform|lognormal)\(\s*([^,()]+)\s*,\s*([^,()]+)\s*\)$")


@dataclass(frozen=True, slots=True)
class Distribution:
    """A factor's distribution: ``kind(a, b)`` (see the module docstring)."""

    kind: DistKind
    a: float
    b: float

    def __post_init__(self) -> None:
        a, b = self.a, self.b
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ConfigError(f"{self}: parameters must be finite")
        if self.kind == "normal" and not (b >= 0 and a > 5 * b):
            raise ConfigError(f"{self}: a factor needs SD >= 0 and MEAN > 5 SD (stays > 0)")
        if self.kind == "uniform" and not 0 < a < b:
            raise ConfigError(f"{self}: needs 0 < LO < HI")
        if self.kind == "lognormal" and not b >= 0:
            raise ConfigError(f"{self}: needs SIGMA >= 0")

    def __str__(self) -> str:
        return f"{self.kind}({self.a:g},{self.b:g})"

    def draw(self, rng: np.random.Generator) -> float:
        if self.kind == "normal":
            return float(rng.normal(self.a, self.b))
        if self.kind == "uniform":
            return float(rng.uniform(self.a, self.b))
        return float(math.exp(rng.normal(self.a, self.b)))


@dataclass(frozen=True, slots=True)
class Vary:
    """One sampled parameter: ``param`` (see the module docstring) and its distribution."""

    param: str
    dist: Distribution

    def __str__(self) -> str:
        return f"{self.param}:{self.dist}"


def parse_vary(text: str) -> Vary:
    """``PARAM:DIST``, e.g. ``stiffness:normal(1,0.03)`` -> :class:`Vary`."""
    param, sep, dist = text.partition(":")
    param, dist = param.strip(), dist.strip().replace(" ", "")
    if not sep or not _PARAM.match(param):
        raise ConfigError(
            f"--vary {text!r}: PARAM must be stiffness, mass, damping, density, "
            "frequency<k>, wagner_alpha<n> or wagner_beta<n>, as PARAM:DIST"
        )
    m = _DIST.match(dist)
    if not m:
        raise ConfigError(
            f"--vary {text!r}: DIST must be normal(MEAN,SD), uniform(LO,HI) or lognormal(MU,SIGMA)"
        )
    try:
        a, b = float(m.group(2)), float(m.group(3))
    except ValueError:
        raise ConfigError(f"--vary {text!r}: distribution parameters must be numbers") from None
    try:
        return Vary(param, Distribution(m.group(1), a, b))  # type: ignore[arg-type]
    except ConfigError as exc:
        raise ConfigError(f"--vary {text!r}: {exc}") from None


def check_varies(model: Model, varies: Sequence[Vary]) -> None:
    """Every parameter exists in ``model`` and is given once."""
    names = [v.param for v in varies]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"--vary {dup[0]} is given twice")
    s = model.structure
    for v in varies:
        m = _PARAM.match(v.param)
        assert m is not None  # parse_vary checked it
        if v.param == "damping":
            has = s.damping_ratio is not None if s.kind == "modal" else s.damping is not None
            if not has:
                raise ConfigError(
                    f"--vary damping: model {model.name!r} has no structural damping to scale"
                )
        elif m.group(2):
            k = int(m.group(2))
            if s.kind != "modal":
                raise ConfigError(
                    f"--vary {v.param}: per-mode frequencies need a modal "
                    f"structure (this model's is {s.kind!r})"
                )
            n = len(s.frequencies_rad_s)  # type: ignore[arg-type]
            if not 1 <= k <= n:
                raise ConfigError(f"--vary {v.param}: the model has modes 1..{n}")
        elif m.group(3):
            k, n = int(m.group(4)), len(model.wagner.alpha)
            if not 1 <= k <= n:
                raise ConfigError(f"--vary {v.param}: the model's Wagner function has terms 1..{n}")


def sample_factors(varies: Sequence[Vary], n: int, seed: int) -> np.ndarray:
    """(n, len(varies)) factors; row i from ``SeedSequence(seed).spawn(n)[i]``."""
    if not (isinstance(n, int) and n >= 1):
        raise ConfigError(f"--monte-carlo must be an integer >= 1, got {n!r}")
    if not (isinstance(seed, int) and seed >= 0):
        raise ConfigError(f"--seed must be an integer >= 0, got {seed!r}")
    out = np.empty((n, len(varies)))
    for i, child in enumerate(np.random.SeedSequence(seed).spawn(n)):
        rng = np.random.default_rng(child)
        out[i] = [v.dist.draw(rng) for v in varies]
    return out


def apply_factors(
    model: Model, varies: Sequence[Vary], factors: Sequence[float], density: float
) -> tuple[Model, float]:
    """The sampled model and density (``density`` is the nominal one)."""
    from flutterwatch.predictor.deviation import TruthDeviation, deviate_model

    f = dict(zip((v.param for v in varies), (float(x) for x in factors)))
    dev = TruthDeviation(
        stiffness_scale=f.get("stiffness", 1.0),
        mass_scale=f.get("mass", 1.0),
        damping_scale=f.get("damping", 1.0),
    )
    out = deviate_model(model, dev)
    s = out.structure
    freq = {int(k[9:]): x for k, x in f.items() if k.startswith("frequency")}
    if freq:
        w = np.array(s.frequencies_rad_s, dtype=float)
        for k, x in freq.items():
            w[k - 1] *= x
        w.setflags(write=False)
        out = replace(out, structure=replace(s, frequencies_rad_s=w))
    alpha, beta = list(out.wagner.alpha), list(out.wagner.beta)
    for k, x in f.items():
        if k.startswith("wagner_alpha"):
            alpha[int(k[12:]) - 1] *= x
        elif k.startswith("wagner_beta"):
            beta[int(k[11:]) - 1] *= x
    if any(k.startswith("wagner_") for k in f):
        out = replace(
            out,
            wagner=replace(
                out.wagner,
                alpha=tuple(alpha),
                beta=tuple(beta),
                name=f"{out.wagner.name} (sampled)",
            ),
        )
    return out, density * f.get("density", 1.0)


@dataclass(frozen=True, slots=True)
class SampleResult:
    """The prediction of one sample.

    Attributes
    ----------
    index : the sample's index; factors : its factors (in the ``--vary`` order)
    flutter : (n_modes,) lowest flutter speed of each mode [model speed unit], NaN: none in range
    flutter_frequency_rad_s : (n_modes,) frequency at that flutter speed, NaN: none
    divergence : lowest divergence speed, NaN: none in range
    damping_ratio, frequency_rad_s : (n_modes, n_speeds) on the requested speed grid
    error : why the predictor failed on this sample (then the arrays are NaN), or None
    """

    index: int
    factors: tuple[float, ...]
    flutter: np.ndarray
    flutter_frequency_rad_s: np.ndarray
    divergence: float
    damping_ratio: np.ndarray
    frequency_rad_s: np.ndarray
    error: str | None = None


def predict_sample(
    model: Model,
    speeds: np.ndarray,
    varies: Sequence[Vary],
    index: int,
    factors: Sequence[float],
    *,
    density: float,
    n_modes: int,
    method: Any = "auto",
) -> SampleResult:
    """Transient loci of sample ``index`` and its events (see :class:`SampleResult`)."""
    from flutterwatch.predictor.loci import compute_loci

    nan = np.full(n_modes, np.nan)
    grid = np.full((n_modes, speeds.size), np.nan)
    try:
        m, rho = apply_factors(model, varies, factors, density)
        loci = compute_loci(m, speeds, density=rho, method=method, n_modes=n_modes)
    except FlutterWatchError as exc:
        return SampleResult(
            index,
            tuple(map(float, factors)),
            nan,
            nan.copy(),
            math.nan,
            grid,
            grid.copy(),
            error=str(exc),
        )
    flutter, f_w = nan.copy(), nan.copy()
    for c in sorted(loci.flutter, key=lambda c: c.speed):
        j = c.mode - 1
        if 0 <= j < n_modes and math.isnan(flutter[j]):
            flutter[j], f_w[j] = c.speed, c.frequency_rad_s
    div = min((d.speed for d in loci.divergence), default=math.nan)
    k = min(n_modes, loci.damping_ratio.shape[0])
    zeta, w = grid.copy(), grid.copy()
    for j in range(k):
        zeta[j] = np.interp(speeds, loci.speeds, loci.damping_ratio[j])
        w[j] = np.interp(speeds, loci.speeds, loci.frequency_rad_s[j])
    return SampleResult(index, tuple(map(float, factors)), flutter, f_w, float(div), zeta, w)


def predict_chunk(
    model: Model,
    speeds: np.ndarray,
    varies: Sequence[Vary],
    indices: Sequence[int],
    factors: np.ndarray,
    *,
    density: float,
    n_modes: int,
    method: Any = "auto",
) -> list[SampleResult]:
    """:func:`predict_sample` for each of ``indices`` (``factors`` row by row), one BLAS
    thread: the same sample gives the same floats on any worker."""
    from flutterwatch.campaign.blas import single_threaded_blas

    with single_threaded_blas():
        return [
            predict_sample(
                model, speeds, varies, int(i), f, density=density, n_modes=n_modes, method=method
            )
            for i, f in zip(indices, factors)
        ]


def _quantile(x: np.ndarray, q: float) -> float | None:
    """The q-quantile of ``x`` (no interpolation: a sample value); None when it is beyond the
    speed range (inf)."""
    v = float(np.quantile(x, q, method="inverted_cdf"))
    return v if math.isfinite(v) else None


def _event_stats(x: np.ndarray, envelope: float) -> dict[str, Any]:
    """Statistics of an event speed over the samples (NaN: the event is not in the range)."""
    inside = np.isfinite(x)
    beyond = np.where(inside, x, np.inf)
    n = x.size
    p_env = float(np.mean(beyond <= envelope))
    fin = x[inside]
    return {
        "samples_in_range": int(inside.sum()),
        "mean": float(fin.mean()) if fin.size else None,
        "std": float(fin.std(ddof=1)) if fin.size > 1 else None,
        "min": float(fin.min()) if fin.size else None,
        "p1": _quantile(beyond, 0.01),
        "p5": _quantile(beyond, 0.05),
        "p50": _quantile(beyond, 0.50),
        "probability_in_envelope": p_env,
        "probability_in_envelope_std": math.sqrt(p_env * (1 - p_env) / n),
    }


def summarize(results: Sequence[SampleResult], envelope: float) -> dict[str, Any]:
    """Distribution of each mode's flutter speed and of the divergence speed (JSON-ready).

    ``mean``/``std``/``min`` are over the samples where the event is inside the speed range;
    the percentiles ``p1``/``p5``/``p50`` over all samples, an event beyond the range counting
    as above it (null: the percentile is beyond the range); probabilities are fractions of the
    samples with the event at or below ``envelope`` (binomial standard error alongside).
    """
    ok = [r for r in results if r.error is None]
    if not ok:
        raise ConfigError(
            f"the predictor failed on every sample: {results[0].error if results else 'no samples'}"
        )
    flutter = np.array([r.flutter for r in ok])  # (n, n_modes)
    div = np.array([r.divergence for r in ok])
    modes = []
    for j in range(flutter.shape[1]):
        modes.append({"mode": j + 1, **_event_stats(flutter[:, j], envelope)})
    first = np.fmin.reduce(np.column_stack([flutter, div]), axis=1)
    any_flutter = np.fmin.reduce(flutter, axis=1)
    n = len(ok)
    p_f = float(np.mean(np.where(np.isfinite(any_flutter), any_flutter, np.inf) <= envelope))
    p_i = float(np.mean(np.where(np.isfinite(first), first, np.inf) <= envelope))
    return {
        "samples": len(results),
        "failed": len(results) - n,
        "errors": sorted({r.error for r in results if r.error is not None}),
        "envelope": envelope,
        "modes": modes,
        "divergence": _event_stats(div, envelope),
        "probability_flutter_in_envelope": p_f,
        "probability_flutter_in_envelope_std": math.sqrt(p_f * (1 - p_f) / n),
        "probability_instability_in_envelope": p_i,
        "lowest_flutter": _event_stats(any_flutter, envelope),
    }
