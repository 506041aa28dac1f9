"""The aeroelastic equations at an airspeed: Eqs. (48-53) and the SIC form (Eqs. 57-64).

With the structural form ``Ms q'' + Cs q' + Ks q = G F``, ``h = Phi q`` (see structure.py) and the
transient AICs of Eq. (15), the equations of motion are (Eqs. 48-51, generalised to every form)

    M' q'' + C' q' + K' q + sum_n L_n B_n = 0
    B_n' + V beta_n [1/b] B_n = H_q q'' + W_q q'                       (Eq. 16)

    M' = Ms - 1/2 rho S c G C_hD2h Phi         (Eq. 49)
    C' = Cs - 1/2 rho V S G C_hDh Phi          (Eq. 50)
    K' = Ks - (q S / c) G C_hs Phi             (Eq. 51)
    L_n = 1/2 rho V S alpha_n G C_hB,  H_q = H Phi,  W_q = W Phi

and Eq. (53) is their first-order form A X' + B X = 0 with X = (w, q, B_1, ..., B_N), w = q'.
For the stiffness form (G = Phi = I) this is exactly Eq. (53); for the flexibility forms G = a
(and [a; h_R^T] free-free) it is the SIC form of Eqs. (57-64).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flutterwatch.predictor.aero.strip import WingAIC, wing_aic
from flutterwatch.predictor.errors import ComputationError
from flutterwatch.predictor.model import Model
from flutterwatch.predictor.structure import StructuralForm, structural_form


@dataclass(frozen=True, slots=True)
class AeroelasticMatrices:
    """Eqs. (48-51) at one airspeed and density; shapes (n_q, n_q) unless noted."""

    speed: float
    density: float
    m_prime: np.ndarray
    c_prime: np.ndarray
    k_prime: np.ndarray
    lag: np.ndarray  # (N, n_q, n_strips): L_n
    h_q: np.ndarray  # (n_strips, n_q)
    w_q: np.ndarray  # (n_strips, n_q), includes V/b
    decay: np.ndarray  # (N, n_strips): V beta_n / b_j

    @property
    def n_q(self) -> int:
        return self.m_prime.shape[0]

    @property
    def n_states(self) -> int:
        return 2 * self.n_q + self.decay.size


@dataclass(frozen=True, slots=True)
class SpeedTerms:
    """Eqs. (49-51) split by powers of V at one density: M' = m_prime, C' = c_s - V c_1,
    K' = k_s - V^2 k_2, L_n = V lag_1[n], W_q = V w_1, lag decay V decay_1 (N, n_strips)."""

    m_prime: np.ndarray
    c_s: np.ndarray
    c_1: np.ndarray
    k_s: np.ndarray
    k_2: np.ndarray
    lag_1: np.ndarray  # (N, n_q, n_strips)
    h_q: np.ndarray
    w_1: np.ndarray
    decay_1: np.ndarray


