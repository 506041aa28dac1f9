"""Validation of the received stream beyond the wire checks: continuity, channel sets, dropouts.

Decoding and field validation happen in the source (:mod:`flutterwatch.service.sources`: a malformed payload
never becomes a value, it is counted by kind). What a single message cannot tell is checked here,
on the sequence of accelerometer blocks one run delivers:

============================ =====================================================================
counter                      condition
============================ =====================================================================
``time_discontinuities``     same run and channels, ``t0_ns`` differs from the previous block's
                             ``end_ns`` by more than half a sample period (lost or overlapping
                             data; ``samples_missing`` adds up the holes)
``channel_set_changes``      the channel names or units differ from the previous block's
``rate_changes``             ``fs_hz`` differs from the previous block's
``publisher_restarts``       a new ``run_id`` (the sequence check's ``restart`` verdict), per stream
``dropouts[channel]``        blocks (>= ``DROPOUT_MIN_SAMPLES`` samples) in which the channel is
                             exactly constant (a dead or disconnected sensor; NaN never gets here:
                             the wire rejects non-finite samples)
============================ =====================================================================

Nothing here is fatal: every condition is counted, and :class:`AccelCheck` tells the pipeline
whether its buffers must restart (new run, channels or rate) and which channels are dropped out.
Pure: no I/O, no clock.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from flutterwatch.service import wire

#: a block shorter than this cannot tell a dead channel from a slow signal
DROPOUT_MIN_SAMPLES = 8

ResetReason = str  # "first" | "restart" | "channels" | "rate"


@dataclass(frozen=True, slots=True)
class AccelCheck:
    """What the validator found in one accelerometer block.

    Attributes
    ----------
    reset : why the pipeline's sample buffers must restart before this block, or "" (continuous)
    discontinuity_ns : ``t0_ns - expected t0`` when the block does not follow the previous one of
        the same run [ns] (> 0: a hole, < 0: an overlap), else 0
    dropped : channels constant in this block
    """

    reset: ResetReason
    discontinuity_ns: int
    dropped: tuple[str, ...]


class IngestValidator:
    """Stateful checks on the accepted stream of one pipeline (see the module table)."""

    def __init__(self) -> None:
        self._run: str | None = None
        self._channels: tuple[str, ...] | None = None
        self._units: tuple[str, ...] | None = None
        self._fs: float | None = None
        self._next_t0: int | None = None
        self.time_discontinuities = 0
        self.samples_missing = 0
        self.overlaps = 0
        self.channel_set_changes = 0
        self.rate_changes = 0
        self.publisher_restarts: Counter[str] = Counter()
        self.dropouts: Counter[str] = Counter()
        self.dropped_now: tuple[str, ...] = ()
        self.blocks = 0
        self.samples = 0
        self.flight_states = 0

    def accel(self, block: wire.AccelBlock, verdict: str = "ok") -> AccelCheck:
        """Check one delivered block (``verdict``: its sequence check, e.g. ``"restart"``)."""
        self.blocks += 1
        self.samples += block.n_samples
        reset = ""
        if verdict == "restart":
            self.publisher_restarts["accel"] += 1
        if self._run is None:
            reset = "first"
        elif block.run_id != self._run:
            reset = "restart"
        elif block.channels != self._channels or block.units != self._units:
            self.channel_set_changes += 1
            reset = "channels"
        elif block.fs_hz != self._fs:
            self.rate_changes += 1
            reset = "rate"
        disc = 0
        if not reset and self._next_t0 is not None:
            d = block.t0_ns - self._next_t0
            if abs(d) * block.fs_hz > 0.5e9:  # more than half a sample period
                disc = d
                self.time_discontinuities += 1
                if d > 0:
                    self.samples_missing += round(d * block.fs_hz * 1e-9)
                else:
                    self.overlaps += 1
        self._run, self._channels, self._units = block.run_id, block.channels, block.units
        self._fs, self._next_t0 = block.fs_hz, block.end_ns
        dropped: tuple[str, ...] = ()
        if block.n_samples >= DROPOUT_MIN_SAMPLES:
            s = block.samples
            const = np.flatnonzero(s.max(axis=0) == s.min(axis=0))
            dropped = tuple(block.channels[k] for k in const)
            for c in dropped:
                self.dropouts[c] += 1
            self.dropped_now = dropped
        return AccelCheck(reset, disc, dropped)

    def flight(self, state: wire.FlightState, verdict: str = "ok") -> None:
        """Count one delivered flight state (``verdict``: its sequence check)."""
        self.flight_states += 1
        if verdict == "restart":
            self.publisher_restarts["flight"] += 1

    def counters(self) -> dict[str, object]:
        """The counters as plain JSON data."""
        return {
            "accel_blocks": self.blocks,
            "accel_samples": self.samples,
            "flight_states": self.flight_states,
            "time_discontinuities": self.time_discontinuities,
            "samples_missing": self.samples_missing,
            "overlaps": self.overlaps,
            "channel_set_changes": self.channel_set_changes,
            "rate_changes": self.rate_changes,
            "publisher_restarts": dict(self.publisher_restarts),
            "dropouts": dict(self.dropouts),
            "dropped_channels": list(self.dropped_now),
        }
