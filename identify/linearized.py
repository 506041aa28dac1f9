"""First-order delete-one-sub-block changes of the modes, from the nominal realisation. [2, 3]

The jackknife of ``uncertainty.py`` needs, for every sub-block ``j`` and every mode, the change
``theta(H_(-j)) - theta(H)`` of the mode's frequency and damping when the sub-block is left out.
Re-running the whole chain per replicate (SVD, shift least squares, eigenvalues, pole matching)
costs one eigenproblem per order and replicate, and a replicate pole that jumps to a neighbour
gives an outlier. Here the change is evaluated to first order in ``dH = H_(-j) - H``, as [2, 3] do
analytically, with the nominal realisation's own quantities:

1. observability in the nominal state coordinates: with ``H V_k^T = U_k S_k`` (``V_k`` the nominal
   leading right singular vectors), ``O_j = H_(-j) V_k^T S_k^-1/2`` equals ``O = U_k S_k^1/2`` for
   ``H_(-j) = H`` and spans the perturbed leading subspace to first order (the range of
   ``(H + dH) V_k^T`` is ``U_k + dH V_k^T S_k^-1`` + second order); the poles depend only on that
   subspace, so no SVD per replicate;
2. ``A_j`` of each order from the shift equation of ``O_j`` (one QR of the largest order gives
   every order, as in ``realization.realize_ssi``);
3. the eigenvalue of each selected pole moved to first order, ``d mu_k = (Psi^-1 (A_j - A) Psi)_kk``
   (``Psi`` the nominal eigenvectors), so no eigenproblem per replicate and no pole matching: the
   replicate pole is the nominal pole moved, never a neighbour;
4. ``mu + d mu`` through the same pole conversion (``flutterwatch.predictor.poles``) as the estimate.

All replicates and all orders are evaluated at once: per order only its eigenvectors and two
vectors per pole (``alpha``, ``beta`` below), padded to the largest order and stacked, so that the
changes of every pole and sub-block are a few products. A mode's change per replicate is the median
over its orders (as ``uncertainty.mode_deltas``). For the delete-one changes of a smooth statistic
this is the first-order result the jackknife approximates (derivation in ``uncertainty.py``);
measured on the BAH wing: the same standard deviations as the full replicates within a few %.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from flutterwatch.identify.covariance import CovarianceGroups
from flutterwatch.identify.realization import OrderPoles, block_hankel, solve_triangular
from flutterwatch.identify.stabilisation import ModeMembers
from flutterwatch.predictor.errors import ComputationError
from flutterwatch.predictor.poles import continuous_from_discrete, modal_parameters


def _hankels_without_each(groups: CovarianceGroups, rows: int) -> NDArray[np.float64]:
    """Block Hankel matrices of the covariances with each sub-block left out, (n_g, rp, rr)."""
    s_all, c_all, sy_all, n_all = (
        groups.sums.sum(0),
        groups.pairs.sum(0),
        groups.sum_y.sum(0),
        groups.n.sum(),
    )
    s = s_all[None] - groups.sums  # (n_g, L+1, p, r)
    c = c_all[None] - groups.pairs  # (n_g, L+1)
    m = (sy_all[None] - groups.sum_y) / (n_all - groups.n)[:, None]  # (n_g, p)
    refs = list(groups.references)
    r = s / c[:, :, None, None] - (m[:, :, None] * m[:, None, refs])[:, None]  # [1]
    g, p, q = r.shape[0], r.shape[2], r.shape[3]
    # block (a, b) = r[:, a + b + 1]: a strided view of the lags, one copy by the reshape
    s0, s1, s2, s3 = r.strides
    view = np.lib.stride_tricks.as_strided(
        r[:, 1:], shape=(g, rows, p, rows, q), strides=(s0, s1, s2, s1, s3), writeable=False
    )
    return view.reshape(g, rows * p, rows * q)


def _real_times(a: NDArray[np.float64], b: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``a @ b`` for a real ``a`` and a complex ``b`` as two real products (numpy's mixed product
    copies ``a`` to complex first: measured ~2x slower here)."""
    return a @ b.real + 1j * (a @ b.imag)


