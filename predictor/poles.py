"""The one place that converts poles to frequency and damping.

Used by the predictor and the identifier alike, so that "damping" means the same thing on both
sides of the overlay.

For a continuous-time pole ``gamma`` (the paper's eigenvalue, solution ~ exp(gamma t)):

- natural frequency        ``omega_n = |gamma|``                       [rad/s]
- damped frequency         ``omega = |Im gamma|``                      [rad/s] (paper's omega, Eq. 67)
- damping ratio            ``zeta = -Re(gamma) / |gamma|``             [-]
- decay coefficient        ``gamma_s = Re(gamma) / |Im gamma|``        [-]   (Eq. 67: gamma = omega (gamma_s + i))

so that ``2 gamma_s`` is compared with the required structural damping ``g`` of the k and p-k
methods (paper, Fig. 5), and for light damping ``2 gamma_s ~ -2 zeta``.
A discrete pole ``mu`` of a model sampled every ``dt`` seconds maps to ``gamma = ln(mu) / dt``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True, slots=True)
class ModalParameters:
    """Frequency and damping of poles, arrays of one shape.

    Attributes
    ----------
    frequency_rad_s : damped frequency |Im gamma| [rad/s]
    natural_frequency_rad_s : |gamma| [rad/s]
    damping_ratio : -Re gamma / |gamma| [-]
    decay_coefficient : Re gamma / |Im gamma| [-], Eq. (67); -inf/+inf/nan for real poles
    """

    frequency_rad_s: NDArray[np.float64]
    natural_frequency_rad_s: NDArray[np.float64]
    damping_ratio: NDArray[np.float64]
    decay_coefficient: NDArray[np.float64]


def modal_parameters(poles: ArrayLike) -> ModalParameters:
    """Frequency, damping ratio and decay coefficient of continuous-time poles [rad/s].

    A pole at the origin has damping ratio 0 by convention; a real pole has
    ``decay_coefficient = sign(Re gamma) * inf`` (it does not oscillate).
    """
    g = np.asarray(poles, dtype=complex)
    wn = np.abs(g)
    wd = np.abs(g.imag)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.where(wn > 0, -g.real / np.where(wn > 0, wn, 1.0), 0.0)
        gs = np.where(wd > 0, g.real / np.where(wd > 0, wd, 1.0), np.sign(g.real) * np.inf)
    return ModalParameters(
        frequency_rad_s=np.asarray(wd, dtype=float),
        natural_frequency_rad_s=np.asarray(wn, dtype=float),
        damping_ratio=np.asarray(zeta, dtype=float),
        decay_coefficient=np.asarray(gs, dtype=float),
    )


def poles_from_modal(natural_frequency_rad_s: ArrayLike, damping_ratio: ArrayLike) -> NDArray:
    """Upper-half-plane pole ``-zeta wn + i wn sqrt(1 - zeta^2)`` for ``|zeta| < 1``."""
    wn = np.asarray(natural_frequency_rad_s, dtype=float)
    z = np.asarray(damping_ratio, dtype=float)
    if np.any(np.abs(z) >= 1):
        raise ValueError("damping_ratio must satisfy |zeta| < 1 for an oscillatory pole")
    return -z * wn + 1j * wn * np.sqrt(1.0 - z**2)


def continuous_from_discrete(mu: ArrayLike, dt: float) -> NDArray:
    """Continuous pole ``ln(mu) / dt`` of a discrete pole ``mu`` sampled every ``dt`` [s]."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    return np.log(np.asarray(mu, dtype=complex)) / dt


def discrete_from_continuous(gamma: ArrayLike, dt: float) -> NDArray:
    """Discrete pole ``exp(gamma dt)`` of a continuous pole sampled every ``dt`` [s]."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    return np.exp(np.asarray(gamma, dtype=complex) * dt)
