"""How the true aircraft departs from its model: scale factors on the structure.

:class:`TruthDeviation` (stiffness, mass, damping scales and an added modal damping ratio) and
:func:`deviate_model`, which applies them. The simulator flies a deviated model to play "the
aircraft is not the model"; model updating (:mod:`flutterwatch.predictor.update`) estimates the
same factors from measured modes. Pure numerics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from flutterwatch.predictor.errors import ConfigError
from flutterwatch.predictor.model import Model


@dataclass(frozen=True, slots=True)
class TruthDeviation:
    """How the simulated ("true") aircraft departs from the predicted one.

    Applied to the model before its state space is built: stiffness multiplied by
    ``stiffness_scale`` (a flexibility matrix divided by it), mass matrix by ``mass_scale``,
    structural damping matrix by ``damping_scale``, plus modal viscous damping of ratio
    ``added_damping_ratio`` on every in-vacuo mode.  All defaults leave the model unchanged.
    """

    stiffness_scale: float = 1.0
    mass_scale: float = 1.0
    damping_scale: float = 1.0
    added_damping_ratio: float = 0.0

    def __post_init__(self) -> None:
        for name in ("stiffness_scale", "mass_scale"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"truth.{name} must be a finite number > 0, got {v!r}")
        for name in ("damping_scale", "added_damping_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"truth.{name} must be a finite number >= 0, got {v!r}")
        if self.added_damping_ratio >= 1:
            raise ConfigError(
                f"truth.added_damping_ratio must be < 1, got {self.added_damping_ratio!r}"
            )

    @property
    def is_identity(self) -> bool:
        return self == TruthDeviation()


def deviate_model(model: Model, deviation: TruthDeviation) -> Model:
    """The model with the "truth differs from prediction" scale factors applied.

    Physical matrices are scaled (``K -> s_K K`` i.e. flexibility ``a -> a / s_K``,
    ``M -> s_M M``, ``C -> s_C C``); a modal structure keeps its generalized stiffness and
    damping consistent (``omega -> omega sqrt(s_K / s_M)``, ``m -> s_M m``,
    ``zeta -> s_C zeta / sqrt(s_K s_M)``). ``added_damping_ratio`` adds ``zeta_a`` of viscous
    damping to every in-vacuo mode (modal: ``zeta += zeta_a``; physical:
    ``C += M V diag(2 zeta_a omega_i) V^T M`` with ``V`` the mass-normalised modes); it is not
    available for a free-free flexibility structure.
    """
    if deviation.is_identity:
        return model
    s = model.structure
    sk, sm, sc, za = (
        deviation.stiffness_scale,
        deviation.mass_scale,
        deviation.damping_scale,
        deviation.added_damping_ratio,
    )
    if s.kind == "modal":
        w = _arr(s.frequencies_rad_s) * math.sqrt(sk / sm)
        z = _arr(s.damping_ratio) * sc / math.sqrt(sk * sm) + za
        if np.any(z >= 1):
            raise ConfigError(f"truth deviation makes a modal damping ratio >= 1 ({z.max():.3g})")
        new = replace(
            s,
            frequencies_rad_s=_ro(w),
            generalized_mass=_ro(_arr(s.generalized_mass) * sm),
            damping_ratio=_ro(z),
        )
        return replace(model, structure=new)
    mass = _arr(s.mass) * sm
    damping = None if s.damping is None else _arr(s.damping) * sc
    stiff: NDArray[np.float64] | None = None
    if s.kind == "stiffness":
        stiff = _arr(s.stiffness) * sk
        new = replace(s, stiffness=_ro(stiff))
    else:
        flex = _arr(s.flexibility) / sk
        if s.rigid_body_modes is None:
            stiff = np.asarray(np.linalg.inv(flex), dtype=np.float64)
        elif za > 0:
            raise ConfigError(
                "truth.added_damping_ratio is not available for a free-free flexibility structure"
            )
        new = replace(s, flexibility=_ro(flex))
    if za > 0 and stiff is not None:
        lam, v = scipy.linalg.eigh(0.5 * (stiff + stiff.T), 0.5 * (mass + mass.T))
        omega = np.sqrt(np.clip(lam, 0.0, None))
        mv = mass @ v
        add = mv @ np.diag(2.0 * za * omega) @ mv.T
        damping = add if damping is None else damping + add
    new = replace(new, mass=_ro(mass), damping=None if damping is None else _ro(damping))
    return replace(model, structure=new)


def _arr(a: NDArray[np.float64] | None) -> NDArray[np.float64]:
    if a is None:  # the model loader guarantees the fields of each structure kind
        raise ConfigError("the model structure lacks a matrix its kind requires")
    return np.asarray(a, dtype=float)


def _ro(a: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out
