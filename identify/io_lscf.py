"""Input-output identification: a rational-fraction fit of the measured input and output spectra.

When the exciter force (or command) is measured, the structure's poles follow from the ratio of
output to input, whatever the spectrum of the input: a sweep or a dwell is no white noise, which
the output-only SSI-COV assumes. The method, per sub-band:

1. **Spectra of the excited span** (no window): per sub-band, the span of the record where the
   input drives the band and the response's free decay after it (``excited_span``: the
   band-limited input's power above -20 dB of its peak, extended until the band-limited
   response falls to twice its level over the rest of the record). Outside it the data hold
   only the response to unmeasured inputs (turbulence) and sensor noise: a 30 s sweep in a 90 s
   test point tripled the noise for the same signal (measured on the BAH wing under light
   turbulence: mean |delta zeta| of mode 2 0.00059 -> 0.00042 at 600 ft/s, 0.00088 -> 0.00054
   at 1000 ft/s). ``Y(w_k)``, ``U(w_k)`` are the DFT of the span at the lines
   ``w_k = 2 pi k / T`` inside the band. For a linear system ``Y = H U + T_o / A + N``: the
   transient term of the span's start and end (the response to inputs before it, and the
   response left at its end) is a polynomial ``T_o`` of degree below the model order over the
   common denominator ``A``, exactly at the DFT lines (Pintelon & Schoukens [8], Ch. 6); ``N``
   is the response to unmeasured inputs (turbulence) and sensor noise.
2. **Common-denominator rational fraction in the Laplace variable** (the least-squares complex
   frequency domain estimator, LSCF / pLSCF [9], here in its input-output, continuous-time
   form): per output ``o``, ``A(s) Y_o - sum_i B_oi(s) U_i - T_o(s) = e_o`` at ``s = i w_k``
   scaled by the band's geometric centre (``s / w_ref`` ~ 0.5 .. 2), real coefficients, ``A``
   monic. The structure with its aerodynamic lag states is rational in ``s``, so the model is
   exact once its order suffices (measured without noise on the BAH wing's mode 2: |delta zeta|
   below 1e-6 from order 8 on); the earlier z-domain form ``A(exp(-i w dt_v))`` on a virtual
   sample rate only approximated it (at 600 ft/s its damping went from +3.1e-3 at order 2 to
   -0.6e-3 at order 12, the same for every seed). The numerators and transient term are
   eliminated by a QR projection (the reduced normal equations of [9] without squaring their
   condition number).
3. **Generalized total least squares, bootstrapped** ([8], Sec. 7.4; ``ITERATIONS`` times):
   the plain equation error is biased by the output noise its regressors carry (measured: the
   damping of a calm dwell's mode 2 biased by -1.3e-4 at 5 % sensor noise, 3x its jackknife
   sigma); GTLS minimises ``a^T M a / a^T C a`` with ``C`` the white output noise's own part of
   ``M``, consistent whatever the noise level, and the bootstrapped re-weighting by
   ``1 / |A_prev|`` (Steiglitz-McBride's output error [10]) brings it close to maximum
   likelihood.
4. **Poles**: the roots of ``A`` at every model order 2 .. ``max_order``, modal parameters
   through ``flutterwatch.predictor.poles`` (the one conversion). Poles are selected with the
   same stabilisation criteria and clustering as SSI (``stabilisation.py``); the shapes are the
   measured FRF ``Y / U`` at the driven line nearest each pole.
5. **Uncertainty** from sub-block replicates as in the output-only path (``uncertainty.py``):
   the frequency lines are dealt into ``n_groups`` interleaved groups (line ``k`` in group
   ``k mod n_groups``; the noise at distinct DFT lines of one record is uncorrelated to first
   order), and each mode is re-fitted with every group deleted in turn (the delete-one-group
   jackknife [2, 3]) and with every group's squared residuals down-weighted by ``DOWNWEIGHT``
   in turn (the infinitesimal jackknife, its change divided by ``DOWNWEIGHT``). Per group the
   two changes are combined by their geometric mean. Why: the numerators and the transient term
   are re-fitted with each replicate, and a line that dominates them has a high leverage ``h``
   in their projection (measured: a 20 s dwell's peak line carries 60-80 % of ``|U|^2`` in the
   band and has ``h`` = 0.83-0.85; a sweep's lines 0.05-0.4). For a linear least-squares fit a
   group's deletion changes the estimate by its residual over ``1 - h`` (the HC3 sandwich,
   conservative by ``1 / (1 - h)`` in variance), its infinitesimal down-weighting by the residual
   itself (HC0, too small by ``1 - h``, the residual's own shrinkage), and their geometric mean
   is HC2's ``1 / sqrt(1 - h)``, unbiased for white noise of constant variance [11]. The
   deletion alone made the dwells' damping sigma 2-4x the actual scatter. Limit (docs/identify.md): a dwell's
   information sits in a few groups, so its sigma scatters 4-6x between records.

The result is the same :class:`~flutterwatch.identify.result.Identification` of
:class:`~flutterwatch.identify.estimate.ModalEstimate` values as SSI's, with ``method = "io-lscf"``.

References
----------
[8] R. Pintelon, J. Schoukens, *System Identification: A Frequency Domain Approach*, 2nd ed.,
    Wiley-IEEE Press, 2012 (transient term, Sec. 6.3).
[9] B. Peeters, H. Van der Auweraer, P. Guillaume, J. Leuridan, "The PolyMAX frequency-domain
    method: a new standard for modal parameter estimation?", Shock and Vibration 11 (2004)
    395-409 (reduced normal equations, Eqs. 5-9).
[10] K. Steiglitz, L. E. McBride, "A technique for the identification of linear systems",
    IEEE Trans. Automatic Control 10 (1965) 461-464.
[11] J. G. MacKinnon, H. White, "Some heteroskedasticity-consistent covariance matrix
    estimators with improved finite sample properties", J. Econometrics 29 (1985) 305-325
    (HC2, HC3 and the jackknife).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from flutterwatch.identify.bands import SubBand
from flutterwatch.identify.multiband import merge
from flutterwatch.identify.realization import OrderPoles
from flutterwatch.identify.result import Identification, assemble
from flutterwatch.identify.ssi import blas_limits
from flutterwatch.identify.stabilisation import (
    StabilisationDiagram,
    StabilityCriteria,
    select_modes,
)
from flutterwatch.identify.uncertainty import mode_deltas
from flutterwatch.predictor.errors import ConfigError, DataError
from flutterwatch.predictor.poles import modal_parameters

METHOD = "io-lscf"
#: pole selection: SSI's tolerances, but damping stable within 25 % between orders (one record's
#: spectra, not averaged ones: measured on the BAH wing's mode 2 under light turbulence, the
#: damping of a 3 %-damped mode scatters by 10-20 % between orders; the scatter enters sigma)
IO_CRITERIA = StabilityCriteria(damping_tol=0.25)
#: bootstrapped re-weightings (1 / |A_prev|) after the first GTLS fit
ITERATIONS = 3
#: interleaved groups of frequency lines behind the standard deviations (measured: with 16 the
#: leverage-corrected jackknife's sigma itself scattered by 3x between seeds of a turbulent sweep,
#: one seed's estimate 3.2 sigma off; with 32 at most 2.9 sigma over the must-show test's cases)
N_GROUPS = 32
#: the infinitesimal jackknife's down-weighting of a group's squared residuals (module doc, 5)
DOWNWEIGHT = 0.1
#: the fit's span of the record (``excited_span``): where the input's power in the band is at
#: least this fraction of its largest (-20 dB) ...
SPAN_FRACTION = 1e-2
#: ... extended over the response's free decay, until its band power, smoothed over this many
#: seconds, falls to this many times its median over the rest of the record
SPAN_SMOOTH_S = 1.0
SPAN_QUIET_FACTOR = 2.0
#: a band needs at least this many frequency lines per unknown denominator coefficient
MIN_LINES_PER_COEFFICIENT = 4
#: input directions weaker than this fraction of the strongest are dropped (a common signal at
#: several control points is one input)
INPUT_RANK_TOL = 1e-6
#: lines where the input's magnitude is below this fraction of its largest in the band are left
#: out (they carry no input; a sine dwell drives the lines within ~1 / (pi 0.01 T_dwell) Hz of it)
INPUT_LINE_FRACTION = 1e-2


def _real_rows(m: NDArray) -> NDArray:
    """A complex (n, k) matrix as the real (2 n, k) one of its real and imaginary parts."""
    return np.concatenate([m.real, m.imag], axis=0)


def _lscf(yk: NDArray, uk: NDArray, basis: NDArray, order: int, weights: NDArray) -> NDArray:
    """One weighted LSCF fit [9] in the Laplace variable, by generalized total least squares:
    the denominator ``a`` (order + 1,), scaled to ``a[order] = 1``.

    yk (n_f, p), uk (n_f, r), basis = s^j at the lines (n_f, order + 1), weights (n_f,) real.
    The numerators and the transient term are eliminated by projecting each output's columns onto
    the orthogonal complement of theirs (a QR factorisation: the reduced normal equations ``M``
    of [9] without squaring their condition number). Plain least squares, ``min a^T M a``, is
    biased by the output noise (the projected outputs carry it); GTLS [8, Sec. 7.4] minimises
    ``a^T M a / a^T C a`` instead, ``C`` the noise's own contribution to ``M`` for white output
    noise (each line's ``|b_k|^2`` less its leverage in the projection), which removes the bias.
    """
    n, p = yk.shape
    wb = basis * weights[:, None]
    x_in = np.concatenate(
        [wb * uk[:, i : i + 1] for i in range(uk.shape[1])] + [wb[:, :order]], axis=1
    )  # numerators, transient term [8]
    q, _ = np.linalg.qr(_real_rows(x_in))
    blocks = []
    for o in range(p):
        phi = _real_rows(wb * yk[:, o : o + 1])
        blocks.append(phi - q @ (q.T @ phi))
    big = np.concatenate(blocks, axis=0)
    lev = 0.5 * (np.sum(q[:n] ** 2, axis=1) + np.sum(q[n:] ** 2, axis=1))
    noise = (wb.conj().T @ (wb * (1.0 - lev)[:, None])).real
    d = 1.0 / np.sqrt(np.diag(noise))  # column scaling of the pencil
    mu, vec = scipy.linalg.eig(d[:, None] * (big.T @ big) * d, d[:, None] * noise * d)
    ok = np.isfinite(mu) & (np.abs(mu.imag) <= 1e-9 * np.abs(mu)) & (mu.real > 0)
    ok &= np.abs(vec[order]) > 0
    if not ok.any():
        raise DataError(f"no generalized total least squares solution at order {order}")
    a = vec[:, np.flatnonzero(ok)[np.argmin(mu.real[ok])]].real * d
    return a / a[order]


def _order_poles(
    yk: NDArray,
    uk: NDArray,
    sk: NDArray,
    order: int,
    w_ref: float,
    scale: NDArray,
    f_lines: NDArray,
    line_weights: NDArray,
) -> OrderPoles:
    basis = sk[:, None] ** np.arange(order + 1)[None, :]  # (n_f, order + 1): (s / w_ref)^j
    a = _lscf(yk, uk, basis, order, line_weights)
    for _ in range(ITERATIONS):  # bootstrapped TLS [8]: the output error's weights 1 / |A|
        w = line_weights / np.abs(basis @ a)
        a = _lscf(yk, uk, basis, order, w / np.median(w))
    lam = np.roots(a[::-1]) * w_ref  # A(lambda / w_ref) = 0
    keep = np.isfinite(lam) & (lam.imag > 0)
    lam = lam[keep]
    mp = modal_parameters(lam)
    # shapes: the measured FRF of the strongest input at the driven line nearest each pole (a
    # lightly damped mode dominates its resonance; the fitted numerators are not used, as with
    # a narrow-band input, a dwell, they trade off against the transient term)
    f_r = mp.frequency_rad_s / (2 * np.pi)
    near = np.argmin(np.abs(f_lines[:, None] - f_r[None, :]), axis=0)
    shapes = (yk[near] / uk[near, :1]).T * scale[:, None]
    idx = np.argsort(mp.frequency_rad_s)
    return OrderPoles(
        order,
        lam[idx],
        mp.frequency_rad_s[idx] / (2 * np.pi),
        mp.damping_ratio[idx],
        shapes[:, idx],
    )


def _band_envelope(x: NDArray, rate_hz: float, band: SubBand) -> NDArray:
    """Power envelope (n,) of ``x`` (n, k) band-limited to ``band``: the analytic signal of its
    positive lines inside the band (raised-cosine edges a quarter of the band's bottom wide, so
    that it rings briefly; zero-padded, so that it does not wrap around), squared magnitudes
    summed over the columns."""
    n = len(x)
    xf = np.fft.fft(x - x.mean(axis=0), 2 * n, axis=0)
    f = np.fft.fftfreq(2 * n, 1.0 / rate_hz)
    edge = 0.25 * band.lo_hz
    g = np.clip(np.minimum(f - (band.lo_hz - edge), band.hi_hz + edge - f) / edge, 0.0, 1.0)
    g = 0.5 - 0.5 * np.cos(np.pi * g)
    return np.sum(np.abs(np.fft.ifft(xf * g[:, None], axis=0)[:n]) ** 2, axis=1)


def excited_span(y: NDArray, u: NDArray, rate_hz: float, band: SubBand) -> tuple[int, int]:
    """The samples ``[i0, i1)`` the input-output fit of ``band`` uses (module doc, step 1): from
    the first to the last sample where the input's power in the band reaches ``SPAN_FRACTION``
    of its largest, extended until the response's power in the band (each output scaled by its
    RMS, smoothed over ``SPAN_SMOOTH_S``) falls to ``SPAN_QUIET_FACTOR`` times its median over
    the rest of the record (the free decay into the response to unmeasured inputs)."""
    n = len(u)
    eu = _band_envelope(u, rate_hz, band)
    if not eu.max() > 0:
        return 0, n
    on = np.flatnonzero(eu >= SPAN_FRACTION * eu.max())
    i0, i1 = int(on[0]), int(on[-1]) + 1
    m = max(1, round(SPAN_SMOOTH_S * rate_hz))
    if n - i1 <= 2 * m:
        return i0, n
    ey = _band_envelope(y / np.where(y.std(axis=0) > 0, y.std(axis=0), 1.0), rate_hz, band)
    ey = np.convolve(ey, np.ones(m) / m, mode="same")
    below = np.flatnonzero(ey[i1:] <= SPAN_QUIET_FACTOR * np.median(ey[i1:]))
    return i0, (i1 + int(below[0]) if below.size else n)


def _band_fit(
    y_f: NDArray,
    u_f: NDArray,
    f: NDArray,
    band: SubBand,
    channels: tuple[str, ...],
    rate_hz: float,
    n_samples: int,
    max_order: int,
    n_groups: int,
    criteria: StabilityCriteria,
) -> Identification:
    sel = np.flatnonzero((f >= band.lo_hz) & (f <= band.hi_hz) & (f > 0))
    if len(sel) < 2:
        raise DataError(
            f"band {band.lo_hz:.3g}-{band.hi_hz:.3g} Hz holds {len(sel)} "
            f"frequency lines: the record is too short for an input-output fit"
        )
    uk = u_f[sel]
    # the independent input directions in the band (one signal at several points is one input)
    _, s, vt = np.linalg.svd(uk, full_matrices=False)
    rank = int(np.sum(s > INPUT_RANK_TOL * s[0])) if s.size and s[0] > 0 else 0
    if rank == 0:
        raise DataError(f"no input in band {band.lo_hz:.3g}-{band.hi_hz:.3g} Hz")
    uk = uk @ vt[:rank].conj().T / s[0]
    # the lines the input drives (a dwell's are those near its frequency): elsewhere the data
    # hold only the response to unmeasured inputs
    mag = np.abs(uk[:, 0])
    driven = mag >= INPUT_LINE_FRACTION * mag.max()
    sel, uk = sel[driven], uk[driven]
    yk = y_f[sel]
    orders = tuple(
        o for o in range(2, max_order + 1, 2) if len(sel) >= MIN_LINES_PER_COEFFICIENT * (o + 1)
    )
    if len(orders) < 3:
        raise DataError(
            f"band {band.lo_hz:.3g}-{band.hi_hz:.3g} Hz holds {len(sel)} frequency "
            f"lines the input drives: too few for an input-output fit"
        )
    scale = np.sqrt(np.mean(np.abs(yk) ** 2, axis=0))
    scale = np.where(scale > 0, scale, 1.0)
    yk = yk / scale
    w_ref = 2 * np.pi * np.sqrt(band.lo_hz * band.hi_hz)  # s scaled to ~1 over the band
    sk = 2j * np.pi * f[sel] / w_ref

    def fit(
        lines: NDArray, need: Sequence[int], lw: NDArray | None = None
    ) -> dict[int, OrderPoles]:
        lw = np.ones(len(lines)) if lw is None else lw
        return {
            o: _order_poles(yk[lines], uk[lines], sk[lines], o, w_ref, scale, f[sel][lines], lw)
            for o in need
        }

    all_lines = np.arange(len(sel))
    full = fit(all_lines, orders)
    realised = [full[o] for o in orders]
    modes, diagram = select_modes(realised, criteria, band.band)
    if modes:
        groups = all_lines % n_groups
        df, dz = mode_deltas(
            realised, modes, lambda j, need: fit(all_lines[groups != j], need), n_groups
        )
        # the same groups down-weighted by DOWNWEIGHT instead (the infinitesimal jackknife):
        # the geometric mean of the two changes is the leverage-corrected (HC2) one (module doc)
        down = np.sqrt(1.0 - DOWNWEIGHT)  # the line weights multiply the residuals
        gf, gz = mode_deltas(
            realised,
            modes,
            lambda j, need: fit(all_lines, need, np.where(groups == j, down, 1.0)),
            n_groups,
        )
        df = np.sign(df) * np.sqrt(np.abs(df * gf) / DOWNWEIGHT)
        dz = np.sign(dz) * np.sqrt(np.abs(dz * gz) / DOWNWEIGHT)
        weights = np.full(n_groups, 1.0 / n_groups)
    else:
        df = dz = np.full((0, n_groups), np.nan)
        weights = np.full(n_groups, 1.0 / n_groups)
    ident = assemble(realised, modes, diagram, df, dz, weights, channels, float(rate_hz), n_samples)
    out = []
    for mode, est in zip(modes, ident.modes):
        # the scatter of the mode over the orders that formed it (each order fits the noise its
        # own way), added to the jackknife's: measured, without it the jackknife alone (~1e-5 in
        # zeta on calm records) put calm sweeps' and dwells' estimates outside 3 sigma
        fm = np.array([realised[i].frequency_hz[k] for i, k in mode.members])
        zm = np.array([realised[i].damping_ratio[k] for i, k in mode.members])
        out.append(
            replace(
                est,
                method=METHOD,
                frequency_hz_std=float(np.hypot(est.frequency_hz_std, fm.std())),
                damping_ratio_std=float(np.hypot(est.damping_ratio_std, zm.std())),
            )
        )
    return replace(ident, modes=tuple(out))


def identify_io(
    outputs: ArrayLike,
    inputs: ArrayLike,
    rate_hz: float,
    bands: Sequence[SubBand],
    *,
    channels: Sequence[str] | None = None,
    max_order: int = 24,
    n_groups: int = N_GROUPS,
    criteria: StabilityCriteria | None = None,
    blas_threads: int | None = 1,
) -> Identification:
    """Modes from a record of outputs and measured inputs, by input-output LSCF (module doc).

    Parameters
    ----------
    outputs : shape (n_samples, n_outputs), e.g. accelerations
    inputs : shape (n_samples, n_inputs), exciter forces (or commands), sampled with the outputs
    rate_hz : sample rate [Hz]
    bands : sub-bands (``bands.plan_bands``); the modes are merged as SSI's (``multiband.merge``)
    channels : output names, default ``ch0 ..``
    max_order : largest denominator order (even; the number of poles of a sub-band's model)
    n_groups : interleaved groups of frequency lines for the jackknife standard deviations
    criteria : pole-selection tolerances (default ``IO_CRITERIA``)

    Raises
    ------
    ConfigError : bad options
    DataError : non-finite data, mismatched lengths, no input, a record too short for every band
    """
    y = np.asarray(outputs, dtype=float)
    u = np.asarray(inputs, dtype=float)
    if y.ndim != 2 or u.ndim != 2 or len(y) != len(u) or not len(y):
        raise DataError(
            f"outputs and inputs must be (n, p) and (n, r) arrays of one length, got "
            f"{y.shape} and {u.shape}"
        )
    if not (np.isfinite(y).all() and np.isfinite(u).all()):
        raise DataError("outputs and inputs must be finite")
    if not (isinstance(max_order, int) and max_order >= 4 and max_order % 2 == 0):
        raise ConfigError(f"max_order must be an even integer >= 4, got {max_order!r}")
    if isinstance(n_groups, bool) or not isinstance(n_groups, int) or n_groups < 2:
        raise ConfigError(f"n_groups must be an integer >= 2, got {n_groups!r}")
    if not bands:
        raise ConfigError("at least one sub-band is needed")
    names = tuple(channels) if channels is not None else tuple(f"ch{k}" for k in range(y.shape[1]))
    if len(names) != y.shape[1]:
        raise ConfigError(f"{len(names)} channel names for {y.shape[1]} outputs")
    if not np.any(u != 0):
        raise DataError("the input channels are zero throughout: nothing to identify from")
    crit = IO_CRITERIA if criteria is None else criteria
    with blas_limits(blas_threads):
        done, errors = [], []
        for b in bands:
            try:
                i0, i1 = excited_span(y, u, rate_hz, b)
                yw, uw = y[i0:i1], u[i0:i1]
                y_f = np.fft.rfft(yw - yw.mean(axis=0), axis=0)
                u_f = np.fft.rfft(uw - uw.mean(axis=0), axis=0)
                f = np.fft.rfftfreq(len(yw), 1.0 / rate_hz)
                done.append(
                    (
                        b,
                        _band_fit(
                            y_f, u_f, f, b, names, rate_hz, len(y), max_order, n_groups, crit
                        ),
                    )
                )
            except DataError as exc:
                errors.append(str(exc))
    if not done:
        raise DataError(f"no sub-band could be identified from the input: {errors[0]}")
    modes, _ = merge(done, plan=bands)
    rows = tuple(r for _, i in done for r in i.diagram.rows)
    lo = min(b.lo_hz for b, _ in done)
    hi = max(b.hi_hz for b, _ in done)
    return Identification(
        modes=modes,
        diagram=StabilisationDiagram(rows, (lo, hi)),
        rate_hz=float(rate_hz),
        n_samples=len(y),
        duration_s=len(y) / rate_hz,
        n_groups=n_groups,
        quality=(),
    )
