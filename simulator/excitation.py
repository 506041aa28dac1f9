"""Exciter force signals: sine sweeps, sine dwell with cut-off, stick-rap, burst random.

Each signal is a pure function of a time array ``t`` [s] (measured from the start of the test
point) and its parameters, returning the force [force units of the model] at those instants, zero
outside its active interval.  Being pure functions of time (the random ones of a seed too), they
give the same value at an instant however the time axis is cut into blocks.

Every signal also has a frozen parameter value (:class:`SineSweep`, :class:`SineDwell`,
:class:`StickRap`, :class:`BurstRandom`) with ``force(t)``, and an :class:`Exciter` places one
signal at one or more control points with gains.

Formulas (``tau = t - start_s``, ``T`` the active duration)::

    linear sweep   A sin(2 pi (f0 tau + (f1 - f0) tau^2 / (2 T)))                       0 <= tau < T
    log sweep      A sin(2 pi f0 T / ln(f1/f0) ((f1/f0)^(tau/T) - 1))                  0 <= tau < T
    sine dwell     A sin(2 pi f tau)          0 <= tau < N / f,  N = max(1, round(f dwell_s))
    stick-rap      A sin(pi tau / width)                                               0 <= tau < width
    burst random   sum_j a cos(2 pi f_j tau_b + phi_{b,j})  in the first on_fraction of each period

The dwell is cut off after a whole number ``N`` of cycles, at a zero of the force, so that the
free decay starts without a force step (a step would excite every mode).
The burst random signal is a random-phase multisine (a band-limited random signal with a flat
amplitude spectrum): lines ``f_j`` every ``1 / on-time`` Hz inside ``[f_low_hz, f_high_hz]``, phases
``phi_{b,j}`` uniform from ``numpy.random.default_rng([seed, b])`` for burst ``b`` (a fresh
realisation in every burst), amplitudes ``a = rms sqrt(2 / n_lines)`` so that the RMS over a burst
is ``rms``; ``tau_b`` is the time since the start of burst ``b``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flutterwatch.predictor.errors import ConfigError


def _pos(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    return v


def _window(t: ArrayLike, start_s: float, duration: float) -> tuple[NDArray, NDArray]:
    tau = np.asarray(t, dtype=float) - start_s
    return tau, (tau >= 0.0) & (tau < duration)


def linear_sweep(
    t: ArrayLike,
    f0_hz: float,
    f1_hz: float,
    duration_s: float,
    amplitude: float,
    start_s: float = 0.0,
) -> NDArray[np.float64]:
    """Linear sine sweep from ``f0_hz`` to ``f1_hz`` over ``duration_s``; zero outside.

    Instantaneous frequency ``f0 + (f1 - f0) tau / T`` [Hz]; ``t`` (...,) [s] -> force (...,).
    """
    f0 = _pos("f0_hz", f0_hz)
    f1 = _pos("f1_hz", f1_hz)
    T = _pos("duration_s", duration_s)
    tau, on = _window(t, start_s, T)
    phase = 2.0 * math.pi * (f0 * tau + (f1 - f0) * tau**2 / (2.0 * T))
    return np.where(on, float(amplitude) * np.sin(phase), 0.0)


def log_sweep(
    t: ArrayLike,
    f0_hz: float,
    f1_hz: float,
    duration_s: float,
    amplitude: float,
    start_s: float = 0.0,
) -> NDArray[np.float64]:
    """Logarithmic (exponential) sine sweep: frequency ``f0 (f1/f0)^(tau/T)`` [Hz]; zero outside."""
    f0 = _pos("f0_hz", f0_hz)
    f1 = _pos("f1_hz", f1_hz)
    T = _pos("duration_s", duration_s)
    if f0 == f1:
        return linear_sweep(t, f0, f1, T, amplitude, start_s)
    k = math.log(f1 / f0)
    tau, on = _window(t, start_s, T)
    phase = 2.0 * math.pi * f0 * T / k * np.expm1(k * np.clip(tau, 0.0, T) / T)
    return np.where(on, float(amplitude) * np.sin(phase), 0.0)


def dwell_cycles(frequency_hz: float, dwell_s: float) -> int:
    """Whole number of cycles of a sine dwell: ``max(1, round(frequency_hz * dwell_s))``."""
    return max(1, round(_pos("frequency_hz", frequency_hz) * _pos("dwell_s", dwell_s)))


def sine_dwell(
    t: ArrayLike, frequency_hz: float, dwell_s: float, amplitude: float, start_s: float = 0.0
) -> NDArray[np.float64]:
    """Sine dwell then cut-off: ``A sin(2 pi f tau)`` for a whole number of cycles, then zero.

    The on-time is ``dwell_cycles(f, dwell_s) / f`` [s], within half a cycle of ``dwell_s``.
    """
    f = _pos("frequency_hz", frequency_hz)
    on_time = dwell_cycles(f, dwell_s) / f
    tau, on = _window(t, start_s, on_time)
    return np.where(on, float(amplitude) * np.sin(2.0 * math.pi * f * tau), 0.0)


def stick_rap(
    t: ArrayLike, amplitude: float, width_s: float, start_s: float = 0.0
) -> NDArray[np.float64]:
    """Stick-rap: one half-sine pulse ``A sin(pi tau / width)`` of duration ``width_s`` [s].

    Its impulse is ``2 A width / pi``; its spectrum is flat within 3 dB up to ``~0.6 / width`` Hz.
    """
    w = _pos("width_s", width_s)
    tau, on = _window(t, start_s, w)
    return np.where(on, float(amplitude) * np.sin(math.pi * tau / w), 0.0)


def burst_lines(f_low_hz: float, f_high_hz: float, on_time_s: float) -> NDArray[np.float64]:
    """Multisine line frequencies [Hz]: multiples of ``1 / on_time_s`` in ``[f_low, f_high]``."""
    lo = _pos("f_low_hz", f_low_hz)
    hi = _pos("f_high_hz", f_high_hz)
    if hi <= lo:
        raise ConfigError(f"f_high_hz must be > f_low_hz, got {f_low_hz!r} .. {f_high_hz!r}")
    df = 1.0 / _pos("on_time_s", on_time_s)
    lines = np.arange(math.ceil(lo / df - 1e-9), math.floor(hi / df + 1e-9) + 1) * df
    if lines.size == 0:
        raise ConfigError(
            f"burst random band {lo}..{hi} Hz holds no line of spacing 1/on-time = {df:g} Hz; "
            "widen the band or lengthen the burst"
        )
    return np.asarray(lines, dtype=np.float64)


def burst_random(
    t: ArrayLike,
    rms: float,
    f_low_hz: float,
    f_high_hz: float,
    period_s: float,
    on_fraction: float,
    seed: int,
    start_s: float = 0.0,
    n_bursts: int | None = None,
) -> NDArray[np.float64]:
    """Burst random: band-limited random force on for ``on_fraction`` of every ``period_s``.

    Parameters
    ----------
    t : (...,) [s]
    rms : RMS of the force while on [force]
    f_low_hz, f_high_hz : band [Hz]
    period_s : burst repetition period [s]
    on_fraction : fraction of each period the force is on, in (0, 1]
    seed : integer seed; burst ``b`` uses ``numpy.random.default_rng([seed, b])``
    start_s : start of the first burst [s]
    n_bursts : number of bursts (None: unlimited)

    Returns
    -------
    force (...,)
    """
    r = _pos("rms", rms)
    P = _pos("period_s", period_s)
    frac = float(on_fraction)
    if not (0.0 < frac <= 1.0):
        raise ConfigError(f"on_fraction must be in (0, 1], got {on_fraction!r}")
    if int(seed) != seed or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    on_time = frac * P
    lines = burst_lines(f_low_hz, f_high_hz, on_time)
    amp = r * math.sqrt(2.0 / lines.size)
    tt = np.asarray(t, dtype=float)
    tau = tt.ravel() - start_s
    out = np.zeros(tau.shape)
    b_index = np.floor(tau / P).astype(np.int64)
    tau_b = tau - b_index * P
    active = (tau >= 0.0) & (tau_b < on_time)
    if n_bursts is not None:
        active &= b_index < int(n_bursts)
    for b in np.unique(b_index[active]):
        sel = active & (b_index == b)
        phases = np.random.default_rng([int(seed), int(b)]).uniform(0.0, 2.0 * math.pi, lines.size)
        out[sel] = amp * np.cos(2.0 * math.pi * np.outer(tau_b[sel], lines) + phases).sum(axis=1)
    return out.reshape(tt.shape)


# --------------------------------------------------------------------------- parameter values


@dataclass(frozen=True, slots=True)
class SineSweep:
    """Sine sweep parameters; ``spacing`` linear or log (see :func:`linear_sweep`)."""

    f0_hz: float
    f1_hz: float
    duration_s: float
    amplitude: float
    spacing: Literal["linear", "log"] = "linear"
    start_s: float = 0.0

    def __post_init__(self) -> None:
        _pos("f0_hz", self.f0_hz), _pos("f1_hz", self.f1_hz), _pos("duration_s", self.duration_s)
        _finite("amplitude", self.amplitude), _finite("start_s", self.start_s)
        if self.spacing not in ("linear", "log"):
            raise ConfigError(f"sweep spacing must be 'linear' or 'log', got {self.spacing!r}")

    def force(self, t: ArrayLike) -> NDArray[np.float64]:
        fn = linear_sweep if self.spacing == "linear" else log_sweep
        return fn(t, self.f0_hz, self.f1_hz, self.duration_s, self.amplitude, self.start_s)


@dataclass(frozen=True, slots=True)
class SineDwell:
    """Sine dwell at ``frequency_hz`` for ~``dwell_s`` (whole cycles), then free decay."""

    frequency_hz: float
    dwell_s: float
    amplitude: float
    start_s: float = 0.0

    def __post_init__(self) -> None:
        dwell_cycles(self.frequency_hz, self.dwell_s)
        _finite("amplitude", self.amplitude), _finite("start_s", self.start_s)

    @property
    def cutoff_s(self) -> float:
        """Time of the cut-off (start of the free decay) from the test-point start [s]."""
        return self.start_s + dwell_cycles(self.frequency_hz, self.dwell_s) / self.frequency_hz

    def force(self, t: ArrayLike) -> NDArray[np.float64]:
        return sine_dwell(t, self.frequency_hz, self.dwell_s, self.amplitude, self.start_s)


@dataclass(frozen=True, slots=True)
class StickRap:
    """Half-sine impulse of peak ``amplitude`` and duration ``width_s``."""

    amplitude: float
    width_s: float
    start_s: float = 0.0

    def __post_init__(self) -> None:
        _pos("width_s", self.width_s), _finite("amplitude", self.amplitude)
        _finite("start_s", self.start_s)

    def force(self, t: ArrayLike) -> NDArray[np.float64]:
        return stick_rap(t, self.amplitude, self.width_s, self.start_s)


@dataclass(frozen=True, slots=True)
class BurstRandom:
    """Burst random parameters (see :func:`burst_random`)."""

    rms: float
    f_low_hz: float
    f_high_hz: float
    period_s: float
    on_fraction: float = 0.5
    seed: int = 0
    start_s: float = 0.0
    n_bursts: int | None = None

    def __post_init__(self) -> None:
        _pos("rms", self.rms), _finite("start_s", self.start_s)
        if not (0.0 < float(self.on_fraction) <= 1.0):
            raise ConfigError(f"on_fraction must be in (0, 1], got {self.on_fraction!r}")
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.n_bursts is not None and (int(self.n_bursts) != self.n_bursts or self.n_bursts < 1):
            raise ConfigError(f"n_bursts must be an integer >= 1 or None, got {self.n_bursts!r}")
        burst_lines(
            self.f_low_hz, self.f_high_hz, _pos("period_s", self.period_s) * self.on_fraction
        )

    def force(self, t: ArrayLike) -> NDArray[np.float64]:
        return burst_random(
            t,
            self.rms,
            self.f_low_hz,
            self.f_high_hz,
            self.period_s,
            self.on_fraction,
            self.seed,
            self.start_s,
            self.n_bursts,
        )


Signal = SineSweep | SineDwell | StickRap | BurstRandom


@dataclass(frozen=True, slots=True)
class Exciter:
    """One signal applied at control points ``at`` (labels) with ``gains`` (default all 1).

    The force at control point ``at[i]`` is ``gains[i] * signal.force(t)``, positive down (the
    deflection direction of the state space).
    """

    signal: Signal
    at: tuple[str, ...]
    gains: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.at:
            raise ConfigError("an exciter needs at least one control point in 'at'")
        if self.gains and len(self.gains) != len(self.at):
            raise ConfigError(
                f"exciter gains must match 'at': {len(self.gains)} gains for {len(self.at)} points"
            )
        for g in self.gains:
            _finite("exciter gain", g)

    def weights(self) -> tuple[float, ...]:
        return tuple(float(g) for g in self.gains) if self.gains else (1.0,) * len(self.at)


def force_matrix(
    exciters: tuple[Exciter, ...], labels: tuple[str, ...], t: ArrayLike
) -> NDArray[np.float64]:
    """Forces at all control points at times ``t``: (len(t), len(labels)).

    Raises ConfigError naming an exciter control point that is not among ``labels``.
    """
    tt = np.asarray(t, dtype=float).ravel()
    out = np.zeros((tt.size, len(labels)))
    index = {name: i for i, name in enumerate(labels)}
    for ex in exciters:
        sig = ex.signal.force(tt)
        for name, g in zip(ex.at, ex.weights()):
            if name not in index:
                raise ConfigError(
                    f"exciter control point {name!r} is not in the model; known: {', '.join(labels)}"
                )
            out[:, index[name]] += g * sig
    return out
