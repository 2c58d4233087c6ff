r"""Eigenvalues and the first rows of the eigenvectors of a symmetric banded matrix, in O(n² b).

What it computes
----------------
For a real symmetric matrix T of order n and half-bandwidth b (T_ij = 0 for |i − j| > b), and a number m
of leading rows, :func:`first_rows_eigh` returns the eigenvalues θ (ascending) and the m × n matrix
U = E_mᵀ Y of the first m rows of the orthonormal eigenvectors Y, T = Y diag(θ) Yᵀ. This is what a block
Gauss quadrature needs from its block Jacobi matrix (:mod:`hexbem.modal`): nodes θ_i and rank-one
weights u_i u_iᵀ, u_i the first block row of eigenvector i.

How
---
1. *Band reduction with tracked rows* (:func:`tridiagonalize`): Givens rotations annihilate each column's
   band entries from the bottom and chase the fill ("bulge") b + 1 rows down to the end (the algorithm of
   LAPACK's ``dsbtrd``, Schwarz 1968), S = R T Rᵀ tridiagonal, R orthogonal. Instead of accumulating the n × n
   matrix R, only H = R E_m (n × m) is updated, and only by the rotations that annihilate: those that chase a
   bulge act on rows of H that are still zero (:func:`_reduce`). ≈ 6 n² b + 6 n b m flops, in place of the
   O(n³) of a dense or banded eigensolver with eigenvectors.
2. *Tridiagonal eigenproblem with tracked rows* (:func:`tridiagonal_first_rows`): implicit QL (EISPACK's tql2)
   on S = Z diag(θ) Zᵀ, each of its plane rotations applied to two rows of H, which becomes Zᵀ H = Uᵀ:
   ≈ 6 n² m flops and no n × n array (Golub & Welsch's scheme for Gauss weights, with m rows in place of one).

Since Y = Rᵀ Z, E_mᵀ Y = (R E_m)ᵀ Z = Hᵀ Z. Both steps are backward stable, so θ and Σ_i u_i u_iᵀ f(θ_i)
agree with a dense ``eigh`` to rounding (tests/test_bandeig.py: 1e-12 of the largest entry), and
Σ_i u_i u_iᵀ = Hᵀ H = I_m to rounding (H has orthonormal columns).

Both steps are long sequential loops of small updates: they are compiled with numba (:func:`numba.njit`,
cached on disk after the first call, ≈ 1.5 s) and release the GIL, so concurrent calls run in parallel.
Measured on this 2-core machine (one thread) for the block Jacobi matrix of the half-plane at N = 24, 97
blocks (n = 7081, b = m = 73), one solve, in one sitting: the reduction 5.3 s (6.8 s when every chasing
rotation also rotated H), the QL step 1.9 s (LAPACK's MRRR, ``dstemr``, with its n × n eigenvectors
(0.4 GB) and the product Hᵀ Z, which it replaced: 8.7 s); the dense ``scipy.linalg.eigh`` took 86 s and 0.8 GB.
The fit's four solves (k and k − Δ blocks, two parities) on two threads: 14.4 s against 47.0 s.

>>> rng = np.random.default_rng(1)
>>> A = rng.standard_normal((30, 30)); A = A + A.T
>>> A[np.abs(np.subtract.outer(np.arange(30), np.arange(30))) > 3] = 0.0      # half-bandwidth 3
>>> theta, U = first_rows_eigh(band_storage(A, 3), 2)
>>> w, Y = np.linalg.eigh(A)
>>> bool(np.allclose(theta, w)), U.shape, bool(np.allclose(U @ U.T, np.eye(2)))
(True, (2, 30), True)
>>> bool(np.allclose(np.abs(U), np.abs(Y[:2])))                             # simple eigenvalues: up to sign
True
"""

from __future__ import annotations


import numpy as np
from numba import njit

__all__ = ["band_storage", "block_band_storage", "tridiagonalize", "tridiagonal_first_rows", "first_rows_eigh",
           "QL_MAX_SWEEPS"]


def band_storage(T: np.ndarray, b: int) -> np.ndarray:
    """The lower band of the symmetric (n, n) ``T`` in the layout of :func:`tridiagonalize`: (n, b + 2),
    ``a[j, d] = T[j + d, j]`` for d ≤ b, and a last zero column that holds the fill during the reduction."""
    T = np.asarray(T, dtype=float)
    n = T.shape[0]
    a = np.zeros((n, b + 2))
    for d in range(min(b, n - 1) + 1):
        a[: n - d, d] = np.diagonal(T, -d)
    return a