def _eigenvectors(a: NDArray, mus: NDArray) -> tuple[NDArray, NDArray]:
    """Right (columns) and left (rows, ``w_k v_k = 1``) eigenvectors of ``a`` for its known
    eigenvalues ``mus``, by two steps of inverse iteration each (the shift is exact to rounding),
    all eigenvalues at once (stacked solves)."""
    n = a.shape[0]
    shift = a[None] - mus[:, None, None] * np.eye(n)[None]  # (K, n, n)
    start = np.broadcast_to(np.ones(n) / np.sqrt(n), (len(mus), n))[..., None]  # (K, n, 1)

    def two_steps(m: NDArray) -> NDArray:
        v = np.linalg.solve(m, start)
        v = np.linalg.solve(m, v / np.linalg.norm(v, axis=1, keepdims=True))
        return v[..., 0]  # (K, n)

    v = two_steps(shift)
    w = two_steps(np.swapaxes(shift, 1, 2))
    w = w / np.sum(w * v, axis=1, keepdims=True)
    return v.T.copy(), w


def _nominal_eigenvectors(
    op: OrderPoles, poles: Sequence[int], s: NDArray
) -> tuple[NDArray, NDArray] | tuple[None, None]:
    """Right (columns) and left (rows, ``w_k v_k = 1``) eigenvectors of the nominal ``A`` in the
    ``O = U_n`` basis for ``poles``, from the realisation's own eigenvectors (``O = U_n S^1/2``:
    ``A_U = D A D^-1`` with ``D = S^1/2``, so ``v_U = D v`` and ``w_U = w D^-1``); ``poles``
    are indices into ``op.poles``. (None, None) when the realisation kept none."""
    if op.real_eigenvectors is None or op.kept is None:
        return None, None
    j = op.kept[np.asarray(poles, dtype=np.intp)]
    vr = op.real_eigenvectors  # psi = vr T, T = [[1, 1], [i, -i]] on each pair (j, j + 1)
    # rows j and j + 1 of vr^-1 only: vr^T x = e (one real LU, 2K right-hand sides); the row j
    # of psi^-1 = T^-1 vr^-1 is (row j - i row j+1) / 2
    nk = len(j)
    unit = np.zeros((vr.shape[0], 2 * nk))
    unit[j, np.arange(nk)] = 1.0
    unit[j + 1, nk + np.arange(nk)] = 1.0
    try:
        inv_rows = np.linalg.solve(vr.T, unit).T
    except np.linalg.LinAlgError:
        return None, None
    left = 0.5 * (inv_rows[:nk] - 1j * inv_rows[nk:])
    d = np.sqrt(s)
    right = vr[:, j] + 1j * vr[:, j + 1]
    return d[:, None] * right, left / d[None, :]


def _gram_solve(gram: NDArray, chol: NDArray | None, n: int, b: NDArray) -> NDArray:
    """``gram[:n, :n]^-1 b`` for a complex ``b``: by the leading block of the Cholesky factor
    ``chol`` (two triangular solves of the real and imaginary parts), else by LU."""
    if chol is None:
        return np.linalg.solve(gram[:n, :n], b)
    k = b.shape[1]
    rhs = np.concatenate([b.real, b.imag], axis=1)
    try:
        y = solve_triangular(chol[:n, :n], rhs, lower=True)
        y = solve_triangular(chol[:n, :n], y, lower=True, trans=True)
    except ComputationError as exc:
        raise np.linalg.LinAlgError(f"singular Gram block ({exc})") from None
    return y[:, :k] + 1j * y[:, k:]


def _order_vectors(
    op: OrderPoles,
    kks: Sequence[int],
    u: NDArray,
    s: NDArray,
    gram: NDArray,
    chol: NDArray | None,
    p: int,
    dt: float,
) -> tuple[NDArray, NDArray] | None:
    """One order's right eigenvectors ``v`` (n, K) of its wanted poles ``kks`` and the vectors
    ``c = (X^T X)^-1 w^T`` (n, K) of their left ones ``w``, in the ``O = U_n`` basis; None when
    a solve is singular (the order is then skipped). ``_all_order_vectors`` does every order
    at once; this is its fallback, order by order.

    With ``X A = Y`` the shift equation of the nominal subspace (``X = U_n[:-p]``,
    ``Y = U_n[p:]``): ``d(X^+ Y) = X^+ (dY - dX A) + (X^T X)^-1 dX^T (I - X X^+) Y``, and with
    ``A v = mu v``, ``d mu = (w X^+)(dY v - mu dX v) + r^T dX c``, ``r = Y v - mu X v``; also
    ``(w X^+)^T = X c``.
    """
    n = op.order
    mus = np.exp(op.poles[list(kks)] * dt)
    try:
        right, left = _nominal_eigenvectors(op, kks, s[:n])
        if right is None:
            x = u[:-p, :n]
            a_n = np.linalg.solve(gram[:n, :n], x.T @ u[p:, :n])  # X^+ Y
            right, left = _eigenvectors(a_n, mus)
        return right, _gram_solve(gram, chol, n, left.T)
    except np.linalg.LinAlgError:
        return None


