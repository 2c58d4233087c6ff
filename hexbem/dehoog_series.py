"""The accelerated Fourier series of de Hoog, Knight & Stokes: the QD continued fraction, its convergents and
remainder, and the equivalent Padé (Toeplitz) forms, per window. Used by :mod:`hexbem.dehoog`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .doubledouble import _cdd, _cdd_add, _cdd_div, _cdd_mul, _cdd_sub, _cdd_value

# ----------------------------------------------------------------------------
# de Hoog, Knight & Stokes
# ----------------------------------------------------------------------------


def _qd_coefficients(a: np.ndarray) -> np.ndarray:
    """Continued-fraction coefficients d_0..d_2M of sum_k a_k z^k (QD algorithm).

    ``a`` has shape (2M+1, E); the result is complex double-double,
    shape (4, 2M+1, E). Rhombus rules:
    e_r^(i) = q_r^(i+1) - q_r^(i) + e_{r-1}^(i+1),
    q_{r+1}^(i) = q_r^(i+1) e_r^(i+1) / e_r^(i), with d_{2r-1} = -q_r^(0),
    d_{2r} = -e_r^(0).
    """
    K = a.shape[0]
    M = (K - 1) // 2
    A = _cdd(a)
    d = np.zeros((4,) + a.shape)
    d[:, 0] = A[:, 0]
    q = _cdd_div(A[:, 1:], A[:, :-1])
    e = np.zeros_like(q)
    for r in range(1, M + 1):
        e = _cdd_add(_cdd_sub(q[:, 1:], q[:, :-1]), e[:, 1: q.shape[1]])
        d[:, 2 * r - 1] = -q[:, 0]
        d[:, 2 * r] = -e[:, 0]
        if r < M:
            q = _cdd_div(_cdd_mul(q[:, 1: e.shape[1]], e[:, 1:]), e[:, :-1])
    return d


def _convergent_polynomials(d: np.ndarray, orders: Sequence[int]) -> dict:
    """Coefficients (in z) of A_n, B_n of the continued fraction for n in orders.

    A_{-1} = 0, B_{-1} = 1, A_0 = d_0, B_0 = 1,
    A_n = A_{n-1} + d_n z A_{n-2} (same for B). Run in double-double because
    the cancellation between consecutive convergents is severe; the
    resulting coefficients are returned in double, shape (2, L, E) with
    [0] = A and [1] = B, coefficient of z^j at index j.
    """
    n_max = max(orders)
    E = d.shape[2]
    L = n_max // 2 + 2
    prev = np.zeros((4, 2, L, E))
    prev[0, 1, 0] = 1.0
    cur = np.zeros((4, 2, L, E))
    cur[:, 0, 0] = d[:, 0]
    cur[0, 1, 0] = 1.0
    out = {}
    if 0 in orders:
        out[0] = _cdd_value(cur)
    if -1 in orders:
        out[-1] = _cdd_value(prev)
    for n in range(1, n_max + 1):
        zprev = np.zeros_like(prev)
        zprev[:, :, 1:] = prev[:, :, :-1]
        dn = np.broadcast_to(d[:, n][:, None, None, :], zprev.shape)
        prev, cur = cur, _cdd_add(cur, _cdd_mul(dn, zprev))
        if n in orders:
            out[n] = _cdd_value(cur)
    return out


def _dehoog_series(a: np.ndarray, zs: Sequence[np.ndarray], M_list: Sequence[int]) -> list:
    """Accelerated sums sum_{k=0}^{2M} a_k z^k for each M in M_list, at the points zs[i].

    ``a``: (2M_max+1, E) complex; ``zs[i]``: (nt_i,) on the unit circle.
    Returns a list of (nt_i, E) complex arrays. Uses the de Hoog–Knight–Stokes
    remainder A_2M = A_{2M-1} + R A_{2M-2} (same for B) with
    R = -h (1 - sqrt(1 + d_2M z/h^2)) = d_2M z / (h (1 + sqrt(1 + d_2M z/h^2))).
    """
    d = _qd_coefficients(a)
    orders = sorted({n for M in M_list for n in (2 * M - 1, 2 * M - 2)})
    polys = _convergent_polynomials(d, orders)
    dv = _cdd_value(d)
    L = max(p.shape[1] for p in polys.values())
    results = []
    for M, z in zip(M_list, zs):
        powers = z[:, None] ** np.arange(L)[None, :]
        p1, p2 = polys[2 * M - 1], polys[2 * M - 2]
        A1, B1 = powers[:, : p1.shape[1]] @ p1[0], powers[:, : p1.shape[1]] @ p1[1]
        A2, B2 = powers[:, : p2.shape[1]] @ p2[0], powers[:, : p2.shape[1]] @ p2[1]
        zc = z[:, None]
        h = 0.5 * (1.0 + (dv[2 * M - 1] - dv[2 * M])[None, :] * zc)
        x = dv[2 * M][None, :] * zc
        R = x / (h * (1.0 + np.sqrt(1.0 + x / h**2)))
        results.append((A1 + R * A2) / (B1 + R * B2))
    return results


def _bordered_pade(a: np.ndarray, M: int):
    """Denominators of the [M-1/M-1] and [M-1/M] Padé forms of sum_k a_k z^k, B(0) = 1.

    ``a``: (K, E) with K >= 2M. The [M-1/M] system
    sum_{j=1..M} b_j a_{k-j} = -a_k, k = M..2M-1, has the [M-1/M-1] system
    (k = M..2M-2, j = 1..M-1) as its leading block, so one batched LU
    with partial pivoting of that (M-1)x(M-1) Toeplitz block, applied to
    two right-hand sides (its own and the border column), gives both by
    bordering. LU with pivoting is backward stable; as accurate here as the
    QD table in double-double (tests/test_ilt.py). Returns ``b2`` (M, E)
    and ``b1`` (M+1, E), coefficient of z^j at index j.
    """
    E = a.shape[1]
    n = M - 1
    i = np.arange(n)
    C = np.moveaxis(a[M - 1 + i[:, None] - i[None, :]], -1, 0)  # (E, n, n): a_{M-1+i-j}
    rhs = np.empty((E, n, 2), dtype=complex)
    rhs[:, :, 0] = -a[M: 2 * M - 1].T  # -a_{M+i}
    rhs[:, :, 1] = a[:n].T  # border column a_i (j = M)
    try:
        sol = np.linalg.solve(C, rhs)
    except np.linalg.LinAlgError:
        sol = np.full((E, n, 2), np.nan, dtype=complex)
        for e in range(E):  # isolate the singular entries; rare
            try:
                sol[e] = np.linalg.solve(C[e], rhs[e])
            except np.linalg.LinAlgError:
                pass
    x2, y = sol[:, :, 0], sol[:, :, 1]
    r = a[2 * M - 2 - i].T  # border row (k = 2M-1): a_{2M-1-j}, j = 1..M-1
    xi = (-a[2 * M - 1] - np.einsum("ej,ej->e", r, x2)) / (a[M - 1] - np.einsum("ej,ej->e", r, y))
    ones = np.ones((1, E), dtype=complex)
    b2 = np.concatenate([ones, x2.T])
    b1 = np.concatenate([ones, (x2 - xi[:, None] * y).T, xi[None, :]])
    return b2, b1


def _pade(a: np.ndarray, L: int, N: int):
    """[L/N] Padé form of sum_k a_k z^k with B(0) = 1, batched over entries.

    ``a``: (K, E). Solves sum_{j=1..N} b_j a_{k-j} = -a_k, k = L+1..L+N by
    LU with pivoting. Returns numerator (L+1, E) and denominator (N+1, E).
    Used where the bordered form (:func:`_bordered_pade`) breaks down.
    """
    E = a.shape[1]
    apad = np.concatenate([np.zeros((N, E), dtype=a.dtype), a])  # a_{-N}..a_{K-1}
    rows = np.arange(L + 1, L + N + 1)[:, None] - np.arange(1, N + 1)[None, :]
    C = np.moveaxis(apad[rows + N], -1, 0)  # (E, N, N)
    rhs = -a[L + 1: L + N + 1].T[..., None]  # (E, N, 1)
    b = np.empty((E, N), dtype=complex)
    try:
        b[:] = np.linalg.solve(C, rhs)[..., 0]
    except np.linalg.LinAlgError:
        for e in range(E):  # isolate the singular entries; rare
            try:
                b[e] = np.linalg.solve(C[e], rhs[e])[:, 0]
            except np.linalg.LinAlgError:
                b[e] = np.nan
    den = np.concatenate([np.ones((1, E), dtype=complex), b.T])  # (N+1, E)
    return _numerator(a, den, L), den


def _remainder_sum(n1, b1, n2, b2, d2M1, d2M, powers, zc, M):
    """(A_{2M-1} + R A_{2M-2}) / (B_{2M-1} + R B_{2M-2}) with the de Hoog remainder R."""
    A1, B1 = powers[:, :M] @ n1, powers[:, : M + 1] @ b1
    A2, B2 = powers[:, :M] @ n2, powers[:, :M] @ b2
    h = 0.5 * (1.0 + (d2M1 - d2M)[None, :] * zc)
    x = d2M[None, :] * zc
    R = x / (h * (1.0 + np.sqrt(1.0 + x / h**2)))
    return (A1 + R * A2) / (B1 + R * B2)


def _numerator(a: np.ndarray, b: np.ndarray, L: int) -> np.ndarray:
    """Numerator coefficients sum_{j<=k} b_j a_{k-j}, k = 0..L, of a Padé form with denominator b."""
    N = b.shape[0] - 1
    out = np.zeros((L + 1, a.shape[1]), dtype=complex)
    for j in range(min(N, L) + 1):
        out[j:] += b[j] * a[: L + 1 - j]
    return out


def _dehoog_series_toeplitz(a: np.ndarray, zs: Sequence[np.ndarray], M_list: Sequence[int],
                            chunk: int = 256) -> list:
    """Same as :func:`_dehoog_series`, with the convergents from Padé solves.

    A_{2M-1}/B_{2M-1} = [M-1/M] and A_{2M-2}/B_{2M-2} = [M-1/M-1], both from
    one bordered LU (:func:`_bordered_pade`). The remainder needs d_{2M-1}
    and d_2M: d_{2M-1} is the difference of the z^1 coefficients of the two
    denominators (B_n - B_{n-1} = d_n z B_{n-2}, B(0) = 1), and
    d_2M = -rho_{2M-1}/rho_{2M-2}, where rho_n is the leading coefficient
    of the residual a(z) B_n(z) - A_n(z) = rho_n z^{n+1} + ... (from
    r_n = r_{n-1} + d_n z r_{n-2}). Entries are processed in chunks to bound
    the memory of the (E, M, M) systems.

    Bordering needs the [M-1/M-1] block to be well conditioned; where the
    Padé table is (nearly) degenerate there and the result is not finite,
    those entries are redone with separate pivoted LU solves of the
    [M-1/M], [M-1/M-1] and [M/M] systems (d_2M from the [M/M] denominator).
    """
    E = a.shape[1]
    out = [np.empty((z.size, E), dtype=complex) for z in zs]
    L = max(M_list) + 1
    all_powers = [z[:, None] ** np.arange(L)[None, :] for z in zs]
    for lo in range(0, E, chunk):
        ac = a[:, lo: lo + chunk]
        for i, M in enumerate(M_list):
            powers, zc = all_powers[i], zs[i][:, None]
            b2, b1 = _bordered_pade(ac, M)
            n1 = _numerator(ac, b1, M - 1)
            n2 = _numerator(ac, b2, M - 1)
            d2M1 = b1[1] - b2[1]
            rho1 = np.einsum("je,je->e", b1, ac[2 * M - np.arange(M + 1)])
            rho2 = np.einsum("je,je->e", b2, ac[2 * M - 1 - np.arange(M)])
            with np.errstate(all="ignore"):
                d2M = -rho1 / rho2
                val = _remainder_sum(n1, b1, n2, b2, d2M1, d2M, powers, zc, M)
            bad = ~np.all(np.isfinite(val), axis=0)
            if np.any(bad):
                ab = ac[:, bad]
                n1, b1 = _pade(ab, M - 1, M)
                n2, b2 = _pade(ab, M - 1, M - 1)
                _, b0 = _pade(ab, M, M)
                with np.errstate(all="ignore"):
                    val[:, bad] = _remainder_sum(n1, b1, n2, b2, b1[1] - b2[1], b0[1] - b1[1],
                                                 powers, zc, M)
            out[i][:, lo: lo + chunk] = val
    return out