class Aeroelastic:
    """A model's speed-independent parts, evaluated at any airspeed (cheap per speed)."""

    def __init__(self, model: Model):
        self.model = model
        self.form: StructuralForm = structural_form(model)
        self.aic: WingAIC = wing_aic(model)
        f, a = self.form, self.aic
        self._g_hs = f.g @ a.c_hs @ f.phi
        self._g_hdh = f.g @ a.c_hdh @ f.phi
        self._g_hd2h = f.g @ a.c_hd2h @ f.phi
        self._g_hb = f.g @ a.c_hb
        self._h_q = a.h @ f.phi
        self._w_q = a.w_over_v @ f.phi
        self.alpha = np.array(model.wagner.alpha)
        self.beta = np.array(model.wagner.beta)

    @property
    def n_q(self) -> int:
        return self.form.n_q

    @property
    def n_strips(self) -> int:
        return len(self.model.strips)

    @property
    def n_states(self) -> int:
        """Size of the first-order system of Eq. (53): 2 n_q + N n_strips."""
        return 2 * self.n_q + self.alpha.size * self.n_strips

    def matrices(self, speed: float, density: float | None = None) -> AeroelasticMatrices:
        rho = self.model.reference.density if density is None else float(density)
        v = float(speed)
        s, c = self.aic.area, self.aic.b_ref
        q = 0.5 * rho * v * v
        f = self.form
        return AeroelasticMatrices(
            speed=v,
            density=rho,
            m_prime=f.ms - 0.5 * rho * s * c * self._g_hd2h,
            c_prime=f.cs - 0.5 * rho * v * s * self._g_hdh,
            k_prime=f.ks - (q * s / c) * self._g_hs,
            lag=0.5 * rho * v * s * self.alpha[:, None, None] * self._g_hb[None],
            h_q=self._h_q,
            w_q=v * self._w_q,
            decay=v * self.beta[:, None] * self.aic.inv_b[None, :],
        )

    def speed_terms(self, density: float | None = None) -> SpeedTerms:
        """The V-independent coefficients of Eqs. (49-51) and the lag terms at a density."""
        rho = self.model.reference.density if density is None else float(density)
        s, c = self.aic.area, self.aic.b_ref
        f = self.form
        return SpeedTerms(
            m_prime=f.ms - 0.5 * rho * s * c * self._g_hd2h,
            c_s=f.cs,
            c_1=0.5 * rho * s * self._g_hdh,
            k_s=f.ks,
            k_2=(0.5 * rho * s / c) * self._g_hs,
            lag_1=np.array([0.5 * rho * s * a * self._g_hb for a in self.alpha]),
            h_q=self._h_q,
            w_1=self._w_q,
            decay_1=self.beta[:, None] * self.aic.inv_b[None, :],
        )

    def state_matrices(self, speeds: np.ndarray, density: float | None = None) -> np.ndarray:
        """Explicit state matrices S(V) of Eq. (53) at many speeds, (n_v, n, n), built at once.

        With M' independent of V (Eq. 49), C' = Cs - V C_1, K' = Ks - V^2 K_2, L_n = V L_n1,
        W_q = V W_1 and the lag decay V beta_n/b, every block of S is a quadratic polynomial in V:
        S(V) = S_0 + V S_1 + V^2 S_2, whose coefficients are formed term by term (not by
        differences), so each S(V) equals :func:`state_matrix` of :meth:`matrices` to rounding.
        Raises ComputationError if M' is singular.
        """
        t = self.speed_terms(density)
        f = self.form
        nq, nn, ns = self.n_q, self.alpha.size, self.n_strips
        m_prime, c1, k2, l1 = t.m_prime, t.c_1, t.k_2, list(t.lag_1)
        zq, zl = np.zeros((nq, nq)), np.zeros((nq, ns))
        try:
            r = np.linalg.solve(
                m_prime,
                np.hstack(
                    [
                        np.hstack([-f.cs, -f.ks] + [zl] * nn),
                        np.hstack([c1, zq] + [-x for x in l1]),
                        np.hstack([zq, k2] + [zl] * nn),
                    ]
                ),
            )
        except np.linalg.LinAlgError:
            raise ComputationError(
                "M' (Eq. 49) is singular: use the generalized eigenproblem"
            ) from None
        n = 2 * nq + nn * ns
        terms = np.zeros((3, n, n))
        for p in range(3):
            rp = r[:, p * n : (p + 1) * n]
            terms[p, :nq] = rp
            for i in range(nn):
                sl_ = slice(2 * nq + i * ns, 2 * nq + (i + 1) * ns)
                terms[p, sl_] = self._h_q @ rp
        terms[0, nq : 2 * nq, :nq] = np.eye(nq)
        for i in range(nn):
            sl_ = slice(2 * nq + i * ns, 2 * nq + (i + 1) * ns)
            terms[1, sl_, :nq] += self._w_q
            terms[1, sl_, sl_] -= np.diag(self.beta[i] * self.aic.inv_b)
        v = np.asarray(speeds, float)
        powers = np.column_stack([np.ones_like(v), v, v * v])
        return (powers @ terms.reshape(3, n * n)).reshape(v.size, n, n)  # one GEMM for all speeds

    def divergence_dynamic_pressures(self) -> np.ndarray:
        """Dynamic pressures q > 0 where K' = Ks - (qS/c) G C_hs Phi is singular (static divergence).

        At gamma = 0 the lag states vanish (Eq. 16) and Eq. (48) reduces to K' q = 0, so these are
        exactly the speeds where a real root of Eq. (53) crosses zero.
        """
        import scipy.linalg as sl

        s, c = self.aic.area, self.aic.b_ref
        ev = sl.eigvals((s / c) * self._g_hs, self.form.ks)  # Ks x = q (S/c) G C_hs Phi x, as 1/q
        ev = ev[np.isfinite(ev)]
        real = ev[(np.abs(ev.imag) <= 1e-9 * np.abs(ev).max()) & (ev.real > 0)].real
        return np.sort(1.0 / real)


def first_order(m: AeroelasticMatrices) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (53): A X' + B X = 0, X = (w, q, B_1 .. B_N)."""
    nq, nn, ns = m.n_q, m.decay.shape[0], m.decay.shape[1]
    n = 2 * nq + nn * ns
    a = np.zeros((n, n))
    b = np.zeros((n, n))
    a[:nq, :nq] = m.m_prime
    a[:nq, nq : 2 * nq] = m.c_prime
    a[nq : 2 * nq, nq : 2 * nq] = -np.eye(nq)
    b[:nq, nq : 2 * nq] = m.k_prime
    b[nq : 2 * nq, :nq] = np.eye(nq)
    for i in range(nn):
        sl = slice(2 * nq + i * ns, 2 * nq + (i + 1) * ns)
        a[sl, :nq] = -m.h_q
        a[sl, nq : 2 * nq] = -m.w_q
        a[sl, sl] = np.eye(ns)
        b[:nq, sl] = m.lag[i]
        b[sl, sl] = np.diag(m.decay[i])
    return a, b


