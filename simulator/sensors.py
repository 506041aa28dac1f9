"""Sensor model: anti-alias filtering, decimation, additive noise, clipping, float32 output.

The aircraft is simulated at an internal rate ``oversample * fs_hz`` (exact zero-order-hold
discretisation, see :mod:`flutterwatch.simulator.simulate`).  The sensor chain then, per channel:

1. **Anti-alias filter**: a digital Butterworth low-pass of order ``antialias_order`` and cut-off
   ``antialias_cutoff * fs_hz`` (-3 dB) at the internal rate, standing in for the analog
   anti-alias filter of a data-acquisition system (minimum phase, like one; its group delay at low
   frequency is about ``order / (2 pi f_c) * 1.3`` s and is *not* compensated).  With the defaults
   (order 6, cut-off 0.4 fs, oversample 4) the gain is -0.02 dB at 0.25 fs, -11 dB at the output
   Nyquist frequency 0.5 fs and < -21 dB above 0.6 fs, the band that folds onto 0..0.4 fs.
   Content above the internal Nyquist frequency ``oversample * fs / 2`` is folded by the internal
   point sampling before the filter; it is what the exact discretisation implies and is small for
   structural responses at these rates.  ``antialias_order = 0`` disables the filter and
   ``oversample = 1`` gives plain point sampling of the continuous response (aliasing included).
2. **Decimation**: every ``oversample``-th internal sample (global index), so the output sample
   ``j`` is the filtered signal at ``t = j / fs_hz``.
3. **Noise**: Gaussian, independent per channel and sample, of standard deviation
   ``noise_percent_rms / 100`` times the channel's RMS *of the noiseless output so far*, updated
   once per call of :meth:`SensorChain.process` (the simulator calls it once per fixed internal
   chunk, so the samples do not depend on the caller's block size).
4. **Clipping** at ``+-clip`` (sensor range, channel units), then conversion to float32.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from flutterwatch.predictor.errors import ConfigError


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """Acquisition parameters.

    Attributes
    ----------
    fs_hz : output sample rate [Hz]
    oversample : internal rate / output rate, integer >= 1
    antialias_order : Butterworth order (0: no filter)
    antialias_cutoff : -3 dB cut-off as a fraction of ``fs_hz``, in (0, 0.5 * oversample)
    noise_percent_rms : additive noise std as a percentage of each channel's RMS, >= 0
    clip : symmetric sensor range [channel units], or None
    """

    fs_hz: float = 512.0
    oversample: int = 4
    antialias_order: int = 6
    antialias_cutoff: float = 0.4
    noise_percent_rms: float = 0.0
    clip: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(float(self.fs_hz)) and self.fs_hz > 0):
            raise ConfigError(f"fs_hz must be a finite number > 0, got {self.fs_hz!r}")
        if (
            isinstance(self.oversample, bool)
            or int(self.oversample) != self.oversample
            or self.oversample < 1
        ):
            raise ConfigError(f"oversample must be an integer >= 1, got {self.oversample!r}")
        if int(self.antialias_order) != self.antialias_order or not 0 <= self.antialias_order <= 20:
            raise ConfigError(
                f"antialias_order must be an integer in 0..20, got {self.antialias_order!r}"
            )
        if self.antialias_order > 0 and not 0.0 < self.antialias_cutoff < 0.5 * self.oversample:
            raise ConfigError(
                f"antialias_cutoff must be in (0, oversample/2 = {0.5 * self.oversample}) "
                f"as a fraction of fs_hz, got {self.antialias_cutoff!r}"
            )
        if not (math.isfinite(float(self.noise_percent_rms)) and self.noise_percent_rms >= 0):
            raise ConfigError(
                f"noise_percent_rms must be a finite number >= 0, got {self.noise_percent_rms!r}"
            )
        if self.clip is not None and not (math.isfinite(float(self.clip)) and self.clip > 0):
            raise ConfigError(f"clip must be a finite number > 0 or None, got {self.clip!r}")

    @property
    def internal_fs_hz(self) -> float:
        """Internal simulation rate ``oversample * fs_hz`` [Hz]."""
        return float(self.fs_hz) * int(self.oversample)

    def antialias_sos(self) -> NDArray[np.float64] | None:
        """Second-order sections of the anti-alias filter at the internal rate, or None."""
        if self.antialias_order == 0:
            return None
        wn = self.antialias_cutoff / (0.5 * self.oversample)  # fraction of internal Nyquist
        return scipy.signal.butter(int(self.antialias_order), wn, output="sos")


class SensorChain:
    """Streaming sensor chain for ``n_channels`` channels (stateful; one per simulation run).

    Parameters
    ----------
    config : SensorConfig
    n_channels : number of channels
    rng : numpy Generator for the sensor noise
    """

    def __init__(self, config: SensorConfig, n_channels: int, rng: np.random.Generator) -> None:
        self.config = config
        self.n_channels = int(n_channels)
        self._rng = rng
        self._sos = config.antialias_sos()
        self._zi = None if self._sos is None else np.zeros((self._sos.shape[0], 2, self.n_channels))
        self._phase = 0  # global internal index of the next input sample, modulo oversample
        self._sum_sq = np.zeros(self.n_channels)
        self._count = 0

    def process(self, internal: NDArray[np.float64]) -> NDArray[np.float32]:
        """Filter, decimate, add noise, clip one chunk of internal-rate samples.

        Parameters
        ----------
        internal : (m, n_channels) noiseless samples at the internal rate

        Returns
        -------
        (k, n_channels) float32 output samples (k = number of decimation instants in the chunk)
        """
        y = np.asarray(internal, dtype=float)
        if y.ndim != 2 or y.shape[1] != self.n_channels:
            raise ConfigError(
                f"sensor chain expects (m, {self.n_channels}) samples, got shape {y.shape}"
            )
        if self._sos is not None and y.shape[0]:
            y, self._zi = scipy.signal.sosfilt(self._sos, y, axis=0, zi=self._zi)
        r = int(self.config.oversample)
        first = (-self._phase) % r
        self._phase = (self._phase + y.shape[0]) % r
        out = y[first::r]
        if self.config.noise_percent_rms > 0 and out.shape[0]:
            self._sum_sq += np.sum(out**2, axis=0)
            self._count += out.shape[0]
            std = self.config.noise_percent_rms / 100.0 * np.sqrt(self._sum_sq / self._count)
            out = out + self._rng.standard_normal(out.shape) * std
        if self.config.clip is not None:
            out = np.clip(out, -self.config.clip, self.config.clip)
        return out.astype(np.float32)
