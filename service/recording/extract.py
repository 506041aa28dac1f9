"""Accelerometer record from a FlutterWatch MCAP session, for ``flutterwatch identify``.

The identify command's way into a session file (through
:func:`flutterwatch.service.recording.reader.read_session`, imported when called); the
identification core (``flutterwatch.identify``) never imports it.
:func:`concatenate` and :func:`span_of_test_point` are pure and work on wire values.

The samples of the ``AccelBlock`` messages of one topic are concatenated in ``seq`` order. The
lagged covariances of SSI-COV pair every sample with the samples ``1 .. 2i-1`` after it, so a
record with a hole in it would pair samples that are not that far apart in time and corrupt every
covariance across the hole. A record is therefore **refused** (``DataError``) when, inside the
selected span, blocks are missing (a ``seq`` gap, also what a lost MCAP chunk or an undecodable
message leaves), a block does not start where the previous one ended (more than half a sample
off), the publisher restarted (a new ``run_id``), or the sample rate, channel names or units
change; the message names what changed and where, so a continuous stretch can be chosen with
``--from/--to`` or ``--test-point`` instead. Nothing is interpolated or bridged.

Selection: a data-time span ``[start_ns, end_ns)`` of sample times, either given or the span of
one test point. A ``FlightState`` holds from its ``time_ns`` until the next one (the simulator
sends one at the first sample of every block and at every sample where the test point changes,
docs/source.md), so a test point spans from its first labelled state to the next state with
another label (or to the end of the data).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flutterwatch.service.errors import ConfigError, DataError

ACCEL_SCHEMA = "flutterwatch.v1.AccelBlock"
FLIGHT_SCHEMA = "flutterwatch.v1.FlightState"
NS = 1_000_000_000


@dataclass(frozen=True, slots=True)
class McapRecord:
    """A continuous multichannel record taken from a session.

    Attributes
    ----------
    samples : (n_samples, n_channels) float64 (exactly the recorded float32 values), wire units
    channels, units : channel names and their units (e.g. ``"s5_h3.acc"``, ``"m/s^2"``)
    fs_hz : sample rate [Hz]
    t0_ns : time of the first sample [ns]; sample ``k`` at ``t0_ns + k 1e9 / fs_hz``
    run_id : publisher run
    topic : accel topic read
    blocks : accel blocks that contributed samples
    test_point : the selected test point id, or None
    """

    samples: NDArray[np.float64] = field(repr=False)
    channels: tuple[str, ...]
    units: tuple[str, ...]
    fs_hz: float
    t0_ns: int
    run_id: str
    topic: str
    blocks: int
    test_point: str | None = None

    @property
    def end_ns(self) -> int:
        """Time just after the last sample [ns]."""
        return self.t0_ns + round(self.samples.shape[0] * NS / self.fs_hz)

    def info(self) -> dict:
        """JSON-able description (the ``source`` entry of the command's output)."""
        return {
            "format": "mcap",
            "topic": self.topic,
            "run_id": self.run_id,
            "t0_ns": self.t0_ns,
            "end_ns": self.end_ns,
            "fs_hz": self.fs_hz,
            "n_samples": int(self.samples.shape[0]),
            "blocks": self.blocks,
            "test_point": self.test_point,
            "channel_units": list(self.units),
        }


def _s(ns: int, origin: int) -> str:
    return f"{(ns - origin) / NS:.3f} s"


def concatenate(
    blocks: Iterable, start_ns: int | None = None, end_ns: int | None = None, *, topic: str = ""
) -> McapRecord:
    """The samples of ``blocks`` (``flutterwatch.service.wire.AccelBlock``) with times in ``[start, end)``.

    Blocks are ordered by ``seq``; only blocks with samples in the span are checked (a gap
    outside it does not matter). Raises DataError for a gap, a time discontinuity, a restart,
    a change of rate, channels or units (see the module docstring), or an empty selection.
    """
    allb = sorted(blocks, key=lambda b: (b.seq, b.t0_ns))
    if not allb:
        raise DataError(f"no accel blocks{f' on {topic}' if topic else ''} in the session")
    origin = min(b.t0_ns for b in allb)
    lo = -(2**63) if start_ns is None else int(start_ns)
    hi = 2**63 - 1 if end_ns is None else int(end_ns)
    sel = [b for b in allb if b.end_ns > lo and b.t0_ns < hi]
    if not sel:
        raise DataError(
            f"no accel samples between {_s(lo, origin)} and {_s(hi, origin)} "
            f"(the data spans 0 .. {_s(max(b.end_ns for b in allb), origin)})"
        )
    runs = sorted({b.run_id for b in sel})
    if len(runs) > 1:
        spans = ", ".join(
            f"{r}: {_s(min(b.t0_ns for b in sel if b.run_id == r), origin)} .. "
            f"{_s(max(b.end_ns for b in sel if b.run_id == r), origin)}"
            for r in runs
        )
        raise DataError(
            f"the selection holds accel blocks of {len(runs)} publisher runs "
            f"({spans}): a restart is a discontinuity; select one run's span "
            "with --from/--to"
        )
    first = sel[0]
    pieces = []
    prev = None
    for b in sel:
        where = f"accel block seq {b.seq} (at {_s(b.t0_ns, origin)})"
        if b.fs_hz != first.fs_hz:
            raise DataError(
                f"{where}: sample rate changes from {first.fs_hz:g} Hz to "
                f"{b.fs_hz:g} Hz; one record needs one rate"
            )
        if b.channels != first.channels:
            gone = [c for c in first.channels if c not in b.channels]
            new = [c for c in b.channels if c not in first.channels]
            what = (
                f"removed {gone}, added {new}"
                if gone or new
                else f"reordered to {list(b.channels)}"
            )
            raise DataError(
                f"{where}: channel set changes from {list(first.channels)} "
                f"({what}); one record needs one channel set"
            )
        if b.units != first.units:
            raise DataError(
                f"{where}: channel units change from {list(first.units)} to {list(b.units)}"
            )
        if prev is not None:
            if b.seq == prev.seq:
                raise DataError(f"{where}: duplicate sequence number (recorded twice)")
            if b.seq != prev.seq + 1:
                raise DataError(
                    f"{where}: sequence gap, blocks {prev.seq + 1}..{b.seq - 1} missing "
                    f"({b.seq - prev.seq - 1} blocks after {_s(prev.end_ns, origin)}): a gap "
                    "would corrupt the lagged covariances; select a continuous stretch with "
                    "--from/--to or --test-point"
                )
            step = abs(b.t0_ns - prev.end_ns)
            if step > 0.5 * NS / b.fs_hz:
                raise DataError(
                    f"{where}: starts {(b.t0_ns - prev.end_ns) / NS:+.6f} s from the end of "
                    f"block {prev.seq} (more than half a sample): a time discontinuity would "
                    "corrupt the lagged covariances"
                )
        t = b.times_ns()
        keep = (t >= lo) & (t < hi)
        pieces.append((b.samples[keep], t[keep][0] if keep.any() else None))
        prev = b
    samples = np.concatenate([p for p, _ in pieces]).astype(np.float64)
    t0 = next(t for p, t in pieces if t is not None)
    return McapRecord(
        samples,
        first.channels,
        first.units,
        float(first.fs_hz),
        int(t0),
        first.run_id,
        topic,
        len(sel),
    )


def span_of_test_point(states: Iterable, test_point_id: str) -> tuple[int, int | None]:
    """``(start_ns, end_ns)`` of test point ``test_point_id`` from ``FlightState`` values.

    ``end_ns`` is None when the test point lasts to the end of the data. Raises ConfigError if
    no state carries the id (the message lists the ids found) and DataError if it occurs in
    more than one separate stretch or flight states are missing inside it (a ``seq`` gap: its
    end could not be placed).
    """
    st = sorted(states, key=lambda s: (s.time_ns, s.seq))
    if not test_point_id:
        raise ConfigError("--test-point needs a non-empty id")
    idx = [k for k, s in enumerate(st) if s.test_point_id == test_point_id]
    if not idx:
        known = sorted({s.test_point_id for s in st if s.test_point_id})
        raise ConfigError(
            f"--test-point {test_point_id!r} is not in the session "
            f"(test points: {', '.join(known) or 'none'})"
        )
    stretches: list[list[int]] = []
    for k in idx:
        if stretches and stretches[-1][1] == k - 1:
            stretches[-1][1] = k
        else:
            stretches.append([k, k])
    origin = st[0].time_ns
    if len(stretches) > 1:
        spans = ", ".join(f"{_s(st[a].time_ns, origin)}" for a, _ in stretches)
        raise DataError(
            f"test point {test_point_id!r} occurs {len(stretches)} times (starting "
            f"at {spans}); select one with --from/--to"
        )
    a, b = stretches[0]
    # states a..b and the one after (it places the end): consecutive seq within a run
    for k in range(a + 1, min(b + 2, len(st))):
        s0, s1 = st[k - 1], st[k]
        if s1.run_id == s0.run_id and s1.seq != s0.seq + 1:
            raise DataError(
                f"flight states seq {s0.seq + 1}..{s1.seq - 1} missing inside test "
                f"point {test_point_id!r} (after {_s(s0.time_ns, origin)}): its "
                "extent is unknown"
            )
    end = st[b + 1].time_ns if b + 1 < len(st) else None
    return int(st[a].time_ns), (None if end is None else int(end))


def _topic(topics: dict[str, str], schema: str, wanted: str | None, what: str) -> str | None:
    have = sorted(t for t, s in topics.items() if s == schema)
    if wanted is not None:
        if wanted not in have:
            raise ConfigError(
                f"--topic {wanted!r} is not an {what} topic of the session "
                f"({what} topics: {have or 'none'})"
            )
        return wanted
    if len(have) > 1:
        raise ConfigError(
            f"the session has {len(have)} {what} topics {have}: choose one with --topic"
        )
    return have[0] if have else None


def read_mcap_record(
    path: str | Path,
    *,
    topic: str | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    test_point: str | None = None,
) -> McapRecord:
    """The continuous accel record of a session file (see the module docstring).

    Parameters
    ----------
    path : MCAP session (``flutterwatch simulate --mcap`` or ``flutterwatch monitor``)
    topic : accel topic, default the session's only one
    start_s, end_s : data-time span [s from the first accel sample of the session]
    test_point : a test point id (FlightState ``test_point_id``), exclusive with the span

    A damaged file is read as far as it is intact (``flutterwatch.service.recording.reader``: a ``RecordingWarning``
    says what was lost); lost blocks inside the selection are then a sequence gap (DataError).
    """
    from flutterwatch.service import wire
    from flutterwatch.service.recording.reader import read_session

    if test_point is not None and (start_s is not None or end_s is not None):
        raise ConfigError("--test-point and --from/--to are exclusive")
    for name, v in (("--from", start_s), ("--to", end_s)):
        if v is not None and not (np.isfinite(v) and v >= 0):
            raise ConfigError(f"{name} must be a finite time >= 0 [s], got {v!r}")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise ConfigError(f"--to ({end_s:g} s) must be after --from ({start_s:g} s)")
    reader = read_session(path)
    accel = _topic(reader.topics, ACCEL_SCHEMA, topic, "accel")
    if accel is None:
        raise DataError(
            f"{path}: no accel topic ({ACCEL_SCHEMA}) in the session "
            f"(topics: {sorted(reader.topics)})"
        )
    blocks = [v for _, v in reader.values([accel]) if isinstance(v, wire.AccelBlock)]
    if not blocks:
        raise DataError(f"{path}: no readable accel blocks on {accel}")
    origin = min(b.t0_ns for b in blocks)
    lo = None if start_s is None else origin + round(start_s * NS)
    hi = None if end_s is None else origin + round(end_s * NS)
    if test_point is not None:
        flight = _topic(reader.topics, FLIGHT_SCHEMA, None, "flight")
        if flight is None:
            raise DataError(f"{path}: --test-point needs flight states; the session has none")
        states: Sequence = [
            v for _, v in reader.values([flight]) if isinstance(v, wire.FlightState)
        ]
        lo, hi = span_of_test_point(states, test_point)
    rec = concatenate(blocks, lo, hi, topic=accel)
    return rec if test_point is None else replace(rec, test_point=test_point)
