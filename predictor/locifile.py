"""The loci file (JSON) that the service reads: writing from :class:`Loci`, reading back.

Format (version 1; arrays aligned with ``speeds``; speeds, frequencies and densities in the
model's declared units, ``speed_m_s`` converts one speed unit to m/s; non-finite numbers, e.g. the
decay coefficient of a real pole, are written as null)::

    {"format": "flutterwatch-loci", "version": 1, "model": ..., "units": {...}, "speed_m_s": ...,
     "density": ..., "method": "transient" | "pk", "speeds": [...],
     "control_points": ["s1_h1", ...], "vibration_frequencies_rad_s": [...],
     "modes": [{"mode": 1, "frequency_rad_s": [...], "damping_ratio": [...],
                "decay_coefficient": [...], "pole_real": [...], "pole_imag": [...],
                "confidence": [...], "shape": [...], "shape_imag": [...],
                "shapes_real": [[...], ...], "shapes_imag": [[...], ...]}],
     "shape_speeds": [...],
     "flutter": [{"mode": 2, "speed": ..., "frequency_rad_s": ...}],
     "divergence": [{"speed": ..., "dynamic_pressure": ..., "root_crossing_confirmed": true}],
     "zero_frequency": [{"mode": 1, "start_speed": ..., "end_speed": ...}],
     "real_roots": [[...], ...], "refined_speeds": [...]}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from predictor.errors import ModelError
from predictor.units import Units

FORMAT = "flutterwatch-loci"
VERSION = 1
MAX_SHAPE_SPEEDS = 200  # shapes are stored at up to this many speeds (a subset of ``speeds``)


def _list(a: Any) -> list:
    return [None if (isinstance(x, float) and not math.isfinite(x)) else x for x in np.asarray(a, float).tolist()]


def loci_to_dict(loci, units: Units, extra: dict | None = None) -> dict:
    """JSON-able dict of a :class:`predictor.loci.Loci` (or p-k loci with the same fields)."""
    n_v = loci.speeds.size
    pick = np.unique(np.linspace(0, n_v - 1, min(n_v, MAX_SHAPE_SPEEDS)).round().astype(int))
    modes = []
    for j in range(loci.poles.shape[0]):
        shape = loci.shapes[j]
        modes.append({
            "mode": j + 1,
            "frequency_rad_s": _list(loci.frequency_rad_s[j]),
            "damping_ratio": _list(loci.damping_ratio[j]),
            "decay_coefficient": _list(loci.decay_coefficient[j]),
            "pole_real": _list(loci.poles[j].real),
            "pole_imag": _list(loci.poles[j].imag),
            "confidence": _list(loci.confidence[j]),
            "shape": _list(shape.real),
            "shape_imag": _list(shape.imag),
            "shapes_real": [_list(s.real) for s in loci.shapes_by_speed[j, pick]],
            "shapes_imag": [_list(s.imag) for s in loci.shapes_by_speed[j, pick]],
        })
    out = {
        "format": FORMAT,
        "version": VERSION,
        "model": loci.model_name,
        "units": units.as_dict(),
        "speed_m_s": units.speed_m_s,
        "density": loci.density,
        "method": loci.method,
        "speeds": _list(loci.speeds),
        "shape_speeds": _list(loci.speeds[pick]),
        "control_points": list(loci.labels),
        "vibration_frequencies_rad_s": _list(loci.vibration_frequencies_rad_s),
        "modes": modes,
        "flutter": [{"mode": c.mode, "speed": c.speed, "frequency_rad_s": c.frequency_rad_s} for c in loci.flutter],
        "divergence": [
            {"speed": d.speed, "dynamic_pressure": d.dynamic_pressure,
             "root_crossing_confirmed": d.root_crossing_confirmed}
            for d in loci.divergence
        ],
        "zero_frequency": [
            {"mode": z.mode, "start_speed": z.start_speed, "end_speed": z.end_speed} for z in loci.zero_frequency
        ],
        "real_roots": [_list(r) for r in loci.real_roots],
        "refined_speeds": _list(loci.refined_speeds),
    }
    if extra:
        out.update(extra)
    return out


def write_loci(path: str | Path, loci, units: Units, extra: dict | None = None) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(loci_to_dict(loci, units, extra), indent=1, allow_nan=False))
    tmp.replace(p)  # never leave a half-written loci file behind


@dataclass(frozen=True, slots=True)
class PredictedMode:
    mode: int
    frequency_rad_s: np.ndarray
    damping_ratio: np.ndarray
    shape: np.ndarray  # complex, at control_points, lowest speed
    shapes: np.ndarray | None = None  # (n_shape_speeds, n_cp) complex, at LociFile.shape_speeds

    def shape_at(self, speed: float, shape_speeds: np.ndarray | None) -> np.ndarray:
        """Complex shape at ``speed``: linear between the two nearest stored speeds after
        aligning their phase; largest entry real and 1. The lowest-speed shape without a table."""
        if self.shapes is None or shape_speeds is None or shape_speeds.size == 0:
            return self.shape
        i = int(np.clip(np.searchsorted(shape_speeds, speed), 1, max(shape_speeds.size - 1, 1)))
        if shape_speeds.size == 1:
            return self.shapes[0]
        a, b = self.shapes[i - 1], self.shapes[i]
        t = float(np.clip((speed - shape_speeds[i - 1]) / (shape_speeds[i] - shape_speeds[i - 1]), 0.0, 1.0))
        ab = np.vdot(a, b)
        b = b * (np.conj(ab) / abs(ab)) if abs(ab) > 0 else b
        h = (1 - t) * a + t * b
        k = int(np.argmax(np.abs(h)))
        return h * np.conj(h[k]) / abs(h[k]) ** 2 if abs(h[k]) > 0 else h


@dataclass(frozen=True, slots=True)
class LociFile:
    """A loci file as read back; speeds in model units, ``speed_m_s`` converts to m/s."""

    model: str
    method: str
    density: float
    speed_m_s: float
    speeds: np.ndarray
    control_points: tuple[str, ...]
    modes: tuple[PredictedMode, ...]
    flutter: tuple[dict, ...]
    divergence: tuple[dict, ...]
    raw: dict
    shape_speeds: np.ndarray | None = None

    def at_speed(self, speed: float) -> list[tuple[int, float, float, np.ndarray]]:
        """(mode, frequency [rad/s], damping ratio, shape) at ``speed`` (model units), linear in speed
        (the shape too, between the stored shape speeds: aeroelastic shapes change with speed).

        Outside the computed range a ModelError is raised (no extrapolation of predictions).
        """
        if not self.speeds[0] <= speed <= self.speeds[-1]:
            raise ModelError(
                f"speed {speed:g} outside the loci range [{self.speeds[0]:g}, {self.speeds[-1]:g}]"
            )
        return [
            (m.mode, float(np.interp(speed, self.speeds, m.frequency_rad_s)),
             float(np.interp(speed, self.speeds, m.damping_ratio)), m.shape_at(speed, self.shape_speeds))
            for m in self.modes
        ]


def _arr(raw: Any, where: str, n: int | None = None) -> np.ndarray:
    try:
        a = np.array([np.nan if x is None else x for x in raw], dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"loci file: {where} must be a list of numbers") from None
    if n is not None and a.size != n:
        raise ModelError(f"loci file: {where} has {a.size} values, expected {n} (one per speed)")
    return a


# --------------------------------------------------------------------------- validation on load
def validate_loci_document(raw: Any, path: str | Path) -> None:
    """Check a parsed loci file before it is used: format and version, the required keys, at
    least one mode, consistent shapes (one value per speed, one shape entry per control point,
    shape tables of shape_speeds x control points) and finite numbers where predictions are read
    (speeds, frequencies, damping ratios, shapes, density, speed_m_s).

    A NaN in a prediction would silence every alarm that compares against it, so it is an error
    here, naming the file, the field and the first bad index.

    Raises
    ------
    ModelError
        The first problem found.
    """
    p = str(path)
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ModelError(f"{p}: not a FlutterWatch loci file (format != {FORMAT!r})")
    if raw.get("version") != VERSION:
        raise ModelError(f"{p}: loci file version {raw.get('version')!r} not supported (expected {VERSION})")
    for key in ("speeds", "modes", "control_points", "speed_m_s", "density", "method"):
        if key not in raw:
            raise ModelError(f"{p}: loci file lacks {key!r}")
    for key in ("speed_m_s", "density"):
        v = raw[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ModelError(f"{p}: {key} = {v!r} must be a finite number > 0")
    cps = raw["control_points"]
    if not isinstance(cps, list) or not cps or not all(isinstance(c, str) and c for c in cps):
        raise ModelError(f"{p}: control_points must be a non-empty list of names")
    n_cp = len(cps)

    def finite(values: Any, where: str, n: int | None) -> int:
        if not isinstance(values, list):
            raise ModelError(f"{p}: {where} must be a list of numbers")
        if n is not None and len(values) != n:
            raise ModelError(f"{p}: {where} has {len(values)} values, expected {n}")
        for i, x in enumerate(values):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ModelError(f"{p}: {where}[{i}] = {x!r} is not a finite number")
        return len(values)

    n_v = finite(raw["speeds"], "speeds", None)
    n_s = finite(raw["shape_speeds"], "shape_speeds", None) if "shape_speeds" in raw else None
    modes = raw["modes"]
    if not isinstance(modes, list) or not modes:
        raise ModelError(f"{p}: the loci file has no modes")
    seen: set[int] = set()
    for i, m in enumerate(modes):
        where = f"modes[{i}]"
        if not isinstance(m, dict):
            raise ModelError(f"{p}: {where} must be an object")
        for key in ("mode", "frequency_rad_s", "damping_ratio", "shape"):
            if key not in m:
                raise ModelError(f"{p}: {where} lacks {key!r}")
        k = m["mode"]
        if isinstance(k, bool) or not isinstance(k, int) or k < 1 or k in seen:
            raise ModelError(f"{p}: {where}.mode = {k!r} must be a distinct integer >= 1")
        seen.add(k)
        finite(m["frequency_rad_s"], f"{where}.frequency_rad_s", n_v)
        finite(m["damping_ratio"], f"{where}.damping_ratio", n_v)
        finite(m["shape"], f"{where}.shape", n_cp)
        if "shape_imag" in m:
            finite(m["shape_imag"], f"{where}.shape_imag", n_cp)
        if "shapes_real" in m and n_s is not None:
            for key in ("shapes_real", "shapes_imag"):
                table = m.get(key)
                if not isinstance(table, list) or len(table) != n_s:
                    raise ModelError(f"{p}: {where}.{key} must be {n_s} rows (one per shape speed)")
                for j, row in enumerate(table):
                    finite(row, f"{where}.{key}[{j}]", n_cp)
    for key in ("flutter", "divergence"):
        events = raw.get(key, [])
        if not isinstance(events, list):
            raise ModelError(f"{p}: {key} must be a list")
        for i, e in enumerate(events):
            if not isinstance(e, dict) or "speed" not in e:
                raise ModelError(f"{p}: {key}[{i}] must be an object with a speed")
            finite([e["speed"]], f"{key}[{i}].speed", 1)


def read_loci(path: str | Path) -> LociFile:
    """Read and validate a loci file written by :func:`write_loci`."""
    from predictor.jsonfile import read_json

    p = Path(path)
    raw = read_json(p, "loci file", ModelError)
    validate_loci_document(raw, p)
    speeds = _arr(raw["speeds"], "speeds")
    if speeds.size < 2 or np.any(np.diff(speeds) <= 0):
        raise ModelError(f"{p}: speeds must be strictly ascending, at least two")
    cps = tuple(str(c) for c in raw["control_points"])
    shape_speeds = _arr(raw["shape_speeds"], "shape_speeds") if "shape_speeds" in raw else None
    modes = []
    for i, m in enumerate(raw["modes"]):
        where = f"modes[{i}]"
        shape = _arr(m["shape"], f"{where}.shape", len(cps)) + 1j * _arr(
            m.get("shape_imag", [0.0] * len(cps)), f"{where}.shape_imag", len(cps))
        table = None
        if "shapes_real" in m and shape_speeds is not None:
            try:
                table = np.array(m["shapes_real"], float) + 1j * np.array(m["shapes_imag"], float)
            except (TypeError, ValueError, KeyError):
                raise ModelError(f"loci file: {where}.shapes_real/shapes_imag must be numeric tables") from None
            if table.shape != (shape_speeds.size, len(cps)):
                raise ModelError(f"loci file: {where}.shapes_real must be {shape_speeds.size} x {len(cps)}")
        modes.append(PredictedMode(int(m["mode"]), _arr(m["frequency_rad_s"], f"{where}.frequency_rad_s", speeds.size),
                                   _arr(m["damping_ratio"], f"{where}.damping_ratio", speeds.size), shape, table))
    return LociFile(str(raw.get("model", "")), str(raw["method"]), float(raw["density"]),
                    float(raw["speed_m_s"]), speeds, cps, tuple(modes), tuple(raw.get("flutter", [])),
                    tuple(raw.get("divergence", [])), raw, shape_speeds)
