"""Structural forms: stiffness, flexibility (SIC, restrained or free-free), modal.

Each form is reduced to one shape used by the state space:

    Ms q'' + Cs q' + Ks q = G F,        h = Phi q

where h are the control-point deflections, F the control-point forces and q the form's
coordinates:

- stiffness: q = h, Phi = I, G = I, (Ms, Cs, Ks) = (M, C, K)            Eq. (47)
- flexibility, restrained: q = h, G = a, (Ms, Cs, Ks) = (aM, aC, I)     Eq. (57) with h_0 = 0
- flexibility, free-free: q = (h_f, a_R), Phi = [I, h_R],
  G = [a; h_R^T], Ms = G M Phi, Cs = G C Phi, Ks = diag(I, 0)           Eqs. (57-62)
- modal: q = generalized coordinates, Phi = shapes, G = Phi^T,
  (Ms, Cs, Ks) = diag(m), diag(2 zeta omega m), diag(omega^2 m)         Eq. (81)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flutterwatch.predictor.model import Model


@dataclass(frozen=True, slots=True)
class StructuralForm:
    kind: str
    phi: np.ndarray  # (n_cp, n_q)
    g: np.ndarray  # (n_q, n_cp)
    ms: np.ndarray  # (n_q, n_q)
    cs: np.ndarray
    ks: np.ndarray
    coordinate_labels: tuple[str, ...]

    @property
    def n_q(self) -> int:
        return self.phi.shape[1]


def structural_form(model: Model) -> StructuralForm:
    s = model.structure
    n = model.n_points
    labels = model.labels
    if s.kind == "stiffness":
        c = s.damping if s.damping is not None else np.zeros((n, n))
        return StructuralForm(
            "stiffness", np.eye(n), np.eye(n), s.require("mass"), c, s.require("stiffness"), labels
        )
    if s.kind == "flexibility":
        a, mass = s.require("flexibility"), s.require("mass")
        c = s.damping if s.damping is not None else np.zeros((n, n))
        if s.rigid_body_modes is None:
            return StructuralForm("flexibility", np.eye(n), a, a @ mass, a @ c, np.eye(n), labels)
        hr = s.rigid_body_modes
        nr = hr.shape[1]
        phi = np.hstack([np.eye(n), hr])
        g = np.vstack([a, hr.T])
        ks = np.zeros((n + nr, n + nr))
        ks[:n, :n] = np.eye(n)
        cs = g @ c @ phi
        cs[n:, :] = 0.0  # Eq. (59): no structural damping on the rigid-body balance
        rb = tuple(f"rigid{i + 1}" for i in range(nr))
        return StructuralForm("flexibility-free", phi, g, g @ mass @ phi, cs, ks, labels + rb)
    # modal
    w, m = s.require("frequencies_rad_s"), s.require("generalized_mass")
    phi = s.require("shapes")
    z = s.damping_ratio if s.damping_ratio is not None else np.zeros(w.size)
    labels_q = tuple(f"mode{i + 1}" for i in range(w.size))
    return StructuralForm(
        "modal", phi, phi.T, np.diag(m), np.diag(2 * z * w * m), np.diag(w**2 * m), labels_q
    )


def vibration_frequencies(model: Model) -> np.ndarray:
    """In-vacuo natural frequencies [rad/s] of the structure (no aerodynamics), ascending."""
    f = structural_form(model)
    ev = np.linalg.eigvals(np.linalg.solve(f.ms, f.ks)) if np.linalg.cond(f.ms) < 1e12 else None
    if ev is None:
        import scipy.linalg as sl

        ev = sl.eigvals(f.ks, f.ms)
        ev = ev[np.isfinite(ev)]
    return np.sort(np.sqrt(np.clip(ev.real, 0.0, None)))
