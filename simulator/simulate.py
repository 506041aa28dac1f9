"""Time response of the aeroelastic state space: exact ZOH, turbulence, exciters, schedules.

The simulated aircraft is the response system of :func:`flutterwatch.predictor.statespace.response_system`
(any value with the same fields, :class:`ResponseSystemLike`, will do)::

    x' = a x + b_gust u_gust + b_force f                                    [aircraft]
    u_gust = 1 w_g     (every strip sees the same gust: spanwise delay-free)
    x_g' = a_g x_g + b_g n,   w_g = c_g x_g                                 [gust filter]
    y = C x + D_gust u_gust + D_force f                                     [outputs]

Aircraft and gust filter form one augmented state ``z = (x, x_g)``::

    z' = F z + B f + G n,   F = [[a, b_gust 1 c_g], [0, a_g]],  B = [b_force; 0],  G = [0; b_g]

discretised exactly over ``dt`` for a force held constant over each step (zero-order hold) [1]::

    expm([[F, B], [0, 0]] dt) = [[Phi, Gamma], [0, I]]
    z_{k+1} = Phi z_k + Gamma f_k + w_k,     w_k ~ N(0, Q),  Q = int_0^dt e^{Fs} G G^T e^{F^T s} ds

with ``Q`` by Van Loan's method (:func:`flutterwatch.simulator.turbulence.discrete_noise`), so the turbulence
response is exact in distribution at the sample instants (no white-noise hold approximation), and
the output is ``y_k = C z_k + D f_k``.

Across a test-point schedule the state ``z`` is carried unchanged from one airspeed to the next
(the aircraft state has the same meaning at every speed; the gust filter's first state is the gust
velocity), and an acceleration between points is simulated as a few constant-speed steps.
:func:`simulate_schedule` yields fixed-size blocks with bounded memory; the samples do not depend
on the block size because the internal work is cut into chunks fixed by the schedule alone.

References
----------
[1] G. F. Franklin, J. D. Powell, M. L. Workman, Digital Control of Dynamic Systems, 3rd ed.,
    1998, §4.3.3 (zero-order-hold equivalent by the matrix exponential of the augmented matrix).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from fractions import Fraction
from typing import Literal, Protocol

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from flutterwatch.predictor.deviation import TruthDeviation, deviate_model
from flutterwatch.predictor.errors import ComputationError, ConfigError
from flutterwatch.predictor.model import Model
from flutterwatch.predictor.poles import ModalParameters, modal_parameters
from flutterwatch.simulator.excitation import Exciter, force_matrix
from flutterwatch.simulator.schedule import Schedule
from flutterwatch.simulator.sensors import SensorChain, SensorConfig
from flutterwatch.simulator.turbulence import (
    GustFilter,
    Turbulence,
    covariance_factor,
    discrete_noise,
)

Quantity = Literal["acceleration", "velocity", "deflection"]
_ABBR: dict[str, str] = {"acceleration": "acc", "velocity": "vel", "deflection": "disp"}


class ResponseSystemLike(Protocol):
    """The fields of :class:`flutterwatch.predictor.statespace.ResponseSystem` used here (read-only)."""

    @property
    def a(self) -> NDArray[np.float64]: ...

    @property
    def b_gust(self) -> NDArray[np.float64]: ...

    @property
    def b_force(self) -> NDArray[np.float64]: ...

    @property
    def c_disp(self) -> NDArray[np.float64]: ...

    @property
    def c_vel(self) -> NDArray[np.float64]: ...

    @property
    def c_acc(self) -> NDArray[np.float64]: ...

    @property
    def d_acc_gust(self) -> NDArray[np.float64]: ...

    @property
    def d_acc_force(self) -> NDArray[np.float64]: ...

    @property
    def labels(self) -> tuple[str, ...]: ...

    @property
    def speed(self) -> float: ...

    @property
    def density(self) -> float: ...


SystemFactory = Callable[[float, "float | None"], ResponseSystemLike]


@dataclass(frozen=True, slots=True)
class Channel:
    """An output channel: a control point (by label) and a quantity (positive down).

    ``name`` is ``"<label>.acc"``, ``"<label>.vel"`` or ``"<label>.disp"``; units are the model's
    length/time^2, length/time, length respectively.
    """

    label: str
    quantity: Quantity = "acceleration"

    def __post_init__(self) -> None:
        if self.quantity not in _ABBR:
            raise ConfigError(
                f"channel quantity must be one of {sorted(_ABBR)}, got {self.quantity!r}"
            )

    @property
    def name(self) -> str:
        return f"{self.label}.{_ABBR[self.quantity]}"


def channels(labels: Sequence[str], quantity: Quantity = "acceleration") -> tuple[Channel, ...]:
    """Channels of one quantity at control points ``labels``."""
    return tuple(Channel(lab, quantity) for lab in labels)


def parse_channel(text: str) -> Channel:
    """``"s5_h3"`` (acceleration), ``"s5_h3.acc"``, ``"s5_h3.vel"`` or ``"s5_h3.disp"``."""
    label, dot, abbr = text.rpartition(".")
    if not dot:
        return Channel(text)
    for q, a in _ABBR.items():
        if a == abbr:
            return Channel(label, q)  # type: ignore[arg-type]
    raise ConfigError(f"channel {text!r}: suffix must be .acc, .vel or .disp, got .{abbr}")


# --------------------------------------------------------------------------- discretisation


def zoh(a: NDArray[np.float64], b: NDArray[np.float64], dt: float):
    """Exact ZOH equivalent ``(phi, gamma)`` of ``x' = a x + b u`` over ``dt`` [1].

    ``expm([[a, b], [0, 0]] dt) = [[phi, gamma], [0, I]]``; a (n, n), b (n, m) -> (n, n), (n, m).
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"dt must be a finite number > 0, got {dt!r}")
    n, m = a.shape[0], b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    e = scipy.linalg.expm(big * dt)
    return e[:n, :n], e[:n, n:]


