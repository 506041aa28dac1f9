"""Model file (JSON) -> validated, immutable model.

Every problem is reported as a :class:`~flutterwatch.predictor.errors.ModelError` naming the field and the
constraint; nothing is guessed (units must be declared). See the README's "Model file" section.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from flutterwatch.predictor.errors import ModelError
from flutterwatch.predictor.units import Units, parse_units

ChordKind = Literal["rigid", "cambered"]
StructureKind = Literal["flexibility", "stiffness", "modal"]

JONES_ALPHA = (0.165, 0.335)  # W. P. Jones two-term Wagner approximation (paper, ref. 13)
JONES_BETA = (0.041, 0.320)


@dataclass(frozen=True, slots=True)
class Strip:
    """One aerodynamic strip (paper Table 1; Yates' corrections via ``cla``, ``xi``, ``sweep_deg``)."""

    semichord: float
    width: float
    cla: float = 2.0 * math.pi
    xi: float = 0.25
    sweep_deg: float = 0.0
    chord: ChordKind = "rigid"
    y: float | None = None

    @property
    def n_points(self) -> int:
        """Control points: 1/4 and 3/4 chord (rigid), or 1/4, 1/2, 3/4 chord (cambered)."""
        return 2 if self.chord == "rigid" else 3

    @property
    def r(self) -> float:
        """Eq. (25): r = c_la / (2 pi cos(sweep)) + 2 xi - 1/2."""
        return (
            self.cla / (2.0 * math.pi * math.cos(math.radians(self.sweep_deg))) + 2 * self.xi - 0.5
        )


@dataclass(frozen=True, slots=True)
class Reference:
    area: float
    semichord: float
    density: float


@dataclass(frozen=True, slots=True)
class Wagner:
    """Phi(s) = 1 - sum alpha_n exp(-beta_n s), Eq. (10)."""

    alpha: tuple[float, ...]
    beta: tuple[float, ...]
    name: str = ""


@dataclass(frozen=True, slots=True)
class Structure:
    """Structural data in control-point DOFs (or modes).

    ``kind`` is ``flexibility`` (SICs ``flexibility``, restrained unless ``rigid_body_modes``),
    ``stiffness`` or ``modal``. Matrices are read-only arrays.
    """

    kind: StructureKind
    mass: np.ndarray | None = None
    damping: np.ndarray | None = None
    stiffness: np.ndarray | None = None
    flexibility: np.ndarray | None = None
    rigid_body_modes: np.ndarray | None = None
    frequencies_rad_s: np.ndarray | None = None
    generalized_mass: np.ndarray | None = None
    damping_ratio: np.ndarray | None = None
    shapes: np.ndarray | None = None

    def require(self, name: str) -> np.ndarray:
        """The array ``name``, which this structure's kind must have (the loader guarantees it)."""
        value = getattr(self, name)
        if value is None:
            raise ModelError(f"structure.{name}: required for kind {self.kind!r}")
        return value


@dataclass(frozen=True, slots=True)
class FlightEnvelope:
    """Maximum equivalent airspeed (model speed unit) against altitude [m], ascending altitudes."""

    altitude_m: np.ndarray
    max_eas: np.ndarray


@dataclass(frozen=True, slots=True)
class Model:
    name: str
    units: Units
    structure: Structure
    strips: tuple[Strip, ...]
    reference: Reference
    wagner: Wagner
    published_results: dict[str, Any] | None = None
    flight_envelope: FlightEnvelope | None = None  # optional ``flight_envelope`` of the model file
    wagner_by_mach: tuple[
        tuple[float, Wagner], ...
    ] = ()  # (Mach, fit) ascending; wagner = the first

    def with_wagner_for_mach(self, mach: float) -> tuple[Model, float]:
        """This model with the Wagner fit of the tabulated Mach number nearest ``mach``, and that
        Mach number (itself, with NaN, when the model has no per-Mach tables)."""
        if not self.wagner_by_mach:
            return self, math.nan
        ms = np.array([m for m, _ in self.wagner_by_mach])
        k = int(np.argmin(np.abs(ms - mach)))
        return replace(self, wagner=self.wagner_by_mach[k][1]), float(ms[k])

    @property
    def n_points(self) -> int:
        return sum(s.n_points for s in self.strips)

    @property
    def labels(self) -> tuple[str, ...]:
        """Control-point names in DOF order: ``s<strip>_h1``, ``s<strip>_h2`` (cambered), ``s<strip>_h3``."""
        out: list[str] = []
        for j, s in enumerate(self.strips, start=1):
            names = ("h1", "h3") if s.chord == "rigid" else ("h1", "h2", "h3")
            out += [f"s{j}_{n}" for n in names]
        return tuple(out)


# ----------------------------------------------------------------------------------------------
# parsing helpers


MAX_MAGNITUDE = 1e100  # any model number beyond this (in any consistent unit set) overflows
# once multiplied with another: e.g. a mass of 1e308


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _number(raw: Any, where: str, *, positive: bool = False, finite: bool = True) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ModelError(f"{where}: must be a number, got {raw!r}")
    v = float(raw)
    if finite and not math.isfinite(v):
        raise ModelError(f"{where}: must be finite, got {raw!r}")
    if finite and abs(v) > MAX_MAGNITUDE:
        raise ModelError(
            f"{where}: |{raw!r}| exceeds {MAX_MAGNITUDE:g} (the matrices built from it "
            "would overflow)"
        )
    if positive and not v > 0:
        raise ModelError(f"{where}: must be > 0, got {raw!r}")
    return v


def _array(raw: Any, where: str, ndim: int) -> np.ndarray:
    try:
        a = np.array(raw, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(
            f"{where}: must be a numeric {ndim}-D array (ragged or non-numeric)"
        ) from None
    if a.ndim != ndim:
        raise ModelError(f"{where}: must be {ndim}-D, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ModelError(f"{where}: contains NaN or infinite values")
    if a.size and float(np.max(np.abs(a))) > MAX_MAGNITUDE:
        raise ModelError(
            f"{where}: a value of magnitude {float(np.max(np.abs(a))):.3g} exceeds "
            f"{MAX_MAGNITUDE:g} (the matrices built from it would overflow)"
        )
    return a


def _square(raw: Any, where: str, n: int, *, definite: Literal["pd", "psd", None]) -> np.ndarray:
    a = _array(raw, where, 2)
    if a.shape != (n, n):
        raise ModelError(f"{where}: must be {n}x{n} (one row per control-point DOF), got {a.shape}")
    scale = float(np.max(np.abs(a))) or 1.0
    if not np.allclose(a, a.T, rtol=1e-8, atol=1e-10 * scale):
        i, j = np.unravel_index(np.argmax(np.abs(a - a.T)), a.shape)
        raise ModelError(
            f"{where}: not symmetric (element [{i}][{j}]={a[i, j]:.6g} vs [{j}][{i}]={a[j, i]:.6g})"
        )
    a = 0.5 * (a + a.T)
    if definite is not None:
        w = np.linalg.eigvalsh(a)
        tol = 1e-10 * max(abs(w).max(), 1e-300)
        if definite == "pd" and w.min() <= tol:
            raise ModelError(f"{where}: not positive definite (smallest eigenvalue {w.min():.3g})")
        if definite == "psd" and w.min() < -1e-8 * abs(w).max():
            raise ModelError(f"{where}: indefinite (smallest eigenvalue {w.min():.3g})")
    return a


def _check_keys(
    raw: dict, where: str, allowed: set[str], required: frozenset[str] | set[str] = frozenset()
) -> None:
    unknown = set(raw) - allowed
    if unknown:
        raise ModelError(f"{where}: unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}")
    missing = set(required) - set(raw)
    if missing:
        raise ModelError(f"{where}: missing required keys {sorted(missing)}")


def _obj(raw: Any, where: str) -> dict:
    if not isinstance(raw, dict):
        raise ModelError(f"{where}: must be an object")
    return raw


# ----------------------------------------------------------------------------------------------
# sections


def _parse_strips(raw: Any) -> tuple[Strip, ...]:
    if not isinstance(raw, list) or not raw:
        raise ModelError("strips: must be a non-empty list of strip objects")
    allowed = {"semichord", "width", "cla", "xi", "sweep_deg", "chord", "y", "x_control", "name"}
    out = []
    for j, s in enumerate(raw):
        where = f"strips[{j}]"
        s = _obj(s, where)
        _check_keys(s, where, allowed, {"semichord", "width"})
        chord = s.get("chord", "rigid")
        if chord not in ("rigid", "cambered"):
            raise ModelError(f"{where}.chord: must be 'rigid' or 'cambered', got {chord!r}")
        xi = _number(s.get("xi", 0.25), f"{where}.xi")
        if not 0.0 <= xi <= 1.0:
            raise ModelError(
                f"{where}.xi: aerodynamic centre fraction of chord must be in [0, 1], got {xi}"
            )
        sweep = _number(s.get("sweep_deg", 0.0), f"{where}.sweep_deg")
        if not abs(sweep) < 80.0:
            raise ModelError(
                f"{where}.sweep_deg: |sweep| must be < 80 deg for strip theory, got {sweep}"
            )
        cla = _number(s.get("cla", 2 * math.pi), f"{where}.cla", positive=True)
        y = s.get("y")
        out.append(
            Strip(
                semichord=_number(s["semichord"], f"{where}.semichord", positive=True),
                width=_number(s["width"], f"{where}.width", positive=True),
                cla=cla,
                xi=xi,
                sweep_deg=sweep,
                chord=chord,
                y=None if y is None else _number(y, f"{where}.y"),
            )
        )
    return tuple(out)


def _parse_reference(raw: Any) -> Reference:
    raw = _obj(raw, "reference")
    _check_keys(
        raw, "reference", {"area", "semichord", "density", "note"}, {"area", "semichord", "density"}
    )
    return Reference(
        area=_number(raw["area"], "reference.area", positive=True),
        semichord=_number(raw["semichord"], "reference.semichord", positive=True),
        density=_number(raw["density"], "reference.density", positive=True),
    )


def _parse_wagner_by_mach(raw: Any) -> tuple[tuple[float, Wagner], ...]:
    """``wagner: {"by_mach": [{"mach": M, <a wagner spec: alpha/beta or fit>}, ...]}``."""
    if raw is None or "by_mach" not in raw:
        return ()
    _check_keys(raw, "wagner", {"by_mach", "name"}, {"by_mach"})
    items = raw["by_mach"]
    if not isinstance(items, list) or not items:
        raise ModelError("wagner.by_mach: must be a non-empty list of {mach, fit | alpha, beta}")
    out = []
    for i, item in enumerate(items):
        item = _obj(item, f"wagner.by_mach[{i}]")
        if "mach" not in item:
            raise ModelError(f"wagner.by_mach[{i}]: missing required keys ['mach']")
        mach = _number(item["mach"], f"wagner.by_mach[{i}].mach")
        if not 0 <= mach < 1:
            raise ModelError(
                f"wagner.by_mach[{i}].mach: must be in [0, 1) (subsonic), got {mach!r}"
            )
        spec = {k: v for k, v in item.items() if k != "mach"}
        try:
            w = _parse_wagner(spec)
        except ModelError as exc:
            raise ModelError(str(exc).replace("wagner", f"wagner.by_mach[{i}]", 1)) from None
        out.append((mach, w))
    out.sort(key=lambda x: x[0])
    if len({m for m, _ in out}) != len(out):
        raise ModelError("wagner.by_mach: Mach numbers must be distinct")
    return tuple(out)


def _parse_wagner(raw: Any) -> Wagner:
    if raw is None:
        return Wagner(JONES_ALPHA, JONES_BETA, "W. P. Jones two-term approximation")
    raw = _obj(raw, "wagner")
    if "fit" in raw:
        _check_keys(raw, "wagner", {"fit", "name"})
        from flutterwatch.predictor.aero.wagner import (
            fit_wagner,  # local: fitting is only needed here
        )

        fit = _obj(raw["fit"], "wagner.fit")
        _check_keys(fit, "wagner.fit", {"terms", "k", "C_real", "C_imag"}, {"terms"})
        terms = fit["terms"]
        if isinstance(terms, bool) or not isinstance(terms, int) or not 1 <= terms <= 8:
            raise ModelError(f"wagner.fit.terms: must be an integer in 1..8, got {terms!r}")
        table = [key in fit for key in ("k", "C_real", "C_imag")]
        if any(table) and not all(table):
            raise ModelError("wagner.fit: a tabulated C(k) needs all of k, C_real, C_imag")
        if all(table):
            k = _array(fit["k"], "wagner.fit.k", 1)
            cr = _array(fit["C_real"], "wagner.fit.C_real", 1)
            ci = _array(fit["C_imag"], "wagner.fit.C_imag", 1)
            if not (k.shape == cr.shape == ci.shape) or k.size < 2 * terms + 1:
                raise ModelError(
                    f"wagner.fit: k, C_real, C_imag must have equal lengths >= 2*terms+1 = {2 * terms + 1}"
                )
            if np.any(k <= 0):
                raise ModelError("wagner.fit.k: reduced frequencies must be > 0")
            w = fit_wagner(terms, k=k, c=cr + 1j * ci)
        else:
            w = fit_wagner(terms)
        return Wagner(w.alpha, w.beta, raw.get("name", w.name))
    _check_keys(raw, "wagner", {"alpha", "beta", "name"}, {"alpha", "beta"})
    a = _array(raw["alpha"], "wagner.alpha", 1)
    b = _array(raw["beta"], "wagner.beta", 1)
    if a.shape != b.shape or a.size == 0:
        raise ModelError(
            f"wagner: alpha and beta must be non-empty and of equal length, got {a.size} and {b.size}"
        )
    if np.any(b <= 0):
        raise ModelError("wagner.beta: exponents must be > 0 (a lag must decay)")
    if not 0 < a.sum() < 1:
        raise ModelError(
            f"wagner.alpha: sum must be in (0, 1) so that 0 < Phi(0) < 1, got {a.sum():.4g}"
        )
    return Wagner(tuple(map(float, a)), tuple(map(float, b)), str(raw.get("name", "")))


def _parse_structure(raw: Any, n: int) -> Structure:
    raw = _obj(raw, "structure")
    kind = raw.get("kind")
    common = {"kind", "dof_order", "note"}
    if kind == "flexibility":
        _check_keys(
            raw,
            "structure",
            common | {"flexibility", "mass", "damping", "rigid_body_modes"},
            {"flexibility", "mass"},
        )
        free = "rigid_body_modes" in raw
        flex = _square(
            raw["flexibility"], "structure.flexibility", n, definite="psd" if free else "pd"
        )
        mass = _square(raw["mass"], "structure.mass", n, definite="psd" if free else "pd")
        hr = None
        if free:
            hr = _array(raw["rigid_body_modes"], "structure.rigid_body_modes", 2)
            if hr.shape[0] != n or not 1 <= hr.shape[1] <= 6:
                raise ModelError(
                    f"structure.rigid_body_modes: must be {n} x n_r (1 <= n_r <= 6; columns are modes), got {hr.shape}"
                )
            if np.linalg.matrix_rank(hr) < hr.shape[1]:
                raise ModelError("structure.rigid_body_modes: columns are linearly dependent")
            mr = hr.T @ mass @ hr
            if np.linalg.eigvalsh(mr).min() <= 1e-12 * np.abs(mr).max():
                raise ModelError(
                    "structure.rigid_body_modes: rigid-body mass matrix h_R^T M h_R is singular"
                )
        damping = _damping(raw, n)
        return Structure(
            "flexibility",
            mass=_frozen(mass),
            damping=damping,
            flexibility=_frozen(flex),
            rigid_body_modes=None if hr is None else _frozen(hr),
        )
    if kind == "stiffness":
        _check_keys(
            raw, "structure", common | {"stiffness", "mass", "damping"}, {"stiffness", "mass"}
        )
        k = _square(raw["stiffness"], "structure.stiffness", n, definite="psd")
        mass = _square(raw["mass"], "structure.mass", n, definite="pd")
        return Structure(
            "stiffness", mass=_frozen(mass), damping=_damping(raw, n), stiffness=_frozen(k)
        )
    if kind == "modal":
        _check_keys(
            raw,
            "structure",
            common | {"frequencies_rad_s", "generalized_mass", "damping_ratio", "shapes"},
            {"frequencies_rad_s", "generalized_mass", "shapes"},
        )
        w = _array(raw["frequencies_rad_s"], "structure.frequencies_rad_s", 1)
        nm = w.size
        if nm == 0 or np.any(w < 0):
            raise ModelError(
                "structure.frequencies_rad_s: must be a non-empty list of values >= 0 (0 = rigid-body mode)"
            )
        m = _array(raw["generalized_mass"], "structure.generalized_mass", 1)
        if m.shape != (nm,) or np.any(m <= 0):
            raise ModelError(f"structure.generalized_mass: must be {nm} values > 0, one per mode")
        z = _array(raw.get("damping_ratio", [0.0] * nm), "structure.damping_ratio", 1)
        if z.shape != (nm,) or np.any(z < 0) or np.any(z >= 1):
            raise ModelError(f"structure.damping_ratio: must be {nm} values in [0, 1)")
        phi = _array(raw["shapes"], "structure.shapes", 2)
        if phi.shape != (n, nm):
            raise ModelError(
                f"structure.shapes: must be {n} x {nm} (rows: control points in strip order, "
                f"columns: modes), got {phi.shape}"
            )
        if np.linalg.matrix_rank(phi) < nm:
            raise ModelError(
                "structure.shapes: mode shapes are linearly dependent at the control points"
            )
        return Structure(
            "modal",
            frequencies_rad_s=_frozen(w),
            generalized_mass=_frozen(m),
            damping_ratio=_frozen(z),
            shapes=_frozen(phi),
        )
    raise ModelError(f"structure.kind: must be 'flexibility', 'stiffness' or 'modal', got {kind!r}")


def _damping(raw: dict, n: int) -> np.ndarray | None:
    if "damping" not in raw:
        return None
    return _frozen(_square(raw["damping"], "structure.damping", n, definite="psd"))


TOP_KEYS = {
    "name",
    "units",
    "structure",
    "strips",
    "reference",
    "wagner",
    "published_results",
    "source",
    "geometry_note",
    "description",
    "notes",
    "flight_envelope",
    "model_update",
}  # model_update: a record of `flutterwatch update` (not read)


def parse_envelope(raw: Any, where: str = "flight_envelope") -> FlightEnvelope:
    """``{"altitude_m": [...], "max_eas": [...]}`` (EAS in the model's speed unit) -> FlightEnvelope."""
    raw = _obj(raw, where)
    _check_keys(raw, where, {"altitude_m", "max_eas", "note"}, {"altitude_m", "max_eas"})
    h = _array(raw["altitude_m"], f"{where}.altitude_m", 1)
    v = _array(raw["max_eas"], f"{where}.max_eas", 1)
    if h.size != v.size or h.size < 2:
        raise ModelError(
            f"{where}: altitude_m and max_eas need equal lengths >= 2, got {h.size} and {v.size}"
        )
    if np.any(np.diff(h) <= 0):
        raise ModelError(f"{where}.altitude_m: must be strictly ascending")
    if np.any(v <= 0):
        raise ModelError(f"{where}.max_eas: speeds must be > 0")
    return FlightEnvelope(_frozen(h), _frozen(v))


def parse_model(raw: Any) -> Model:
    """Validate a decoded model-file object and return the immutable :class:`Model`."""
    raw = _obj(raw, "model")
    _check_keys(raw, "model", TOP_KEYS, {"units", "structure", "strips", "reference"})
    units = parse_units(raw["units"])
    strips = _parse_strips(raw["strips"])
    by_mach = _parse_wagner_by_mach(_obj(raw["wagner"], "wagner") if "wagner" in raw else None)
    n = sum(s.n_points for s in strips)
    structure = _parse_structure(raw["structure"], n)
    return Model(
        name=_text(raw.get("name", ""), "name"),
        units=units,
        structure=structure,
        strips=strips,
        reference=_parse_reference(raw["reference"]),
        wagner=by_mach[0][1] if by_mach else _parse_wagner(raw.get("wagner")),
        wagner_by_mach=by_mach,
        published_results=raw.get("published_results"),
        flight_envelope=parse_envelope(raw["flight_envelope"])
        if "flight_envelope" in raw
        else None,
    )


def load_model(path: str | Path) -> Model:
    """Read and validate a model file; every problem is a ModelError naming the field."""
    from flutterwatch.predictor.jsonfile import read_json

    raw = read_json(path, "model file", ModelError)
    try:
        return parse_model(raw)
    except (TypeError, KeyError, IndexError, AttributeError, ValueError, ArithmeticError) as exc:
        if isinstance(exc, ModelError):
            raise
        # a value of an unexpected type or shape that the field checks did not foresee
        raise ModelError(f"{path}: not a valid model file ({type(exc).__name__}: {exc})") from None


def _text(value: Any, key: str) -> str:
    """A descriptive field (name, note): a string, or a number shown as one; never NaN or inf."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ModelError(f"{key} must be a string, got {value!r}")
    return str(value)