def block_band_storage(diag, sub) -> tuple[np.ndarray, int]:
    """The band of a block tridiagonal symmetric matrix from its blocks, without forming it.

    ``diag``: k symmetric blocks (b_j, b_j); ``sub``: k − 1 blocks (b_{j+1}, b_j) below the diagonal.
    Returns ``(a, b)``: the storage of :func:`band_storage` and the half-bandwidth b (the largest
    distance of a non-zero entry from the diagonal; the block size when the ``sub`` are upper triangular).
    """
    sizes = [d.shape[0] for d in diag]
    at = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    rows, cols, vals = [], [], []
    for j, D in enumerate(diag):
        r, c = np.tril_indices(sizes[j])
        rows.append(at[j] + r), cols.append(at[j] + c), vals.append(np.asarray(D)[r, c])
    for j, B in enumerate(sub):
        r, c = np.nonzero(np.asarray(B))
        rows.append(at[j + 1] + r), cols.append(at[j] + c), vals.append(np.asarray(B)[r, c])
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    nz = vals != 0.0
    b = int((rows - cols)[nz].max()) if nz.any() else 0
    a = np.zeros((int(at[-1]), b + 2))
    a[cols[nz], (rows - cols)[nz]] = vals[nz]
    return a, b


@njit(cache=True, nogil=True)
def _rotate(a, n, W, p, c, s):    # pragma: no cover (compiled; exercised through tridiagonalize)
    # S ← G S Gᵀ for the rotation G = [[c, s], [−s, c]] in the plane (p, p + 1), on the lower band a[j, d] =
    # S[j + d, j] of width W (band + 1 for the fill).
    q = p + 1
    lo = max(0, q - W)
    for col in range(lo, p):                                     # S[p, col], S[q, col], col < p
        x = a[col, p - col]
        y = a[col, q - col]
        a[col, p - col] = c * x + s * y
        a[col, q - col] = -s * x + c * y
    app = a[p, 0]
    aqp = a[p, 1]
    aqq = a[q, 0]
    a[p, 0] = c * c * app + 2.0 * c * s * aqp + s * s * aqq
    a[q, 0] = s * s * app - 2.0 * c * s * aqp + c * c * aqq
    a[p, 1] = (c * c - s * s) * aqp + c * s * (aqq - app)
    # S[r, p], S[r, q] for q < r ≤ p + W (S[p + W, p]: the fill): contiguous in rows p and q. Taken as two
    # slices, which numba knows not to overlap, so the loop is vectorised (5× faster than indexing a twice).
    hi = min(n - 1, p + W)
    u = a[p, 2:hi - p + 1]
    v = a[q, 1:hi - q + 1]
    for t in range(u.size):
        x = u[t]
        y = v[t]
        u[t] = c * x + s * y
        v[t] = -s * x + c * y


@njit(cache=True, nogil=True)
def _rotate_rows(H, p, c, s):    # pragma: no cover (compiled)
    # H ← G H in the plane (p, p + 1): two contiguous rows, as slices (vectorised, see _rotate)
    u = H[p]
    v = H[p + 1]
    for k in range(u.size):
        x = u[k]
        y = v[k]
        u[k] = c * x + s * y
        v[k] = -s * x + c * y


@njit(cache=True, nogil=True)
def _reduce(a, b, H):    # pragma: no cover (compiled; exercised through tridiagonalize)
    n = a.shape[0]
    W = b + 1
    # Rows of H below ``top`` are still zero: H starts as E_m, and a rotation in the plane (p, p + 1) only mixes
    # rows p and p + 1. Only the rotation that annihilates an entry of column j works on rows ≤ j + b; the ones
    # that chase its bulge lie below every row filled so far, so they would rotate zeros and are skipped there
    # (exactly: the result is bitwise the same). That removes the O(n² m) of tracking, leaving O(n b m).
    top = H.shape[1] - 1
    for j in range(n - 2):
        for i in range(min(j + b, n - 1), j + 1, -1):
            # annihilate S[i, j] in the plane (i − 1, i), then chase the fill S[p + W, p] down by W rows
            col, row = j, i
            while True:
                y = a[col, row - col]
                if y == 0.0:
                    break
                x = a[col, row - 1 - col]
                r = np.hypot(x, y)
                c, s = x / r, y / r
                _rotate(a, n, W, row - 1, c, s)
                if row - 1 <= top:
                    _rotate_rows(H, row - 1, c, s)
                    top = max(top, row)
                a[col, row - col] = 0.0
                col = row - 1
                row = col + W
                if row >= n:
                    break