@dataclass(frozen=True, slots=True)
class Discretisation:
    """Exact discrete model of aircraft + gust filter at one flight condition.

    Attributes
    ----------
    dt : step [s]
    airspeed, density : flight condition (model units)
    phi : (N, N) state transition, N = n_aircraft + n_gust
    gamma : (N, n_cp) ZOH force input [per force]
    noise_factor : (N, r) factor S of the discrete noise covariance (S S^T = Q), or None; only
        the r eigen-directions of Q with variance > 1e-18 of the largest are kept (the others
        change no standard deviation by more than 1e-9 of the largest)
    c : (n_ch, N), d : (n_ch, n_cp) output matrices
    n_aircraft, n_gust : state partition
    labels : control-point labels (force input order)
    lift : steps per lifted step of the recursion; phi_lift = phi^lift
    """

    dt: float
    airspeed: float
    density: float
    phi: NDArray[np.float64]
    gamma: NDArray[np.float64]
    noise_factor: NDArray[np.float64] | None
    c: NDArray[np.float64]
    d: NDArray[np.float64]
    n_aircraft: int
    n_gust: int
    labels: tuple[str, ...]
    lift: int
    phi_lift: NDArray[np.float64]

    @property
    def n_states(self) -> int:
        return self.n_aircraft + self.n_gust

    @property
    def n_noise(self) -> int:
        """Number of independent standard normal draws per step (0 without turbulence)."""
        return 0 if self.noise_factor is None else int(self.noise_factor.shape[1])


def _channel_rows(system: ResponseSystemLike, chans: Sequence[Channel]) -> list[int]:
    index = {lab: i for i, lab in enumerate(system.labels)}
    rows = []
    for ch in chans:
        if ch.label not in index:
            raise ConfigError(
                f"channel {ch.name!r}: control point {ch.label!r} is not in the model; "
                f"known: {', '.join(system.labels)}"
            )
        rows.append(index[ch.label])
    return rows


