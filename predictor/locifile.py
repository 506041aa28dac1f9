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
from typing import Any, Literal

import numpy as np

from flutterwatch.predictor.errors import ModelError
from flutterwatch.predictor.units import Units

FORMAT = "flutterwatch-loci"
VERSION = 1


def _list(a: Any) -> list:
    return [
        None if (isinstance(x, float) and not math.isfinite(x)) else x
        for x in np.asarray(a, float).tolist()
    ]


def loci_to_dict(loci, units: Units, extra: dict | None = None) -> dict:
    """JSON-able dict of a :class:`flutterwatch.predictor.loci.Loci` (or p-k loci with the same fields)."""
    modes = []
    for j in range(loci.poles.shape[0]):
        shape = loci.shapes[j]
        modes.append(
            {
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
            }
        )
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
        "flutter": [
            {"mode": c.mode, "speed": c.speed, "frequency_rad_s": c.frequency_rad_s}
            for c in loci.flutter
        ],
        "divergence": [
            {
                "speed": d.speed,
                "dynamic_pressure": d.dynamic_pressure,
                "root_crossing_confirmed": d.root_crossing_confirmed,
            }
            for d in loci.divergence
        ],
        "zero_frequency": [
            {"mode": z.mode, "start_speed": z.start_speed, "end_speed": z.end_speed}
            for z in loci.zero_frequency
        ],
        "real_roots": [_list(r) for r in loci.real_roots],
        "refined_speeds": _list(loci.refined_speeds),
        "n_unconverged": loci.n_unconverged,
    }
    if extra:
        out.update(extra)
    return out


def _events(loci, factor: float) -> tuple[list[dict], list[dict]]:
    fl = [
        {
            "mode": c.mode,
            "speed": c.speed,
            "speed_eas": c.speed * factor,
            "frequency_rad_s": c.frequency_rad_s,
        }
        for c in loci.flutter
    ]
    dv = [
        {
            "speed": d.speed,
            "speed_eas": d.speed * factor,
            "dynamic_pressure": d.dynamic_pressure,
            "root_crossing_confirmed": d.root_crossing_confirmed,
        }
        for d in loci.divergence
    ]
    return fl, dv


def boundary_to_dict(boundary, units: Units, envelope: dict | None = None) -> dict:
    """The multi-density part of a loci file (merged into the top level by ``write_loci(extra=)``).

    ``boundary`` is a :class:`flutterwatch.predictor.boundary.FlutterBoundary`; ``envelope`` an optional
    flight envelope ``{"altitude_m": [...], "max_eas": [...]}`` (EAS in the model's speed unit).
    """
    sets = []
    points = []
    for pt, lo in zip(boundary.points, boundary.loci):
        fl, dv = _events(lo, pt.eas_factor)
        alt = pt.altitude_m if math.isfinite(pt.altitude_m) else None
        sets.append(
            {
                "density": pt.density,
                "altitude_m": alt,
                "speeds": _list(lo.speeds),
                "modes": [
                    {
                        "mode": j + 1,
                        "frequency_rad_s": _list(lo.frequency_rad_s[j]),
                        "damping_ratio": _list(lo.damping_ratio[j]),
                        "converged": [bool(c) for c in lo.converged[j]],
                    }
                    for j in range(lo.poles.shape[0])
                ],
                "flutter": fl,
                "divergence": dv,
                "n_unconverged": lo.n_unconverged,
            }
        )
        ff, fd = pt.first_flutter, pt.first_divergence
        points.append(
            {
                "density": pt.density,
                "altitude_m": alt,
                "flutter_mode": ff.mode if ff else None,
                "flutter_tas": ff.speed if ff else None,
                "flutter_eas": ff.speed * pt.eas_factor if ff else None,
                "flutter_frequency_rad_s": ff.frequency_rad_s if ff else None,
                "divergence_tas": fd.speed if fd else None,
                "divergence_eas": fd.speed * pt.eas_factor if fd else None,
                "wagner_mach": pt.mach if math.isfinite(pt.mach) else None,
                "flutter_mach": pt.flutter_mach if math.isfinite(pt.flutter_mach) else None,
            }
        )
    out = {
        "densities": [p.density for p in boundary.points],
        "density_unit": f"{units.mass}/{units.length}^3",
        "sea_level_density": boundary.sea_level_density,
        "loci_by_density": sets,
        "boundary": {"points": points, "margin": FLUTTER_MARGIN},
    }
    if envelope is not None:
        out["boundary"]["envelope"] = envelope
    return out


