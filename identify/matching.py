"""Assigning identified modes to predicted modes by frequency proximity and MAC.

For every (estimate, prediction) pair: the relative frequency error ``|f - f_p| / f_p`` and, when
the estimate's channels and the prediction's control points share at least two points, the MAC
between the identified shape and the predicted shape at those points [5]. A pair is admissible when
the frequency error is within ``max_frequency_error`` and the MAC (if available) at least
``min_mac``; among admissible pairs the assignment minimising
``err / max_frequency_error + (1 - MAC) / (1 - min_mac)`` (the MAC term 1 when no shape can be
compared) is found by ``scipy.optimize.linear_sum_assignment`` (each prediction used at most once).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.identify.shapes import mac
from flutterwatch.predictor.errors import ConfigError

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile

#: cost of an inadmissible pair (never chosen over an admissible one)
_FORBIDDEN = 1e9
#: channel-name suffixes of the simulator (``s1_h1.acc``) that name a quantity, not a point
_QUANTITY_SUFFIXES = (".acc", ".vel", ".disp")


@dataclass(frozen=True, slots=True)
class Prediction:
    """A predicted mode at one flight condition.

    Attributes
    ----------
    mode : the loci's mode number
    frequency_hz : predicted damped frequency [Hz]
    shape : complex shape at ``control_points``, shape (n_points,)
    control_points : names of the points of ``shape``
    damping_ratio : predicted damping ratio [-], or nan if unknown
    """

    mode: int
    frequency_hz: float
    shape: NDArray[np.complex128] = dataclasses.field(repr=False)
    control_points: tuple[str, ...]
    damping_ratio: float = float("nan")


def point_name(channel: str) -> str:
    """Control point measured by a channel: ``"s1_h1.acc"`` -> ``"s1_h1"``, else unchanged."""
    for suf in _QUANTITY_SUFFIXES:
        if channel.endswith(suf):
            return channel[: -len(suf)]
    return channel


def _pair(e: ModalEstimate, p: Prediction, channels: Sequence[str]) -> tuple[float, float | None]:
    err = abs(e.frequency_hz - p.frequency_hz) / p.frequency_hz
    index = {c: k for k, c in enumerate(p.control_points)}
    common = [(k, index[point_name(c)]) for k, c in enumerate(channels) if point_name(c) in index]
    if len(common) < 2 or len(e.shape) != len(channels):
        return err, None
    a = np.asarray(e.shape)[[k for k, _ in common]]
    b = np.asarray(p.shape)[[j for _, j in common]]
    return err, mac(a, b)


def match_modes(
    estimates: Sequence[ModalEstimate],
    predictions: Sequence[Prediction],
    channels: Sequence[str] | None = None,
    *,
    max_frequency_error: float = 0.15,
    min_mac: float = 0.5,
) -> tuple[ModalEstimate, ...]:
    """Estimates with ``predicted_mode`` and ``mac`` filled (``None`` when unmatched).

    Parameters
    ----------
    estimates : identified modes
    predictions : predicted modes at the test condition
    channels : measured channel names aligned with the estimates' shapes; default each
        estimate's own ``channels``. A channel ``"<point>.acc"`` measures control point ``<point>``.
    max_frequency_error : largest admissible relative frequency error [-]
    min_mac : smallest admissible MAC [-]

    An estimate matched on frequency alone (fewer than two common points) gets the quality flag
    ``"matched_by_frequency_only"`` and ``mac=None``.
    """
    if not (isinstance(max_frequency_error, (int, float)) and 0 < max_frequency_error < 1):
        raise ConfigError(f"max_frequency_error must be in (0, 1), got {max_frequency_error!r}")
    if not (isinstance(min_mac, (int, float)) and 0 <= min_mac < 1):
        raise ConfigError(f"min_mac must be in [0, 1), got {min_mac!r}")
    for p in predictions:
        if not (math.isfinite(p.frequency_hz) and p.frequency_hz > 0):
            raise ConfigError(
                f"predicted mode {p.mode}: frequency {p.frequency_hz!r} Hz must be > 0"
            )
    out = [dataclasses.replace(e, predicted_mode=None, mac=None) for e in estimates]
    if not estimates or not predictions:
        return tuple(out)
    cost = np.full((len(estimates), len(predictions)), _FORBIDDEN)
    macs: dict[tuple[int, int], float | None] = {}
    for i, e in enumerate(estimates):
        chans = tuple(channels) if channels is not None else e.channels
        for j, p in enumerate(predictions):
            err, m = _pair(e, p, chans)
            macs[i, j] = m
            if err <= max_frequency_error and (m is None or m >= min_mac):
                shape_term = 1.0 if m is None else (1 - m) / (1 - min_mac)
                cost[i, j] = err / max_frequency_error + shape_term
    rows, cols = linear_sum_assignment(cost)
    for i, j in zip(rows, cols):
        if cost[i, j] >= _FORBIDDEN:
            continue
        m = macs[i, j]
        quality = out[i].quality + (("matched_by_frequency_only",) if m is None else ())
        out[i] = dataclasses.replace(
            out[i], predicted_mode=predictions[j].mode, mac=m, quality=quality
        )
    return tuple(out)


def predictions_at(loci: LociFile, speed: float) -> tuple[Prediction, ...]:
    """Predictions at ``speed`` (model units) from a ``flutterwatch.predictor.locifile.LociFile``.

    Frequencies are interpolated linearly in speed (``LociFile.at_speed``) and converted from
    rad/s to Hz; outside the loci's speed range the loci file raises a ModelError.
    """
    cps = tuple(loci.control_points)  # type: ignore[attr-defined]
    out = []
    for mode, w, zeta, shape in loci.at_speed(speed):  # type: ignore[attr-defined]
        if not (math.isfinite(w) and w > 0):
            continue  # a mode that does not oscillate at this speed cannot be matched
        out.append(
            Prediction(int(mode), w / (2 * math.pi), np.asarray(shape, complex), cps, float(zeta))
        )
    return tuple(out)
