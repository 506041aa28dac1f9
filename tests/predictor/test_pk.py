"""Typical section: the transient flutter speed converges to the exact-Theodorsen p-k value."""

import dataclasses
import math

import numpy as np
import pytest

from flutterwatch.predictor.aero.wagner import fit_wagner
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.model import Model, Reference, Strip, Structure, Wagner
from flutterwatch.predictor.pk import k_method, pk_loci
from flutterwatch.predictor.units import Units


def typical_section(b=1.0, mu=20.0, r2=0.25, x_a=0.2, a_h=-0.3, w_ratio=0.5, w_a=50.0, rho=1.225):
    """Classic 2-DOF section (plunge h, pitch alpha about a_h b) in control-point DOFs (1/4, 3/4 chord).

    mu = m / (pi rho b^2), r2 = r_alpha^2, x_a = static unbalance / b, w_ratio = w_h / w_a.
    """
    m = mu * math.pi * rho * b**2
    s_a = m * x_a * b
    i_a = m * r2 * b**2
    ms = np.array([[m, s_a], [s_a, i_a]])
    ks = np.diag([m * (w_ratio * w_a) ** 2, i_a * w_a**2])
    # h_cp = h + d alpha, d = distance of the point aft of the elastic axis (positive down, nose up)
    d = np.array([-0.5 * b - a_h * b, 0.5 * b - a_h * b])
    t = np.column_stack([np.ones(2), d])
    ti = np.linalg.inv(t)
    return Model(
        name="typical section",
        units=Units("m", "kg", "N", "s"),
        structure=Structure("stiffness", mass=ti.T @ ms @ ti, stiffness=ti.T @ ks @ ti),
        strips=(Strip(b, 1.0),),
        reference=Reference(area=2 * b, semichord=b, density=rho),
        wagner=Wagner((0.165, 0.335), (0.041, 0.32)),
    )


def first_flutter(loci):
    return min(loci.flutter, key=lambda c: c.speed)


def test_transient_converges_to_pk_with_wagner_fit():
    sec = typical_section()
    speeds = np.linspace(5, 200, 80)
    v_pk = first_flutter(pk_loci(sec, speeds)).speed
    errs = []
    for n in (2, 4, 6):
        f = fit_wagner(n)
        model = dataclasses.replace(sec, wagner=Wagner(f.alpha, f.beta))
        errs.append(abs(first_flutter(compute_loci(model, speeds)).speed / v_pk - 1))
    # the transient and p-k methods share the AICs; at zero damping p = i w exactly, so the only
    # difference left is C_fit(k) - C(k): 1.4e-2, 1.5e-3, 3.3e-4 for 2, 4, 6 terms. The flutter speed
    # error follows: each fit better than the last, 6 terms within 0.1 %.
    assert errs[0] > errs[1] > errs[2] or errs[2] < 2e-4
    assert errs[2] < 1e-3


def test_k_method_g_zero_equals_pk_flutter():
    # At g = 0 the k-method solves the same harmonic equation as p-k at zeta = 0.
    sec = typical_section()
    f = first_flutter(pk_loci(sec, np.linspace(5, 200, 80)))
    vg = k_method(sec, k=np.geomspace(2.0, 0.05, 4000))
    crossings = []
    for j in range(vg.g.shape[0]):
        g = vg.g[j]
        for i in np.flatnonzero((g[:-1] < 0) & (g[1:] >= 0)):
            t = -g[i] / (g[i + 1] - g[i])
            crossings.append(vg.speed[j, i] + t * (vg.speed[j, i + 1] - vg.speed[j, i]))
    assert min(crossings, key=lambda v: abs(v - f.speed)) == pytest.approx(f.speed, rel=1e-3)


def test_pk_flutter_is_exact_harmonic_solution():
    # at the p-k flutter point the harmonic equation is singular: det(-w^2 Ms + Ks - G F(iw) Phi) = 0
    from flutterwatch.predictor.pk import harmonic_aero
    from flutterwatch.predictor.statespace import Aeroelastic

    sec = typical_section()
    f = first_flutter(pk_loci(sec, np.linspace(5, 200, 80)))
    ae = Aeroelastic(sec)
    w = f.frequency_rad_s
    dyn = -(w**2) * ae.form.ms + ae.form.ks - harmonic_aero(ae, f.speed, sec.reference.density, w)
    sv = np.linalg.svd(dyn, compute_uv=False)
    assert sv[-1] / sv[0] < 1e-6
