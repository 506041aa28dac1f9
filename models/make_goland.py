"""Generate models/goland_wing.json: the Goland wing as a 20-strip, 8-mode modal model.

Goland (1945), "The flutter of a uniform cantilever wing", J. Appl. Mech. 12, A197-A208, with the
data as tabulated by Patil, Hodges & Cesnik (2001), AIAA J. Aircraft 38(1), Table 1 [1]:
half span 20 ft, chord 6 ft, elastic axis at 33 % chord, centre of gravity at 43 % chord, mass
0.746 slug/ft, moment of inertia about the elastic axis 1.943 slug ft^2/ft, EI = 23.65e6 lbf ft^2,
GJ = 2.39e6 lbf ft^2, sea-level density 0.002378 slug/ft^3. Published strip-theory flutter
(Theodorsen, 20 strips): about 445-450 ft/s at about 70 rad/s [1].

The in-vacuo modes come from 20 Euler-Bernoulli bending / St-Venant torsion beam elements with a
consistent mass matrix coupled through the static unbalance m x_cg (x_cg = 0.6 ft aft of the
elastic axis); the shapes are taken at the 1/4- and 3/4-chord points of each strip's mid-span,
h = w + d alpha (h positive down, alpha nose up, d aft of the elastic axis).

    .venv/bin/python models/make_goland.py     # rewrites models/goland_wing.json
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import scipy.linalg as sl

SPAN, CHORD, N_EL, N_MODES = 20.0, 6.0, 20, 8
EA, CG = 0.33, 0.43  # fractions of chord from the leading edge
MASS, I_EA, EI, GJ, RHO = 0.746, 1.943, 23.65e6, 2.39e6, 0.002378


def hermite(xi: float, le: float) -> np.ndarray:
    return np.array(
        [
            1 - 3 * xi**2 + 2 * xi**3,
            le * (xi - 2 * xi**2 + xi**3),
            3 * xi**2 - 2 * xi**3,
            le * (-(xi**2) + xi**3),
        ]
    )


def assemble():
    le = SPAN / N_EL
    nd = 3 * (N_EL + 1)  # per node: w, dw/dy, alpha
    k, m = np.zeros((nd, nd)), np.zeros((nd, nd))
    s = MASS * (CG - EA) * CHORD  # static unbalance about the elastic axis
    gx, gw = np.polynomial.legendre.leggauss(6)
    for e in range(N_EL):
        dofs = [3 * e, 3 * e + 1, 3 * e + 3, 3 * e + 4]
        tdofs = [3 * e + 2, 3 * e + 5]
        kb = (
            EI
            / le**3
            * np.array(
                [
                    [12, 6 * le, -12, 6 * le],
                    [6 * le, 4 * le**2, -6 * le, 2 * le**2],
                    [-12, -6 * le, 12, -6 * le],
                    [6 * le, 2 * le**2, -6 * le, 4 * le**2],
                ]
            )
        )
        kt = GJ / le * np.array([[1, -1], [-1, 1]])
        k[np.ix_(dofs, dofs)] += kb
        k[np.ix_(tdofs, tdofs)] += kt
        for x, w in zip(gx, gw):
            xi = 0.5 * (x + 1)
            nw, na = hermite(xi, le), np.array([1 - xi, xi])
            f = 0.5 * le * w
            m[np.ix_(dofs, dofs)] += f * MASS * np.outer(nw, nw)
            m[np.ix_(tdofs, tdofs)] += f * I_EA * np.outer(na, na)
            m[np.ix_(dofs, tdofs)] += f * s * np.outer(nw, na)
            m[np.ix_(tdofs, dofs)] += f * s * np.outer(na, nw)
    free = np.arange(3, nd)  # clamped root
    return k[np.ix_(free, free)], m[np.ix_(free, free)], le


def main() -> None:
    k, m, le = assemble()
    lam, vec = sl.eigh(k, m)
    omega = np.sqrt(lam[:N_MODES])
    full = np.vstack([np.zeros((3, vec.shape[1])), vec])[:, :N_MODES]
    d1, d3 = (0.25 - EA) * CHORD, (0.75 - EA) * CHORD
    rows = []
    for e in range(N_EL):
        nw = hermite(0.5, le)
        w = nw @ full[[3 * e, 3 * e + 1, 3 * e + 3, 3 * e + 4]]
        a = 0.5 * (full[3 * e + 2] + full[3 * e + 5])
        rows += [w + d1 * a, w + d3 * a]
    shapes = np.array(rows)
    scale = np.abs(shapes).max(axis=0) * np.sign(
        shapes[np.abs(shapes).argmax(axis=0), np.arange(N_MODES)]
    )
    shapes = shapes / scale
    gm = 1.0 / scale**2  # eigh's vectors are mass-normalised
    model = {
        "name": "Goland wing (uniform cantilever, 20 strips, 8 modes, modal)",
        "units": {"length": "ft", "mass": "slug", "force": "lbf", "time": "s"},
        "source": (
            "Goland (1945) J. Appl. Mech. 12, A197; data as tabulated by Patil, Hodges & Cesnik (2001) "
            "J. Aircraft 38(1), Table 1; modes from 20 beam elements (models/make_goland.py)"
        ),
        "structure": {
            "kind": "modal",
            "frequencies_rad_s": omega.tolist(),
            "generalized_mass": gm.tolist(),
            "damping_ratio": [0.0] * N_MODES,
            "shapes": shapes.tolist(),
        },
        "strips": [
            {"semichord": CHORD / 2, "width": le, "y": (e + 0.5) * le, "name": f"strip {e + 1}"}
            for e in range(N_EL)
        ],
        "reference": {"area": SPAN * CHORD, "semichord": CHORD / 2, "density": RHO},
        "published_results": {
            "flutter_speed_ft_s_strip_theory": [445, 450],
            "flutter_frequency_rad_s": 70.0,
            "note": "Patil, Hodges & Cesnik (2001): strip theory 135.6 m/s (445 ft/s), "
            "70.2 rad/s; Goland's exact 137.2 m/s, 70.7 rad/s",
        },
    }
    out = Path(__file__).with_name("goland_wing.json")
    out.write_text(json.dumps(model, indent=1) + "\n")
    print("frequencies [rad/s]:", np.round(omega, 2))


if __name__ == "__main__":
    main()
