"""The loci file (JSON) that the service reads: writing from :class:`Loci`, reading back.

Format (version 1; arrays aligned with ``speeds``; speeds, frequencies and densities in the
model's declared units, ``speed_m_s`` converts one speed unit to m/s; non-finite numbers, e.g. the
decay coefficient of a real pole, are written as null)::

    {"format": "flutterwatch-loci", "version": 1, "model": ..., "units": {...}, "speed_m_s": ...,
     "density": ..., "method": "transient" | "pk", "speeds": [...],
     "control_points": ["s1_h1", ...], "vibration_frequencies_rad_s": [...],
     "modes": [{"mode": 1, "frequency_rad_s": [...], "damping_ratio": [...],
                "decay_coefficient": [...], "pole_real": [...], "pole_imag": [...],
                "confidence": [...], "converged": [true, ...], "shape": [...], "shape_imag": [...],
                "shapes_real": [[...], ...], "shapes_imag": [[...], ...]}],
     "shape_speeds": [...],
     "flutter": [{"mode": 2, "speed": ..., "frequency_rad_s": ...}],
     "divergence": [{"speed": ..., "dynamic_pressure": ..., "root_crossing_confirmed": true}],
     "zero_frequency": [{"mode": 1, "start_speed": ..., "end_speed": ...}],
     "real_roots": [[...], ...], "refined_speeds": [...], "n_unconverged": 0}

``converged`` is false at a (mode, speed) point whose p-k iteration did not converge (the best
iterate is kept there); ``n_unconverged`` counts them (always 0 for the transient method).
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


def _list(a: Any) -> list:
    return [None if (isinstance(x, float) and not math.isfinite(x)) else x for x in np.asarray(a, float).tolist()]


def loci_to_dict(loci, units: Units, extra: dict | None = None) -> dict:
    """JSON-able dict of a :class:`predictor.loci.Loci` (or p-k loci with the same fields)."""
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
            "converged": [bool(c) for c in loci.converged[j]],
            "shape": _list(shape.real),
            "shape_imag": _list(shape.imag),
            "shapes_real": [_list(s.real) for s in loci.shapes_by_speed[j]],
            "shapes_imag": [_list(s.imag) for s in loci.shapes_by_speed[j]],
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
        "shape_speeds": _list(loci.shape_speeds),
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
        "n_unconverged": loci.n_unconverged,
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


def read_loci(path: str | Path) -> LociFile:
    """Read and validate a loci file written by :func:`write_loci`."""
    p = Path(path)
    try:
        raw = json.loads(p.read_text())
    except OSError as exc:
        raise ModelError(f"{p}: cannot read loci file ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise ModelError(f"{p}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ModelError(f"{p}: not a FlutterWatch loci file (format != {FORMAT!r})")
    if raw.get("version") != VERSION:
        raise ModelError(f"{p}: loci file version {raw.get('version')!r} not supported (expected {VERSION})")
    for key in ("speeds", "modes", "control_points", "speed_m_s", "density", "method"):
        if key not in raw:
            raise ModelError(f"{p}: loci file lacks {key!r}")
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
