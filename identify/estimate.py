"""The immutable value an identification produces: one physical mode with its uncertainty."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class ModalEstimate:
    """One identified mode.

    Attributes
    ----------
    frequency_hz, frequency_hz_std : damped natural frequency and its standard deviation [Hz]
    damping_ratio, damping_ratio_std : zeta = -Re(lambda)/|lambda| and its standard deviation [-]
    shape : complex mode shape at the channels, shape (n_channels,), unit norm, largest entry real
    channels : channel names, aligned with ``shape``
    predicted_mode : number of the matched predicted mode (loci ``mode``), or None if unmatched
    mac : modal assurance criterion with the matched predicted shape, or None
    quality : data-quality flags (e.g. "few_orders", "high_mpd"), empty when clean
    method : the estimator that gave it: ``"ssi-cov"`` (output-only), ``"io-lscf"``
        (input-output, ``io_lscf.py``), ``"era"`` (a free decay, ``era.py``)
    """

    frequency_hz: float
    frequency_hz_std: float
    damping_ratio: float
    damping_ratio_std: float
    shape: np.ndarray = field(repr=False)
    channels: tuple[str, ...] = ()
    predicted_mode: int | None = None
    mac: float | None = None
    quality: tuple[str, ...] = ()
    method: str = "ssi-cov"