def discretise(
    system: ResponseSystemLike,
    dt: float,
    chans: Sequence[Channel],
    gust_filter: GustFilter | None = None,
) -> Discretisation:
    """Exact ZOH discretisation of the aircraft (and gust filter) with outputs ``chans``."""
    a = np.asarray(system.a, dtype=float)
    n = a.shape[0]
    ncp = len(system.labels)
    rows = _channel_rows(system, chans)
    ng = 0 if gust_filter is None else gust_filter.order
    big_n = n + ng
    f = np.zeros((big_n, big_n))
    f[:n, :n] = a
    b = np.zeros((big_n, ncp))
    b[:n] = system.b_force
    # outputs: acceleration has feed-through of gust and force, the others none
    c = np.zeros((len(chans), big_n))
    d = np.zeros((len(chans), ncp))
    gust_sum = np.asarray(system.b_gust, dtype=float).sum(axis=1)  # delay-free: all strips alike
    for k, (ch, r) in enumerate(zip(chans, rows)):
        if ch.quantity == "acceleration":
            c[k, :n] = system.c_acc[r]
            d[k] = system.d_acc_force[r]
        elif ch.quantity == "velocity":
            c[k, :n] = system.c_vel[r]
        else:
            c[k, :n] = system.c_disp[r]
    noise_factor = None
    if gust_filter is not None:
        f[:n, n:] = np.outer(gust_sum, gust_filter.c)
        f[n:, n:] = gust_filter.a
        for k, (ch, r) in enumerate(zip(chans, rows)):
            if ch.quantity == "acceleration":
                c[k, n:] = np.sum(system.d_acc_gust[r]) * gust_filter.c
        g = np.zeros(big_n)
        g[n:] = gust_filter.b
        _, q = discrete_noise(f, g, dt)
        sfull = covariance_factor(q)
        var = np.sum(sfull**2, axis=0)
        noise_factor = sfull[:, var > 1e-18 * var.max()]
    phi, gamma = zoh(f, b, dt)
    lift = _lift(big_n)
    return Discretisation(
        float(dt),
        float(system.speed),
        float(system.density),
        phi,
        gamma,
        noise_factor,
        c,
        d,
        n,
        ng,
        tuple(system.labels),
        lift,
        np.linalg.matrix_power(phi, lift),
    )