def _stack_order_vectors(
    found: Sequence[tuple[int, tuple[NDArray, NDArray]]], k: int
) -> tuple[NDArray, NDArray, NDArray] | None:
    """``_order_vectors``' results padded to ``k`` rows and side by side: (k, Q), (k, Q) and
    each column's order (Q,); None when there are none."""
    if not found:
        return None
    n_q = sum(v[0].shape[1] for _, v in found)
    right, c = np.zeros((k, n_q), dtype=complex), np.zeros((k, n_q), dtype=complex)
    order_of = np.zeros(n_q, dtype=np.int64)
    col = 0
    for n, (v, cv) in found:
        nk = v.shape[1]
        right[:n, col : col + nk], c[:n, col : col + nk] = v, cv
        order_of[col : col + nk] = n
        col += nk
    return right, c, order_of


def _all_order_vectors(
    orders: Sequence[int],
    by_order: dict[int, OrderPoles],
    kks_of: dict[int, list[int]],
    s: NDArray,
    gram: NDArray,
    k: int,
) -> tuple[NDArray, NDArray, NDArray] | None:
    """``_order_vectors`` of every order at once, as ``_stack_order_vectors`` returns them:
    each order's two solves (the rows of ``vr^-1`` of its poles, and the leading Gram block)
    padded to ``k`` with an identity block and stacked, one batched solve each (a block
    diagonal matrix: the padding changes nothing; one order at a time cost ~25 small numpy
    calls). None when there are no orders, an order has no LAPACK eigenvectors, or a solve
    is singular (then ``_order_vectors``, order by order)."""
    if not orders or any(by_order[n].real_eigenvectors is None for n in orders):
        return None
    n_k = [len(kks_of[n]) for n in orders]
    top, n_o, n_q = max(n_k), len(orders), sum(n_k)
    vr_t = np.broadcast_to(np.eye(k), (n_o, k, k)).copy()
    unit = np.zeros((n_o, k, 2 * top))
    gram_n = vr_t.copy()
    order_of = np.repeat(np.asarray(orders, dtype=np.int64), n_k)
    rows_j = []
    for o, n in enumerate(orders):
        op = by_order[n]
        vr_t[o, :n, :n] = op.real_eigenvectors.T
        gram_n[o, :n, :n] = gram[:n, :n]
        j = op.kept[np.asarray(kks_of[n], dtype=np.intp)]
        # psi = vr T, T = [[1, 1], [i, -i]] on each pair (j, j + 1): the row j of psi^-1 is
        # (row j - i row j+1) / 2 of vr^-1, and vr^T x = e gives those rows
        unit[o, j, np.arange(len(j))] = 1.0
        unit[o, j + 1, top + np.arange(len(j))] = 1.0
        rows_j.append(j)
    try:
        inv = np.linalg.solve(vr_t, unit)  # (n_o, k, 2 top): columns = rows of vr^-1
    except np.linalg.LinAlgError:
        return None
    d = np.sqrt(s[:k])
    flat = inv.transpose(1, 0, 2).reshape(k, -1)  # (k, n_o 2 top)
    # each pole's column among the orders' blocks of 2 top (its row j's; row j+1's is top on)
    slot = np.concatenate([np.arange(nk) + o * 2 * top for o, nk in enumerate(n_k)])
    left = 0.5 * (flat[:, slot] - 1j * flat[:, slot + top]) / d[:, None]  # (k, Q) = w^T
    # (O = U_n S^1/2: A_U = D A D^-1 with D = S^1/2, so v_U = D v and w_U = w D^-1)
    right = np.zeros((k, n_q), dtype=complex)
    at = 0
    for o, n in enumerate(orders):
        vr, j = by_order[n].real_eigenvectors, rows_j[o]
        right[:n, at : at + len(j)] = d[:n, None] * (vr[:, j] + 1j * vr[:, j + 1])
        at += len(j)
    # c = (X^T X)_n^-1 w^T, real and imaginary parts as right-hand sides of the padded blocks
    rhs = np.zeros((k, n_o * 2 * top))
    rhs[:, slot], rhs[:, slot + top] = left.real, left.imag
    try:
        cs = np.linalg.solve(gram_n, rhs.reshape(k, n_o, 2 * top).transpose(1, 0, 2))
    except np.linalg.LinAlgError:
        return None
    cs_flat = cs.transpose(1, 0, 2).reshape(k, -1)
    return right, cs_flat[:, slot] + 1j * cs_flat[:, slot + top], order_of


