"""Inputs of ``flutterwatch identify`` beyond the samples: CSV layout and the recorded airspeed.

CSV files (:func:`read_csv_record`):

* the delimiter is detected from the header line: ``,``, ``;``, tab, or runs of spaces;
* the first line names the columns; a second line that is not numeric gives their units
  (``m/s^2``, ``g``, ``s``, ``ms``);
* a **time column** is recognised by its name (``t``, ``time``, ``timestamp``, ``time_s``,
  ``time [s]``, ``t_ms``, ... case-insensitive) and is not taken as a channel; its unit is
  seconds unless its name or its unit cell says ``ms``/``us``/``ns``. It must increase by
  a constant step (within 1 % of its median, what a logger's rounded time stamps give); the sample
  rate is ``1 / median step`` to 9 significant digits. ``--rate`` then is optional, and when given must agree with it
  to 0.1 %.

MCAP test points (:func:`recorded_eas_m_s`): the mean EAS of the recorded flight states of the
test point, for matching against the loci without ``--airspeed``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flutterwatch.service.errors import ConfigError, DataError

_TIME_NAME = re.compile(
    r"^(t|time|timestamp|time_?stamp|elapsed|elapsed_?time)"
    r"(\s*[\[(]?\s*(s|sec|ms|us|µs|ns)\s*[\])]?|_(s|sec|ms|us|ns))?$",
    re.I,
)
_TIME_SCALE = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
STEP_TOLERANCE = 0.01  # time steps within 1 % of the median
RATE_TOLERANCE = 1e-3  # --rate vs the time column's rate


@dataclass(frozen=True, slots=True)
class CsvRecord:
    """Samples (n_samples, n_channels) [channel units], channel names and what the file said."""

    samples: np.ndarray
    channels: tuple[str, ...]
    units: tuple[str, ...] | None
    delimiter: str
    time_column: str | None
    rate_hz: float | None  # from the time column


def _delimiter(header: str) -> str:
    for d in ("\t", ";", ","):
        if d in header:
            return d
    return " "  # whitespace


def _split(line: str, d: str) -> list[str]:
    return [c.strip() for c in (line.split() if d == " " else line.split(d))]


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def time_scale(name: str, unit: str | None) -> float | None:
    """Seconds per time-column unit if ``name`` is a time column's, else None."""
    m = _TIME_NAME.match(name.strip())
    if m is None:
        return None
    u = (unit or "").strip().strip("[]()").lower() or (m.group(3) or m.group(4) or "s").lower()
    if u not in _TIME_SCALE:
        raise DataError(f"time column {name!r}: unit {unit!r} is not one of s, ms, us, ns")
    return _TIME_SCALE[u]


def read_csv_record(path: str | Path) -> CsvRecord:
    p = Path(path)
    try:
        return _read_csv_record(p)
    except UnicodeDecodeError as exc:
        raise DataError(f"{p}: not UTF-8 text (byte offset {exc.start} of a line)") from None


def _read_csv_record(p: Path) -> CsvRecord:
    with p.open(encoding="utf-8") as f:
        header = f.readline().rstrip("\r\n")
        second = f.readline().rstrip("\r\n")
    d = _delimiter(header)
    cols = _split(header, d)
    if not header.strip() or any(not c for c in cols) or all(_is_number(c) for c in cols):
        raise DataError(f"{p}: first line must be a header of channel names, got {header[:60]!r}")
    cells = _split(second, d) if second.strip() else []
    units = None
    if cells and not all(_is_number(c) for c in cells):
        if len(cells) != len(cols):
            raise DataError(f"{p}: the units row has {len(cells)} cells for {len(cols)} columns")
        units = tuple(cells)
    try:
        x = np.loadtxt(p, delimiter=None if d == " " else d, skiprows=2 if units else 1, ndmin=2)
    except ValueError as exc:
        raise DataError(f"{p}: non-numeric data ({' '.join(str(exc).split())[:120]})") from None
    if x.shape[1] != len(cols):
        raise DataError(f"{p}: {x.shape[1]} data columns but {len(cols)} header names")
    times = [
        (j, s)
        for j, c in enumerate(cols)
        if (s := time_scale(c, units[j] if units else None)) is not None
    ]
    if len(times) > 1:
        raise DataError(f"{p}: several time columns ({', '.join(cols[j] for j, _ in times)})")
    rate = tcol = None
    if times:
        j, scale = times[0]
        tcol = cols[j]
        rate = _rate(x[:, j] * scale, p, tcol)
        keep = [k for k in range(len(cols)) if k != j]
        x, cols = x[:, keep], [cols[k] for k in keep]
        units = None if units is None else tuple(units[k] for k in keep)
        if not cols:
            raise DataError(f"{p}: only a time column, no channels")
    return CsvRecord(x.astype(float), tuple(cols), units, d, tcol, rate)


def _rate(t: np.ndarray, p: Path, name: str) -> float:
    if t.size < 3 or not np.all(np.isfinite(t)):
        raise DataError(f"{p}: time column {name!r} needs at least 3 finite values")
    dt = np.diff(t)
    step = float(np.median(dt))
    if not step > 0:
        raise DataError(f"{p}: time column {name!r} does not increase")
    worst = float(np.max(np.abs(dt - step)))
    if worst > STEP_TOLERANCE * step:
        k = int(np.argmax(np.abs(dt - step)))
        raise DataError(
            f"{p}: time column {name!r} is not uniformly sampled: step {dt[k]:g} s "
            f"after row {k + 1} vs the median {step:g} s (a gap or a jitter > 1 %)"
        )
    # 9 significant digits: a decimal time stamp's step (0.01 s) inverts to 100 Hz, not
    # 99.99999999999999 (float noise that would change the identification in the last bits)
    return float(f"{1.0 / step:.9g}")


def check_rate(given: float | None, from_time: float | None) -> float | None:
    """The rate to use: --rate, the time column's, or both when they agree."""
    if (
        given is not None
        and from_time is not None
        and not math.isclose(given, from_time, rel_tol=RATE_TOLERANCE)
    ):
        raise ConfigError(f"--rate {given:g} Hz differs from the time column's {from_time:.6g} Hz")
    return given if given is not None else from_time


def recorded_eas_m_s(path: str, test_point: str) -> float:
    """Mean EAS [m/s] of the flight states recorded for ``test_point`` in a session MCAP."""
    from flutterwatch.service import wire
    from flutterwatch.service.recording.extract import FLIGHT_SCHEMA, _topic, read_session

    reader = read_session(path)
    flight = _topic(reader.topics, FLIGHT_SCHEMA, None, "flight")
    v = (
        [
            s.airspeed_eas_m_s
            for _, s in reader.values([flight])
            if isinstance(s, wire.FlightState) and s.test_point_id == test_point
        ]
        if flight is not None
        else []
    )
    if not v:
        raise DataError(f"{path}: no flight state of test point {test_point!r}: give --airspeed")
    return float(np.mean(v))