@njit(cache=True, nogil=True)
def _implicit_ql(d, e, X, max_sweeps):    # pragma: no cover (compiled; exercised through tridiagonal_first_rows)
    # Implicit QL with Wilkinson's shift on the tridiagonal (d, e): d ← eigenvalues, and X ← Zᵀ X for its
    # orthonormal eigenvectors Z by applying every plane rotation to two contiguous rows of X (EISPACK tql2,
    # Bowdler, Martin, Reinsch & Wilkinson 1968). ``e`` has n entries, e[i] = S[i + 1, i] and e[n − 1] = 0;
    # it is overwritten. Returns False if an eigenvalue needs more than ``max_sweeps`` sweeps.
    n = d.shape[0]
    eps = 2.220446049250313e-16
    for l in range(n):
        sweeps = 0
        while True:
            m = l
            while m < n - 1 and abs(e[m]) > eps * (abs(d[m]) + abs(d[m + 1])):
                m += 1
            if m == l:
                break                                            # d[l] has converged
            sweeps += 1
            if sweeps > max_sweeps:
                return False
            g = (d[l + 1] - d[l]) / (2.0 * e[l])
            r = np.hypot(g, 1.0)
            g = d[m] - d[l] + e[l] / (g + (r if g >= 0.0 else -r))
            s, c, p = 1.0, 1.0, 0.0
            i = m - 1
            restart = False
            while i >= l:
                f = s * e[i]
                bb = c * e[i]
                r = np.hypot(f, g)
                e[i + 1] = r
                if r == 0.0:                                     # an exact split: deflate and sweep again
                    d[i + 1] -= p
                    e[m] = 0.0
                    restart = True
                    break
                s, c = f / r, g / r
                g = d[i + 1] - p
                r = (d[i] - g) * s + 2.0 * c * bb
                p = s * r
                d[i + 1] = g + p
                g = c * r - bb
                xi = X[i]                                        # two rows as slices: vectorised
                xj = X[i + 1]
                for k in range(xi.size):
                    x = xj[k]
                    xj[k] = s * xi[k] + c * x
                    xi[k] = c * xi[k] - s * x
                i -= 1
            if restart:
                continue
            d[l] -= p
            e[l] = g
            e[m] = 0.0
    return True


#: Sweeps of implicit QL allowed per eigenvalue (LAPACK's dsteqr allows 30 on average; 2–3 are typical).
QL_MAX_SWEEPS = 50


def tridiagonalize(a: np.ndarray, b: int, m: int):
    """Reduce the banded symmetric matrix in ``a`` (:func:`band_storage`, half-bandwidth ``b``) to tridiagonal.

    Returns ``(d, e, H)``: the diagonal (n,) and off-diagonal (n − 1,) of S = R T Rᵀ and H = R E_m (n, m),
    the first m columns of R (so Hᵀ = E_mᵀ Rᵀ). ``a`` is not modified.
    """
    a = np.array(a, dtype=np.float64, order="C")
    n = a.shape[0]
    if a.ndim != 2 or a.shape[1] != b + 2:
        raise ValueError(f"band storage must have shape (n, b + 2) = (n, {b + 2}), got {a.shape}")
    if not 1 <= m <= n:
        raise ValueError(f"m (tracked rows) must be in [1, {n}], got {m}")
    H = np.zeros((n, m))
    H[np.arange(m), np.arange(m)] = 1.0
    if b > 1 and n > 2:
        _reduce(a, b, H)
    return a[:, 0].copy(), a[: n - 1, 1].copy(), H


def tridiagonal_first_rows(d: np.ndarray, e: np.ndarray, H: np.ndarray):
    """Eigenvalues θ (ascending) of the symmetric tridiagonal S (diagonal ``d`` (n,), off-diagonal ``e`` (n − 1,))
    and Hᵀ Z (m, n), Z its orthonormal eigenvectors, for H (n, m): by implicit QL with the rotations applied to
    H's rows (:func:`_implicit_ql`), ≈ 6 n² m flops, no n × n array; the arguments are not modified.

    Raises :class:`RuntimeError` if QL does not converge (:data:`QL_MAX_SWEEPS` sweeps for one eigenvalue).

    >>> d, e = np.array([2.0, 2.0, 2.0]), np.array([-1.0, -1.0])
    >>> theta, U = tridiagonal_first_rows(d, e, np.eye(3)[:, :1])
    >>> np.round(theta, 12).tolist(), np.round(U ** 2, 12).tolist()      # 2 − √2, 2, 2 + √2; weights ¼, ½, ¼
    ([0.585786437627, 2.0, 3.414213562373], [[0.25, 0.5, 0.25]])
    """
    d = np.array(d, dtype=np.float64)
    n = d.size
    if np.shape(e) != (max(n - 1, 0),) or H.ndim != 2 or H.shape[0] != n:
        raise ValueError(f"expected e of shape ({n - 1},) and H of shape ({n}, m), got {np.shape(e)} and {H.shape}")
    X = np.array(H, dtype=np.float64, order="C")
    if n > 1:
        ee = np.zeros(n)
        ee[: n - 1] = e
        if not _implicit_ql(d, ee, X, QL_MAX_SWEEPS):
            raise RuntimeError(f"implicit QL did not converge within {QL_MAX_SWEEPS} sweeps for one eigenvalue "
                               f"of a tridiagonal matrix of order {n}")
    order = np.argsort(d, kind="stable")
    return d[order], X[order].T.copy()


def first_rows_eigh(a: np.ndarray, m: int, b: int | None = None):
    """Eigenvalues θ (n,), ascending, and the first ``m`` rows U (m, n) of the orthonormal eigenvectors of the
    symmetric banded matrix in ``a`` (:func:`band_storage`; ``b`` defaults to ``a.shape[1] − 2``).

    Both steps are compiled without the GIL and hold no array larger than the band and n × m, so concurrent
    calls on several threads run in parallel.
    """
    b = a.shape[1] - 2 if b is None else int(b)
    d, e, H = tridiagonalize(a, b, m)
    return tridiagonal_first_rows(d, e, H)