def state_matrix(m: AeroelasticMatrices) -> np.ndarray:
    """Explicit X' = S X of Eq. (53) (requires a non-singular M')."""
    nq, nn, ns = m.n_q, m.decay.shape[0], m.decay.shape[1]
    try:
        lu_rhs = np.linalg.solve(
            m.m_prime,
            np.hstack([-m.c_prime, -m.k_prime] + [-m.lag[i] for i in range(nn)]),
        )
    except np.linalg.LinAlgError:
        raise ComputationError(
            "M' (Eq. 49) is singular: use the generalized eigenproblem"
        ) from None
    n = 2 * nq + nn * ns
    s = np.zeros((n, n))
    s[:nq] = lu_rhs  # w' = M'^-1 (-C' w - K' q - sum L_n B_n)
    s[nq : 2 * nq, :nq] = np.eye(nq)  # q' = w
    for i in range(nn):
        sl = slice(2 * nq + i * ns, 2 * nq + (i + 1) * ns)
        s[sl] = m.h_q @ lu_rhs  # B_n' = H_q w' + W_q w - V beta_n/b B_n
        s[sl, :nq] += m.w_q
        s[sl, sl] -= np.diag(m.decay[i])
    return s


@dataclass(frozen=True, slots=True)
class ResponseSystem:
    """Continuous state space for time response, x' = a x + b_gust u_gust + b_force f.

    States x = (q', q, E_1 .. E_N) with E_n = B_n - Q_c (a change of variables of Eq. 53: the
    same eigenvalues, but the gust enters without its derivative, since E_n' = -V beta_n/b (E_n +
    Q_c) needs no Q_c'). Q_c includes the gust downwash u_gust (positive up) of each strip, applied
    to the circulatory terms with the same Wagner lag (spanwise delay-free; no Kuessner
    penetration; no non-circulatory gust load).

    a (n, n); b_gust (n, n_strips) [per length/time]; b_force (n, n_cp) [per force, positive down];
    c_disp, c_vel, c_acc (n_cp, n); d_acc_gust (n_cp, n_strips); d_acc_force (n_cp, n_cp);
    labels: control-point names; speed, density; strip_y (n_strips,) or None.
    """

    a: np.ndarray
    b_gust: np.ndarray
    b_force: np.ndarray
    c_disp: np.ndarray
    c_vel: np.ndarray
    c_acc: np.ndarray
    d_acc_gust: np.ndarray
    d_acc_force: np.ndarray
    labels: tuple[str, ...]
    speed: float
    density: float
    strip_y: np.ndarray | None


def response_system(
    model: Model, speed: float, density: float | None = None, system: Aeroelastic | None = None
) -> ResponseSystem:
    """The E-form state space of the aeroelastic system at ``speed`` (model units)."""
    ae = system if system is not None else Aeroelastic(model)
    m = ae.matrices(speed, density)
    nq, nn, ns = m.n_q, m.decay.shape[0], m.decay.shape[1]
    f = ae.form
    lag_sum = m.lag.sum(axis=0)  # (1/2 rho V S sum alpha) G C_hB
    half = 0.5 * m.density * m.speed * ae.aic.area
    sum_alpha = float(ae.alpha.sum())
    c_eff = m.c_prime + lag_sum @ m.h_q
    k_eff = m.k_prime + lag_sum @ m.w_q
    rhs = np.hstack([-c_eff, -k_eff] + [-m.lag[i] for i in range(nn)])
    u_gust = half * (1.0 - sum_alpha) * ae._g_hb
    try:
        minv = np.linalg.inv(m.m_prime)
    except np.linalg.LinAlgError:
        raise ComputationError("M' (Eq. 49) is singular: no explicit time-response form") from None
    n = 2 * nq + nn * ns
    a = np.zeros((n, n))
    bg = np.zeros((n, ns))
    bf = np.zeros((n, f.g.shape[1]))
    a[:nq] = minv @ rhs
    bg[:nq] = minv @ u_gust
    bf[:nq] = minv @ f.g
    a[nq : 2 * nq, :nq] = np.eye(nq)
    for i in range(nn):
        sl = slice(2 * nq + i * ns, 2 * nq + (i + 1) * ns)
        d = m.decay[i][:, None]
        a[sl, :nq] = -d * m.h_q
        a[sl, nq : 2 * nq] = -d * m.w_q
        a[sl, sl] = -np.diag(m.decay[i])
        bg[sl] = -np.diag(m.decay[i])
    ncp = f.phi.shape[0]
    c_disp = np.zeros((ncp, n))
    c_vel = np.zeros((ncp, n))
    c_disp[:, nq : 2 * nq] = f.phi
    c_vel[:, :nq] = f.phi
    ys = [s.y for s in model.strips]
    return ResponseSystem(
        a=a,
        b_gust=bg,
        b_force=bf,
        c_disp=c_disp,
        c_vel=c_vel,
        c_acc=f.phi @ a[:nq],
        d_acc_gust=f.phi @ bg[:nq],
        d_acc_force=f.phi @ bf[:nq],
        labels=model.labels,
        speed=m.speed,
        density=m.density,
        strip_y=None if any(y is None for y in ys) else np.array(ys, dtype=float),
    )