FLUTTER_MARGIN = 0.15  # 14 CFR / CS 25.629: free from flutter up to 1.15 V_D (EAS)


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
        t = float(
            np.clip(
                (speed - shape_speeds[i - 1]) / (shape_speeds[i] - shape_speeds[i - 1]), 0.0, 1.0
            )
        )
        ab = np.vdot(a, b)
        b = b * (np.conj(ab) / abs(ab)) if abs(ab) > 0 else b
        h = (1 - t) * a + t * b
        k = int(np.argmax(np.abs(h)))
        return h * np.conj(h[k]) / abs(h[k]) ** 2 if abs(h[k]) > 0 else h


@dataclass(frozen=True, slots=True)
class DensityModes:
    mode: int
    frequency_rad_s: np.ndarray
    damping_ratio: np.ndarray


@dataclass(frozen=True, slots=True)
class DensityLoci:
    """The loci at one density of a multi-density file (TAS ``speeds`` in model units)."""

    density: float
    altitude_m: float
    speeds: np.ndarray
    modes: tuple[DensityModes, ...]
    events: (
        dict  # {"flutter": (dict, ...), "divergence": (dict, ...)}, each with speed and speed_eas
    )


def _density_factor(raw: dict) -> float:
    """kg/m^3 of one model density unit, from the file's units."""
    from flutterwatch.predictor.units import LENGTH_M, MASS_KG

    u = raw.get("units", {})
    try:
        return MASS_KG[u["mass"]] / LENGTH_M[u["length"]] ** 3
    except (KeyError, TypeError):
        raise ModelError(
            "loci file: units.mass and units.length are needed to convert densities"
        ) from None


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
    by_density: tuple[DensityLoci, ...] = ()  # loci per density (multi-density files), ascending
    sea_level_density: float = math.nan  # ISA sea-level density in model units
    speed_kind: Literal["tas", "eas"] = (
        "tas"  # what ``speeds`` are (a view from at_density(eas=True))
    )

    @property
    def densities(self) -> np.ndarray:
        """The densities the file has loci for (model units, ascending); one for a single-density file."""
        return (
            np.array([d.density for d in self.by_density])
            if self.by_density
            else np.array([self.density])
        )

    def at_density(self, density: float, eas: bool = False) -> LociFile:
        """The loci at ``density`` (model units), as a single-density LociFile.

        Between two computed densities the frequency and damping of each mode are interpolated
        linearly in density at the same equivalent airspeed (the same dynamic pressure: the
        flutter EAS changes slowly with density, the TAS does not), on the EAS grid of the nearer
        set, restricted to the EAS range both sets cover; event speeds likewise. At a computed density the
        set is returned exactly; the lowest flutter (the boundary) is interpolated whichever mode
        it is in. Shapes are the top-level set's at the same EAS. Outside the
        computed densities a ModelError is raised (no extrapolation). A single-density file
        returns itself for any density (the loci at its reference density, as before).

        ``eas=True``: the view's ``speeds`` (and event speeds) are equivalent airspeeds in the
        model's speed unit (``speed_kind == "eas"``), for code that compares loci at the EAS of
        the data; otherwise true airspeeds at ``density``.
        """
        rho = float(density)
        if not self.by_density:
            return self._view_single(eas)
        if not (math.isfinite(rho) and rho > 0):
            raise ModelError(f"density {density!r} must be > 0")
        rs = self.densities
        tol = 1e-9 * rs.max()
        if rho < rs[0] - tol or rho > rs[-1] + tol:
            raise ModelError(f"density {rho:g} outside the loci densities [{rs[0]:g}, {rs[-1]:g}]")
        rho0 = self.sea_level_density
        k = int(np.argmin(np.abs(rs - rho)))
        if abs(rs[k] - rho) <= tol:
            a = b = self.by_density[k]
            t = 0.0
        else:
            i = int(np.clip(np.searchsorted(rs, rho), 1, rs.size - 1))
            a, b = self.by_density[i - 1], self.by_density[i]
            t = (rho - a.density) / (b.density - a.density)
        near = a if t < 0.5 else b
        fa, fb = math.sqrt(a.density / rho0), math.sqrt(b.density / rho0)
        e = near.speeds * math.sqrt(near.density / rho0)
        lo = max(a.speeds[0] * fa, b.speeds[0] * fb)
        hi = min(a.speeds[-1] * fa, b.speeds[-1] * fb)
        e = e[(e >= lo * (1 - 1e-12)) & (e <= hi * (1 + 1e-12))]
        if e.size < 2:
            raise ModelError(
                f"loci at densities {a.density:g} and {b.density:g} share no EAS range"
            )
        to_view = 1.0 if eas else math.sqrt(rho0 / rho)  # EAS -> the view's speeds

        def mix(xa, xb):
            return (1 - t) * np.interp(e, a.speeds * fa, xa) + t * np.interp(e, b.speeds * fb, xb)

        top = {m.mode: m for m in self.modes}
        modes = []
        for ma, mb in zip(a.modes, b.modes):
            tm = top.get(ma.mode)
            modes.append(
                PredictedMode(
                    ma.mode,
                    mix(ma.frequency_rad_s, mb.frequency_rad_s),
                    mix(ma.damping_ratio, mb.damping_ratio),
                    tm.shape if tm is not None else np.zeros(len(self.control_points), complex),
                    tm.shapes if tm is not None else None,
                )
            )
        f_top = math.sqrt(self.density / rho0)
        shape_speeds = None if self.shape_speeds is None else self.shape_speeds * f_top * to_view

        def events(key: str, ident) -> tuple[dict, ...]:
            # the lowest event is the boundary, continuous in density even where the mode that
            # flutters first changes: interpolated with the other set's lowest; the others with
            # the other set's event of the same mode, if any, else the nearer set's
            src, oth = (a, b) if t < 0.5 else (b, a)
            s_ev = sorted(src.events[key], key=lambda x: x["speed_eas"])
            o_ev = sorted(oth.events[key], key=lambda x: x["speed_eas"])
            out = []
            for n, ev in enumerate(s_ev):
                match = (
                    o_ev[0]
                    if n == 0 and o_ev
                    else next((x for x in o_ev[1:] if ident(x) == ident(ev)), None)
                )
                ev_eas = ev["speed_eas"]
                if match is not None:
                    t_src = t if src is b else 1.0 - t
                    ev_eas = t_src * ev["speed_eas"] + (1.0 - t_src) * match["speed_eas"]
                out.append({**ev, "speed": ev_eas * to_view, "speed_eas": ev_eas})
            return tuple(out)

        return LociFile(
            self.model,
            self.method,
            rho,
            self.speed_m_s,
            e * to_view,
            self.control_points,
            tuple(modes),
            events("flutter", lambda x: x.get("mode")),
            events("divergence", lambda x: 0),
            self.raw,
            shape_speeds,
            (),
            rho0,
            "eas" if eas else "tas",
        )

    def at_density_kg_m3(self, density_kg_m3: float, eas: bool = False) -> LociFile:
        """:meth:`at_density` with the density in kg/m^3 (e.g. a flight state's ``density_kg_m3``)."""
        return self.at_density(float(density_kg_m3) / _density_factor(self.raw), eas)

    def _view_single(self, eas: bool) -> LociFile:
        if not eas or self.speed_kind == "eas":
            return self
        rho0 = (
            self.sea_level_density
            if math.isfinite(self.sea_level_density)
            else (1.225 / _density_factor(self.raw))
        )
        f = math.sqrt(self.density / rho0)
        ss = None if self.shape_speeds is None else self.shape_speeds * f

        def ev(evs: tuple[dict, ...]) -> tuple[dict, ...]:
            return tuple({**x, "speed": x["speed"] * f, "speed_eas": x["speed"] * f} for x in evs)

        return LociFile(
            self.model,
            self.method,
            self.density,
            self.speed_m_s,
            self.speeds * f,
            self.control_points,
            self.modes,
            ev(self.flutter),
            ev(self.divergence),
            self.raw,
            ss,
            (),
            rho0,
            "eas",
        )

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
            (
                m.mode,
                float(np.interp(speed, self.speeds, m.frequency_rad_s)),
                float(np.interp(speed, self.speeds, m.damping_ratio)),
                m.shape_at(speed, self.shape_speeds),
            )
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
        raise ModelError(
            f"{p}: loci file version {raw.get('version')!r} not supported (expected {VERSION})"
        )
    for key in ("speeds", "modes", "control_points", "speed_m_s", "density", "method"):
        if key not in raw:
            raise ModelError(f"{p}: loci file lacks {key!r}")
    for key in ("speed_m_s", "density"):
        v = raw[key]
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float))
            or not (math.isfinite(v) and v > 0)
        ):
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
    from flutterwatch.predictor.jsonfile import read_json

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
            m.get("shape_imag", [0.0] * len(cps)), f"{where}.shape_imag", len(cps)
        )
        table = None
        if "shapes_real" in m and shape_speeds is not None:
            try:
                table = np.array(m["shapes_real"], float) + 1j * np.array(m["shapes_imag"], float)
            except (TypeError, ValueError, KeyError):
                raise ModelError(
                    f"loci file: {where}.shapes_real/shapes_imag must be numeric tables"
                ) from None
            if table.shape != (shape_speeds.size, len(cps)):
                raise ModelError(
                    f"loci file: {where}.shapes_real must be {shape_speeds.size} x {len(cps)}"
                )
        modes.append(
            PredictedMode(
                int(m["mode"]),
                _arr(m["frequency_rad_s"], f"{where}.frequency_rad_s", speeds.size),
                _arr(m["damping_ratio"], f"{where}.damping_ratio", speeds.size),
                shape,
                table,
            )
        )
    by_density = _read_by_density(raw, p) if "loci_by_density" in raw else ()
    # a single-density file needs its units only to be viewed as EAS (at_density(eas=True))
    rho0 = float(raw["sea_level_density"]) if "sea_level_density" in raw else math.nan
    return LociFile(
        str(raw.get("model", "")),
        str(raw["method"]),
        float(raw["density"]),
        float(raw["speed_m_s"]),
        speeds,
        cps,
        tuple(modes),
        tuple(raw.get("flutter", [])),
        tuple(raw.get("divergence", [])),
        raw,
        shape_speeds,
        by_density,
        rho0,
    )


