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
   matrix R, only H = R E_m (n × m) is updated, two rows of length m per rotation: ≈ 6 n² b + 3 n² m flops
   in place of the O(n³) of a dense or banded eigensolver with eigenvectors.
2. *Tridiagonal eigenproblem* S = Z diag(θ) Zᵀ by LAPACK's MRRR (``dstemr`` via
   :func:`scipy.linalg.eigh_tridiagonal`), O(n²); then U = Hᵀ Z (one GEMM, 2 m n²).

Since Y = Rᵀ Z, E_mᵀ Y = (R E_m)ᵀ Z = Hᵀ Z. Both steps are backward stable, so θ and Σ_i u_i u_iᵀ f(θ_i)
agree with a dense ``eigh`` to rounding (tests/test_bandeig.py: 1e-13 of the largest entry), and
Σ_i u_i u_iᵀ = Hᵀ H = I_m to rounding (H has orthonormal columns).

The rotations are a long sequential loop of small scalar updates: they are compiled with numba
(:func:`numba.njit`, cached on disk after the first call, ≈ 1.5 s). Measured on this 2-core machine
(one BLAS thread) for the block Jacobi matrix of the half-plane at N = 24, 97 blocks (n = 7081, b = m = 73):
dense ``scipy.linalg.eigh`` (``evd``) 86 s and 0.8 GB (T and Y); this module 20–30 s (the reduction 10–20 s as
the machine's speed drifts, 5 s of it for the tracked rows; MRRR 10 s), its largest array MRRR's n × n Z
(0.4 GB). At N = 48 (n = 14065, b = 145) the flops say ≈ 8× for the reduction and ≈ 4× for MRRR; measured
(validation/bench_scale.py) the fit's four solves on two threads took 485 s together.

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

import contextlib

import numpy as np
import scipy.linalg as sla
from numba import njit

__all__ = ["band_storage", "block_band_storage", "tridiagonalize", "tridiagonal_first_rows", "first_rows_eigh"]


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
def _rotate(a, n, W, p, c, s, H):    # pragma: no cover (compiled; exercised through tridiagonalize)
    # S ← G S Gᵀ for the rotation G = [[c, s], [−s, c]] in the plane (p, p + 1), on the lower band a[j, d] =
    # S[j + d, j] of width W (band + 1 for the fill); and H ← G H.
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
    hi = min(n - 1, p + W)
    for r in range(q + 1, hi + 1):                               # S[r, p], S[r, q], r > q (S[p + W, p]: the fill)
        x = a[p, r - p]
        y = a[q, r - q]
        a[p, r - p] = c * x + s * y
        a[q, r - q] = -s * x + c * y
    for k in range(H.shape[1]):
        x = H[p, k]
        y = H[q, k]
        H[p, k] = c * x + s * y
        H[q, k] = -s * x + c * y


@njit(cache=True, nogil=True)
def _reduce(a, b, H):    # pragma: no cover (compiled; exercised through tridiagonalize)
    n = a.shape[0]
    W = b + 1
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
                _rotate(a, n, W, row - 1, x / r, y / r, H)
                a[col, row - col] = 0.0
                col = row - 1
                row = col + W
                if row >= n:
                    break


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
    """Eigenvalues θ (ascending) of the tridiagonal S (diagonal ``d``, off-diagonal ``e``) and Hᵀ Z, Z its
    orthonormal eigenvectors (MRRR, ``dstemr``). Its largest array is Z (n × n)."""
    if d.size == 1:
        return d.copy(), H.T.copy()
    theta, Z = sla.eigh_tridiagonal(d, e, lapack_driver="stemr", check_finite=False)
    return theta, H.T @ Z


def first_rows_eigh(a: np.ndarray, m: int, b: int | None = None, lock=None):
    """Eigenvalues θ (n,), ascending, and the first ``m`` rows U (m, n) of the orthonormal eigenvectors of the
    symmetric banded matrix in ``a`` (:func:`band_storage`; ``b`` defaults to ``a.shape[1] − 2``).

    ``lock``: a :class:`threading.Lock` shared by threads that call this concurrently. The band reduction
    runs without the GIL and in parallel; the tridiagonal step (which holds the GIL and an n × n array)
    runs under the lock, one at a time, so that concurrent calls hold at most one n × n array.
    """
    b = a.shape[1] - 2 if b is None else int(b)
    d, e, H = tridiagonalize(a, b, m)
    with lock or contextlib.nullcontext():
        return tridiagonal_first_rows(d, e, H)