def first_order_deltas(
    groups: CovarianceGroups,
    block_rows: int,
    vt: NDArray,
    realised: Sequence[OrderPoles],
    modes: Sequence[ModeMembers],
    n_channels: int,
    dt: float,
    basis_size: int | None = None,
) -> tuple[NDArray, NDArray]:
    """Changes of each mode's frequency [Hz] and damping [-] with each sub-block left out.

    Parameters
    ----------
    groups : the sub-block sums (the replicates leave out one group each)
    block_rows : block rows of the Hankel matrix
    vt : the nominal Hankel matrix's right singular vectors (rows)
    realised : nominal poles per order (indexed as ``ModeMembers.members``)
    modes : the modes whose changes are wanted
    n_channels : p
    dt : sample interval of the decimated data [s]
    basis_size : leading singular vectors kept (``k``, at least the largest order wanted;
        default the largest order wanted)

    Returns
    -------
    df, dz : shape (n_modes, n_groups); nan where a mode's orders could not be evaluated
    """
    n_g = groups.n_groups
    df = np.full((len(modes), n_g), np.nan)
    dz = np.full((len(modes), n_g), np.nan)
    need = sorted({realised[i].order for m in modes for i, _ in m.members})
    if not need or n_g < 2:
        return df, dz
    k = min(max(max(need), basis_size or 0), vt.shape[0])
    p = n_channels
    basis = vt[:k].T  # (cols, k)
    w0 = block_hankel(groups.covariances(None), block_rows) @ basis  # U_k S_k
    s = np.linalg.norm(w0, axis=0)
    if not np.all(s > 0):
        return df, dz
    u = w0 / s
    e = (_hankels_without_each(groups, block_rows) @ basis) - w0[None]  # dH V_k^T, (n_g, rows, k)
    f = np.swapaxes(u, 0, 1)[None] @ e  # U_k^T dH V_k^T (n_g, k, k)
    g = e - u[None] @ f  # outside range(U_k)
    gram = u[:-p].T @ u[:-p]  # X^T X of every order: its leading blocks
    # first-order change of the leading n left singular subspace [2, 3]: the part outside
    # range(U_k), g[:, :, :n] / s_n, and the coupling of singular vector i < n with j in
    # n .. k-1 (within n: a rotation, no change of the poles),
    #   coup[j, i] = (s_i f[j, i] + s_j f[i, j]) / (s_i^2 - s_j^2),
    # kept for all pairs; order n uses its block j >= n > i (masks below)
    with np.errstate(divide="ignore", invalid="ignore"):
        coup = (s[None, None, :] * f + s[None, :, None] * np.swapaxes(f, 1, 2)) / (
            s[None, :] ** 2 - s[:, None] ** 2
        )[None]
    finite = np.isfinite(coup).all(axis=0)  # (k, k): not on the diagonal, nor where s_i = s_j
    coup[:, ~finite] = 0.0
    bad = ~finite  # an order whose block j >= n > i holds such a pair is skipped
    np.fill_diagonal(bad, False)
    wanted: dict[int, set[int]] = {}  # order -> indices of its wanted poles
    for mode in modes:
        for i, kk in mode.members:
            wanted.setdefault(realised[i].order, set()).add(int(kk))
    by_order = {realised[i].order: realised[i] for m in modes for i, _ in m.members}
    # per order and pole: d mu = alpha^T dU_n v + beta^T dU_n c (derivation in
    # ``_order_vectors``), with the vectors of every order padded to k and stacked, so that the
    # changes of all orders and all sub-blocks are a few products at once
    usable = [n for n in need if not (n < k and bad[n:, :n].any())]
    kks_of = {n: sorted(wanted[n]) for n in usable}
    vectors = _all_order_vectors(usable, by_order, kks_of, s, gram, k)
    if vectors is None:  # a singular eigenvector or Gram block: order by order, skipping those
        try:  # the Gram blocks' Cholesky factors: the leading blocks of gram's
            chol = np.linalg.cholesky(gram)
        except np.linalg.LinAlgError:
            chol = None
        vectors = _stack_order_vectors(
            [
                (n, v)
                for n in usable
                if (v := _order_vectors(by_order[n], kks_of[n], u, s, gram, chol, p, dt))
                is not None
            ],
            k,
        )
    per_order: dict[int, dict[complex, tuple[NDArray, complex]]] = {}
    if vectors is not None:
        right, c, order_of = vectors  # (k, Q), (k, Q), (Q,)
        used = dict.fromkeys(order_of.tolist())  # the orders, in column order
        poles = np.concatenate([by_order[n].poles[kks_of[n]] for n in used])
        mus = np.exp(poles * dt)  # discrete eigenvalues of the nominal A
        rows_p, n_q = u.shape[0], len(mus)
        av = _real_times(u[:-p], c)  # X c (rows - p, Q): X = U_n[:-p], c zero from n on
        uv = _real_times(u, right)  # U_n v: X v and Y v are its rows shifted by p
        r = uv[p:] - uv[:-p] * mus[None]  # (rows - p, Q)
        # dX = dU[:-p], dY = dU[p:]: (w X^+) dY v - mu (w X^+) dX v = alpha^T dU v with
        # alpha = [0; av] - mu [av; 0], and r^T dX c = beta^T dU c with beta = [r; 0]
        a_all = np.zeros((rows_p, 2 * n_q), dtype=complex)  # alpha and beta of each pole
        a_all[p:, :n_q] += av
        a_all[:-p, :n_q] -= av * mus[None]
        a_all[:-p, n_q:] = r
        w_all = np.concatenate([right, c], axis=1)  # (k, 2Q): v and c, zero from their order on
        out = np.arange(k)[:, None] >= np.tile(order_of, 2)[None, :]  # singular vectors j >= n
        # dU_n w = g[:, :, :n] (w / s_n) + U_{n..k} (coup w)_{n..k}; the zero padding of w
        # keeps i < n, the mask j >= n
        gw = _real_times(g.reshape(-1, k), w_all / s[:, None]).reshape(n_g, rows_p, -1)
        inside = np.einsum("rq,grq->gq", a_all, gw)
        ua = (u.T @ a_all.real + 1j * (u.T @ a_all.imag)) * out  # (k, 2Q)
        cw = _real_times(coup.reshape(-1, k), w_all).reshape(n_g, k, -1)
        coupled = np.einsum("jq,gjq->gq", ua, cw)
        total = inside + coupled  # (n_g, 2Q)
        dmu = total[:, :n_q] + total[:, n_q:]  # [3]
        for q in range(n_q):
            per_order.setdefault(int(order_of[q]), {})[complex(poles[q])] = (
                mus[q] + dmu[:, q],
                complex(mus[q]),
            )
    # every member's nominal and moved poles through the pole conversion at once
    rows_of: list[list[int]] = []
    nominal_poles, moved_mus = [], []
    for mode in modes:
        rows_of.append([])
        for i, kk in mode.members:
            full = realised[i]
            got = per_order.get(full.order, {}).get(complex(full.poles[kk]))
            if got is None:
                continue
            rows_of[-1].append(len(moved_mus))
            nominal_poles.append(complex(full.poles[kk]))
            moved_mus.append(got[0])
    if moved_mus:
        nominal = modal_parameters(np.array(nominal_poles))
        moved = modal_parameters(continuous_from_discrete(np.array(moved_mus), dt))
        d_f = (moved.frequency_rad_s - nominal.frequency_rad_s[:, None]) / (2 * np.pi)
        d_z = moved.damping_ratio - nominal.damping_ratio[:, None]
        for m, (mode, rows_m) in enumerate(zip(modes, rows_of)):
            if rows_m and 2 * len(rows_m) >= len(mode.members):
                df[m] = np.median(d_f[rows_m], axis=0)
                dz[m] = np.median(d_z[rows_m], axis=0)
    return df, dz