def _read_by_density(raw: dict, p: Path) -> tuple[DensityLoci, ...]:
    sets = raw["loci_by_density"]
    if not isinstance(sets, list) or not sets:
        raise ModelError(f"{p}: loci_by_density must be a non-empty list")
    out = []
    rho0 = (
        float(raw["sea_level_density"])
        if "sea_level_density" in raw
        else 1.225 / _density_factor(raw)
    )
    for k, d in enumerate(sets):
        where = f"loci_by_density[{k}]"
        try:
            rho = float(d["density"])
            speeds = _arr(d["speeds"], f"{where}.speeds")
            modes = tuple(
                DensityModes(
                    int(m["mode"]),
                    _arr(m["frequency_rad_s"], f"{where}.frequency_rad_s", speeds.size),
                    _arr(m["damping_ratio"], f"{where}.damping_ratio", speeds.size),
                )
                for m in d["modes"]
            )
        except (KeyError, TypeError, ValueError):
            raise ModelError(f"{p}: {where} needs density, speeds and modes") from None
        if not rho > 0 or speeds.size < 2 or np.any(np.diff(speeds) <= 0):
            raise ModelError(f"{p}: {where}: density must be > 0 and speeds strictly ascending")
        f = math.sqrt(rho / rho0)

        def ev(items, f=f):
            return tuple({**x, "speed_eas": x.get("speed_eas", x["speed"] * f)} for x in items)

        alt = d.get("altitude_m")
        out.append(
            DensityLoci(
                rho,
                math.nan if alt is None else float(alt),
                speeds,
                modes,
                {"flutter": ev(d.get("flutter", [])), "divergence": ev(d.get("divergence", []))},
            )
        )
    out.sort(key=lambda x: x.density)
    if len({x.density for x in out}) != len(out):
        raise ModelError(f"{p}: loci_by_density has repeated densities")
    return tuple(out)