def propagate(
    disc: Discretisation,
    z0: NDArray[np.float64],
    forces: NDArray[np.float64] | None,
    noise: NDArray[np.float64] | None,
    n_steps: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Run ``n_steps`` steps of the discrete model.

    Parameters
    ----------
    disc : the discrete model
    z0 : (N,) state at the first sample
    forces : (n_steps, n_cp) held forces, or None for zero
    noise : (n_steps, disc.n_noise) standard normal draws (scaled by ``disc.noise_factor``),
        or None

    Returns
    -------
    y : (n_steps, n_ch) outputs ``y_k = C z_k + D f_k``
    z_end : (N,) state after the last step
    """
    big_n = disc.n_states
    drive = np.zeros((n_steps, big_n))
    if forces is not None:
        drive += _small_products(forces, disc.gamma.T)
    if noise is not None and disc.noise_factor is not None:
        drive += _small_products(noise, disc.noise_factor.T)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging run is reported by callers
        states, z = _recursion(
            disc.phi, disc.phi_lift, disc.lift, np.asarray(z0, dtype=float), drive
        )
        y = _small_products(states, disc.c.T)
        if forces is not None:
            y += _small_products(forces, disc.d.T)
    return y, z


def _small_products(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a @ b`` computed by row blocks of at most ~_GEMM_SIZE multiply-adds each.

    Keeps every product single-threaded in OpenBLAS: on a busy machine a threaded product of this
    size is several times slower than a single-threaded one (measured: 5x on 2 shared cores).
    """
    m, k = a.shape
    rows = max(1, int(_GEMM_SIZE // max(1, k * b.shape[1])))
    if m <= rows:
        return a @ b
    out = np.empty((m, b.shape[1]))
    for i in range(0, m, rows):
        np.matmul(a[i : i + rows], b, out=out[i : i + rows])
    return out


_GEMM_SIZE = 2.0e5  # target m*n*k of the lifted products (see _lift)
CHUNK = 4096  # default internal samples per unit of work


def _lift(n_states: int, chunk: int = CHUNK) -> int:
    """Steps per lifted step for chunks of ``chunk`` steps of an ``n_states`` system.

    ``L ~ sqrt(chunk / 2)`` minimises the Python loop count chunk/L + 2L of :func:`_recursion`;
    it is raised so that each product (chunk/L, N) @ (N, N) stays below ~2e5 multiply-adds,
    where OpenBLAS runs single-threaded (a threaded product this small is slower, badly so on a
    busy machine).
    """
    return max(8, math.isqrt(chunk // 2), math.ceil(chunk * n_states * n_states / _GEMM_SIZE))


def _recursion(
    phi: NDArray[np.float64],
    phi_lift: NDArray[np.float64],
    lift: int,
    z0: NDArray[np.float64],
    drive: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """States ``z_k`` (k = 0 .. m-1) of ``z_{k+1} = phi z_k + drive_k`` and ``z_m``.

    Lifted by ``L = lift`` steps (``phi_lift = phi^L``) to keep the Python loop short: the
    states ``z_{jL}`` follow ``z_{(j+1)L} = phi^L z_{jL} + sum_i phi^(L-1-i) drive_{jL+i}``
    (a loop of m/L steps), and the states in between follow from them by L - 1 matrix products
    over all j at once.  The same recursion in a different order: it agrees with the
    step-by-step loop to rounding.  Fewer than 2 L steps run step by step.
    """
    m, big_n = drive.shape
    if m < 2 * lift:
        states = np.empty((m, big_n))
        z = z0
        for k in range(m):
            states[k] = z
            z = phi @ z + drive[k]
        return states, z
    nb = -(-m // lift)
    vb = np.zeros((nb * lift, big_n))
    vb[:m] = drive
    vb = vb.reshape(nb, lift, big_n)
    phi_t = phi.T
    # lifted drive w_j = sum_i phi^(L-1-i) v_{j,i}
    w = vb[:, 0].copy()
    for i in range(1, lift):
        w = w @ phi_t + vb[:, i]
    phi_l_t = phi_lift.T
    zb = np.empty((nb + 1, big_n))
    zb[0] = z0
    for j in range(nb):
        zb[j + 1] = zb[j] @ phi_l_t + w[j]
    states = np.empty((nb, lift, big_n))
    states[:, 0] = zb[:-1]
    for i in range(1, lift):
        states[:, i] = states[:, i - 1] @ phi_t + vb[:, i - 1]
    flat = states.reshape(nb * lift, big_n)
    r = m - (nb - 1) * lift  # steps taken in the last lifted block, 1 .. L
    z_end = zb[nb] if r == lift else flat[m]
    return flat[:m], z_end


@dataclass(frozen=True, slots=True)
class Response:
    """Point-sampled response at one flight condition (no sensor model).

    Attributes
    ----------
    t : (n,) sample times [s]
    y : (n, n_ch) outputs (model units)
    channels : channel names
    gust : (n,) gust velocity [length/time] (zeros without turbulence)
    z_end : state after the last sample
    """

    t: NDArray[np.float64]
    y: NDArray[np.float64]
    channels: tuple[str, ...]
    gust: NDArray[np.float64]
    z_end: NDArray[np.float64]


def simulate_response(
    system: ResponseSystemLike,
    chans: Sequence[Channel],
    fs_hz: float,
    n_samples: int,
    *,
    exciters: Sequence[Exciter] = (),
    turbulence: Turbulence | None = None,
    rng: np.random.Generator | None = None,
    z0: NDArray[np.float64] | None = None,
) -> Response:
    """Exact response at ``n_samples`` instants ``k / fs_hz`` to exciters and turbulence.

    ``z0`` is the initial augmented state (default: rest, with the gust filter at rest).
    Turbulence requires ``rng``.
    """
    if not (math.isfinite(fs_hz) and fs_hz > 0):
        raise ConfigError(f"fs_hz must be a finite number > 0, got {fs_hz!r}")
    if int(n_samples) != n_samples or n_samples < 1:
        raise ConfigError(f"n_samples must be an integer >= 1, got {n_samples!r}")
    n_samples = int(n_samples)
    if turbulence is not None and rng is None:
        raise ConfigError("turbulence needs a numpy Generator rng")
    gf = None if turbulence is None else turbulence.filter(system.speed)
    chans = tuple(chans)
    gust_ch = len(chans)
    disc = discretise(system, 1.0 / fs_hz, chans, gf)
    t = np.arange(n_samples) / fs_hz
    forces = force_matrix(tuple(exciters), tuple(system.labels), t) if exciters else None
    noise = None if gf is None else rng.standard_normal((n_samples, disc.n_noise))  # type: ignore[union-attr]
    z = np.zeros(disc.n_states) if z0 is None else np.asarray(z0, dtype=float)
    if z.shape != (disc.n_states,):
        raise ConfigError(f"z0 must have shape ({disc.n_states},), got {z.shape}")
    # the gust is one more output row
    c_g = np.zeros((1, disc.n_states))
    if gf is not None:
        c_g[0, disc.n_aircraft :] = gf.c
    disc_g = replace(
        disc, c=np.vstack([disc.c, c_g]), d=np.vstack([disc.d, np.zeros((1, disc.d.shape[1]))])
    )
    y, z_end = propagate(disc_g, z, forces, noise, n_samples)
    _check_finite(y, "response")
    return Response(t, y[:, :gust_ch], tuple(c.name for c in chans), y[:, gust_ch], z_end)


def _check_finite(y: NDArray[np.float64], what: str) -> None:
    if not np.all(np.isfinite(y)):
        raise ComputationError(
            f"the simulated {what} overflowed (non-finite samples): the aircraft is unstable at "
            "this flight condition (beyond flutter or divergence) and the response has diverged"
        )


# --------------------------------------------------------------------------- ground truth


@dataclass(frozen=True, slots=True)
class TestPointTruth:
    """Eigenvalues of the simulated aircraft at one test point (without gust filter or sensors).

    Attributes
    ----------
    index : test-point index; name : its name
    airspeed, density : flight condition (model units)
    eigenvalues : (n,) all eigenvalues of ``a`` [rad/s], complex
    poles : (n_osc,) oscillatory poles, Im > 0, by ascending damped frequency
    modal : ModalParameters of ``poles`` (flutterwatch.predictor.poles.modal_parameters)
    """

    __test__ = False

    index: int
    name: str
    airspeed: float
    density: float
    eigenvalues: NDArray[np.complex128]
    poles: NDArray[np.complex128]
    modal: ModalParameters


def oscillatory_poles(
    a: NDArray[np.float64],
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """``(eigenvalues, poles)``: all eigenvalues of ``a`` and the upper-half-plane oscillatory ones.

    A pole counts as oscillatory when ``Im > 1e-9 |lambda|`` (rounding of a real pole stays below).
    """
    ev = np.linalg.eigvals(np.asarray(a, dtype=float))
    up = ev[ev.imag > 1e-9 * np.maximum(np.abs(ev), 1e-300)]
    return ev, up[np.argsort(up.imag)]


def schedule_truth(system_at: SystemFactory, schedule: Schedule) -> tuple[TestPointTruth, ...]:
    """Ground truth at every test point of ``schedule``."""
    out = []
    for k, (p, name) in enumerate(zip(schedule.points, schedule.point_names())):
        sys = system_at(p.airspeed, p.density)
        ev, up = oscillatory_poles(sys.a)
        out.append(
            TestPointTruth(
                k, name, float(sys.speed), float(sys.density), ev, up, modal_parameters(up)
            )
        )
    return tuple(out)


def truth_to_dict(truth: Sequence[TestPointTruth]) -> list[dict[str, object]]:
    """JSON-able ground truth: per test point its condition and modes (ascending frequency).

    Keys: ``index, name, airspeed, density`` (model units), ``modes``: list of
    ``{frequency_rad_s, frequency_hz, natural_frequency_rad_s, damping_ratio,
    decay_coefficient, pole_re, pole_im}``, and ``real_poles`` (non-oscillatory eigenvalues).
    """
    out: list[dict[str, object]] = []
    for t in truth:
        m = t.modal
        modes = [
            {
                "frequency_rad_s": float(m.frequency_rad_s[i]),
                "frequency_hz": float(m.frequency_rad_s[i] / (2 * math.pi)),
                "natural_frequency_rad_s": float(m.natural_frequency_rad_s[i]),
                "damping_ratio": float(m.damping_ratio[i]),
                "decay_coefficient": float(m.decay_coefficient[i]),
                "pole_re": float(t.poles[i].real),
                "pole_im": float(t.poles[i].imag),
            }
            for i in range(t.poles.size)
        ]
        tol = 1e-9 * np.maximum(np.abs(t.eigenvalues), 1e-300)
        real = np.sort(t.eigenvalues[np.abs(t.eigenvalues.imag) <= tol].real)
        out.append(
            {
                "index": t.index,
                "name": t.name,
                "airspeed": t.airspeed,
                "density": t.density,
                "modes": modes,
                "real_poles": real.tolist(),
            }
        )
    return out


# --------------------------------------------------------------------------- the model side


def model_system_factory(model: Model, deviation: TruthDeviation | None = None) -> SystemFactory:
    """``(airspeed, density) -> ResponseSystem`` of ``model`` (after ``deviation``).

    The simulator's clock is in seconds, so the model's time unit must be the second.
    """
    from flutterwatch.predictor.statespace import Aeroelastic, response_system

    if model.units.time_s != 1.0:
        raise ConfigError(
            f"the simulator runs in seconds; the model's time unit is {model.units.time!r}"
        )
    m = model if deviation is None else deviate_model(model, deviation)
    ae = Aeroelastic(m)

    def system_at(airspeed: float, density: float | None = None) -> ResponseSystemLike:
        return response_system(m, airspeed, density, system=ae)

    return system_at


# --------------------------------------------------------------------------- schedule runs


@dataclass(frozen=True, slots=True)
class SimBlock:
    """A block of simulated sensor samples with the flight state of every sample.

    Attributes
    ----------
    start_index : output sample index of the first row (sample j is at ``t = j / fs_hz``)
    fs_hz : sample rate [Hz]
    channels : channel names (columns)
    samples : (n, n_ch) float32 sensor output (model units)
    airspeed : (n,) simulated airspeed [model length/time] (piecewise constant in accelerations)
    density : (n,) density [model mass/length^3]
    test_point : (n,) test-point index (during an acceleration: of the point being approached)
    steady : (n,) True at a test point, False during an acceleration
    input_channels : exciter force channels, ``"<label>.force"``: one per control point any
        exciter of the schedule acts on (model order of labels); empty without exciters
    inputs : (n, len(input_channels)) float32 exciter forces [model force units], through the
        same anti-alias filter and decimation as the sensors (no noise), or None
    """

    start_index: int
    fs_hz: float
    channels: tuple[str, ...]
    samples: NDArray[np.float32]
    airspeed: NDArray[np.float64]
    density: NDArray[np.float64]
    test_point: NDArray[np.int64]
    steady: NDArray[np.bool_]
    input_channels: tuple[str, ...] = ()
    inputs: NDArray[np.float32] | None = None

    @property
    def n_samples(self) -> int:
        return int(self.samples.shape[0])

    @property
    def start_time_s(self) -> float:
        return self.start_index / self.fs_hz

    @property
    def start_time_ns(self) -> int:
        """First-sample time in integer nanoseconds from the start of the run (exact)."""
        return round(Fraction(self.start_index * 1_000_000_000) / Fraction(self.fs_hz))


def _segment_bounds(schedule: Schedule, fs_int: float) -> list[int]:
    """Internal-sample boundaries of the segments (cumulative rounding: no drift)."""
    bounds = [0]
    t = 0.0
    for seg in schedule.segments():
        t += seg.duration_s
        bounds.append(round(t * fs_int))
    return bounds


def simulate_schedule(
    system_at: SystemFactory,
    schedule: Schedule,
    chans: Sequence[Channel],
    sensors: SensorConfig | None = None,
    *,
    seed: int = 0,
    block_size: int = 512,
    chunk_size: int = CHUNK,
    stationary_start: bool = True,
) -> Iterator[SimBlock]:
    """Simulate a whole schedule, yielding blocks of ``block_size`` output samples.

    Parameters
    ----------
    system_at : ``(airspeed, density | None) -> ResponseSystem`` (e.g. :func:`model_system_factory`)
    schedule : the test points; ``schedule.turbulence`` drives the gust
    chans : output channels
    sensors : sample rate, oversampling, anti-alias, noise, clipping (default SensorConfig())
    seed : seeds the turbulence and the sensor noise (``numpy.random.SeedSequence(seed).spawn``)
    block_size : output samples per block (the last block may be shorter); any value gives the
        same samples
    chunk_size : internal samples per unit of work (part of the definition of the sensor noise
        level, see :mod:`flutterwatch.simulator.sensors`; it does not change the noiseless samples)
    stationary_start : with turbulence, start from the stationary state distribution of the first
        test point (no start-up transient); requires the aircraft to be stable there

    Memory is bounded by ``chunk_size`` and ``block_size``, whatever the schedule's length.
    Raises ConfigError for unknown labels or a changing state size between speeds, and
    ComputationError if the response diverges (an unstable test point).
    """
    for name, v in (("block_size", block_size), ("chunk_size", chunk_size)):
        if isinstance(v, bool) or int(v) != v or v < 1:
            raise ConfigError(f"{name} must be an integer >= 1, got {v!r}")
    chans = tuple(chans)
    if not chans:
        raise ConfigError("at least one output channel is needed")
    names = tuple(c.name for c in chans)
    if len(set(names)) != len(names):
        raise ConfigError(f"duplicate output channels in {list(names)}")
    sensors = SensorConfig() if sensors is None else sensors
    fs_int = sensors.internal_fs_hz
    dt = 1.0 / fs_int
    ss_turb, ss_sensor = np.random.SeedSequence(int(seed)).spawn(2)
    rng_turb = np.random.default_rng(ss_turb)
    chain = SensorChain(sensors, len(chans), np.random.default_rng(ss_sensor))
    segments = schedule.segments()
    bounds = _segment_bounds(schedule, fs_int)
    cache: dict[tuple[float, float | None], Discretisation] = {}

    def disc_for(v: float, rho: float | None) -> Discretisation:
        key = (v, rho)
        if key not in cache:
            sys = system_at(v, rho)
            gf = None if schedule.turbulence is None else schedule.turbulence.filter(v)
            if len(cache) > 64:
                cache.clear()
            cache[key] = discretise(sys, dt, chans, gf)
        return cache[key]

    first = disc_for(segments[0].airspeed, segments[0].density)
    big_n = first.n_states
    # the exciter forces as measured (a force channel per excited control point), through the
    # sensors' filter and decimation so that they line up with the outputs sample for sample
    excited = {a for seg in segments for e in seg.exciters for a in e.at}
    in_cols = [k for k, lab in enumerate(first.labels) if lab in excited]
    in_names = tuple(f"{first.labels[k]}.force" for k in in_cols)
    force_chain = (
        None
        if not in_cols
        else SensorChain(
            replace(sensors, noise_percent_rms=0.0, clip=None),
            len(in_cols),
            np.random.default_rng(0),
        )
    )
    z = np.zeros(big_n)
    if stationary_start and first.noise_factor is not None:
        z = _stationary_draw(first, rng_turb)

    pending: list[tuple[NDArray, NDArray, NDArray, NDArray, NDArray]] = []
    n_pending = 0
    out_index = 0
    for seg, i0, i1 in zip(segments, bounds[:-1], bounds[1:]):
        disc = disc_for(seg.airspeed, seg.density)
        if disc.n_states != big_n:
            raise ConfigError(
                f"the state size changes from {big_n} to {disc.n_states} at airspeed "
                f"{seg.airspeed:g}: the state cannot be carried across test points"
            )
        for c0 in range(i0, i1, int(chunk_size)):
            m = min(int(chunk_size), i1 - c0)
            forces = None
            if seg.exciters:
                t_rel = (np.arange(c0, c0 + m) - i0) * dt
                forces = force_matrix(seg.exciters, disc.labels, t_rel)
            noise = rng_turb.standard_normal((m, disc.n_noise)) if disc.n_noise else None
            y, z = propagate(disc, z, forces, noise, m)
            _check_finite(y, f"response at airspeed {seg.airspeed:g}")
            samples = chain.process(y)
            k = samples.shape[0]
            if force_chain is not None:
                f_in = np.zeros((m, len(in_cols))) if forces is None else forces[:, in_cols]
                f_out = force_chain.process(f_in)
            else:
                f_out = np.zeros((k, 0), np.float32)
            if k:
                pending.append(
                    (
                        samples,
                        np.full(k, disc.airspeed),
                        np.full(k, disc.density),
                        np.full(k, seg.point, dtype=np.int64),
                        np.full(k, seg.steady),
                        f_out,
                    )
                )
                n_pending += k
            while n_pending >= block_size:
                block, pending, n_pending = _take(pending, n_pending, int(block_size))
                yield _block(block, out_index, sensors.fs_hz, names, in_names)
                out_index += int(block_size)
    if n_pending:
        block, pending, n_pending = _take(pending, n_pending, n_pending)
        yield _block(block, out_index, sensors.fs_hz, names, in_names)


def _stationary_draw(disc: Discretisation, rng: np.random.Generator) -> NDArray[np.float64]:
    rho = float(np.max(np.abs(np.linalg.eigvals(disc.phi))))
    if rho >= 1.0:
        raise ConfigError(
            f"stationary_start needs a stable first test point; the discrete spectral radius at "
            f"airspeed {disc.airspeed:g} is {rho:.6f} >= 1 (pass stationary_start=False)"
        )
    s = disc.noise_factor
    if s is None:
        return np.zeros(disc.n_states)
    p = scipy.linalg.solve_discrete_lyapunov(disc.phi, s @ s.T)
    return covariance_factor(p) @ rng.standard_normal(disc.n_states)


def _take(pending, n_pending, n):
    parts, rest, got = [], [], 0
    for item in pending:
        k = item[0].shape[0]
        if got >= n:
            rest.append(item)
        elif got + k <= n:
            parts.append(item)
            got += k
        else:
            cut = n - got
            parts.append(tuple(a[:cut] for a in item))
            rest.append(tuple(a[cut:] for a in item))
            got = n
    block = tuple(np.concatenate([p[j] for p in parts]) for j in range(6))
    return block, rest, n_pending - n


def _block(
    block, start: int, fs_hz: float, names: tuple[str, ...], in_names: tuple[str, ...] = ()
) -> SimBlock:
    samples, v, rho, tp, steady, forces = block
    return SimBlock(
        start,
        float(fs_hz),
        names,
        samples,
        v,
        rho,
        tp,
        steady,
        in_names,
        forces.astype(np.float32) if in_names else None,
    )
