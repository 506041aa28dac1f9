"""Generate models/typical_section.json: a 2-DOF (plunge, pitch) typical section in SI units.

The classic binary flutter model [1, sec. 9.6]: a rigid section of semichord b on a plunge spring
and a pitch spring about the elastic axis at a_h b (aft of mid-chord), with mass ratio
mu = m / (pi rho b^2), radius of gyration r_a^2 (in b^2), static unbalance x_a (cg aft of the
elastic axis, in b) and uncoupled frequencies w_h = w_ratio w_a. Written in the control-point
DOFs of one rigid strip (1/4 and 3/4 chord, h positive down, alpha nose up):
h_cp = h + d alpha with d the point's distance aft of the elastic axis. One strip 1 m wide at
sea-level density.

These values (mu 50, x_a 0.1, w_h/w_a 0.8) make a lightly damped coalescing pair: plunge and
pitch close in on each other toward flutter (about 113 m/s EAS) with predicted damping ratios
of 1-7 % on the way, so both are identifiable from the response and the Zimmerman-Weissenburger
flutter margin's assumptions hold (tests/service/test_flutter_margin_e2e.py).

    .venv/bin/python models/make_typical_section.py     # rewrites models/typical_section.json

[1] R. L. Bisplinghoff, H. Ashley, R. L. Halfman, Aeroelasticity, Addison-Wesley, 1955.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

B, MU, R2, X_A, A_H, W_RATIO, W_A, RHO = 1.0, 50.0, 0.25, 0.1, -0.3, 0.8, 50.0, 1.225


def matrices() -> tuple[np.ndarray, np.ndarray]:
    """(mass, stiffness) in the control-point DOFs [kg], [N/m]."""
    m = MU * math.pi * RHO * B**2
    s_a, i_a = m * X_A * B, m * R2 * B**2
    ms = np.array([[m, s_a], [s_a, i_a]])
    ks = np.diag([m * (W_RATIO * W_A) ** 2, i_a * W_A**2])
    d = np.array([-0.5 * B - A_H * B, 0.5 * B - A_H * B])  # 1/4 and 3/4 chord, aft of the axis
    ti = np.linalg.inv(np.column_stack([np.ones(2), d]))
    return ti.T @ ms @ ti, ti.T @ ks @ ti


def model() -> dict:
    mass, stiffness = matrices()
    return {
        "name": "Typical section (plunge-pitch, mu 50, x_a 0.1, w_h/w_a 0.8)",
        "units": {"length": "m", "mass": "kg", "force": "N", "time": "s"},
        "source": (
            "Bisplinghoff, Ashley & Halfman (1955) sec. 9.6 binary section; values chosen "
            "for an identifiable coalescing pair (models/make_typical_section.py)"
        ),
        "structure": {
            "kind": "stiffness",
            "mass": mass.tolist(),
            "stiffness": stiffness.tolist(),
            "note": "control-point DOFs: plunge at 1/4 and 3/4 chord, positive down",
        },
        "strips": [{"semichord": B, "width": 1.0, "y": 0.5, "x_control": [0.5 * B, -0.5 * B]}],
        "reference": {"area": 2 * B, "semichord": B, "density": RHO},
        "wagner": {
            "alpha": [0.165, 0.335],
            "beta": [0.041, 0.32],
            "name": "W. P. Jones two-term approximation",
        },
    }


if __name__ == "__main__":
    out = Path(__file__).with_name("typical_section.json")
    out.write_text(json.dumps(model(), indent=1) + "\n")
    print(f"wrote {out}")
