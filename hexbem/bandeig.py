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
1. *Band reduction with tracked rows* (:func:`tridiagonalize`): Householder reflectors annihilate each column
   below its first sub-diagonal and chase the bulge they create b rows at a time to the end of the matrix
   (Lang 1993; the band-to-tridiagonal stage of SBR, Bischof, Lang & Sun 2000): S = R T Rᵀ tridiagonal, R
   orthogonal. Instead of accumulating the n × n matrix R, only H = R E_m (n × m) is updated, and only by the
   reflectors that annihilate a column: those that chase a bulge act on rows of H that are still zero.
   ≈ 6 n² b + 4 n b m flops, in place of the O(n³) of a dense or banded eigensolver with eigenvectors. Every
   step is a rank-one update of a b × b block, stored by rows: vector operations on contiguous slices.
2. *Tridiagonal eigenproblem with tracked rows* (:func:`tridiagonal_first_rows`): implicit QL (EISPACK's tql2)
   on S = Z diag(θ) Zᵀ, each of its plane rotations applied to two rows of H, which becomes Zᵀ H = Uᵀ:
   ≈ 6 n² m flops and no n × n array (Golub & Welsch's scheme for Gauss weights, with m rows in place of one).

Since Y = Rᵀ Z, E_mᵀ Y = (R E_m)ᵀ Z = Hᵀ Z. Both steps are backward stable, so θ and Σ_i u_i u_iᵀ f(θ_i)
agree with a dense ``eigh`` to rounding (tests/test_bandeig.py: 1e-12 of the largest entry), and
Σ_i u_i u_iᵀ = Hᵀ H = I_m to rounding (H has orthonormal columns).

Both steps are long sequential loops of small updates: they are compiled with numba (:func:`numba.njit`,
cached on disk after the first call, ≈ 3 s) and release the GIL, so concurrent calls run in parallel.
Measured on this 2-core machine (one thread) for the block Jacobi matrix of the half-plane with 97 blocks,
one solve, each pair in one sitting:

=====  ======  ===  ==============================  ======================================  ============
N      n       b    reduction: Householder / Givens  tridiagonal: QL / unbatched QL / MRRR   dense eigh
=====  ======  ===  ==============================  ======================================  ============
24     7081    73   1.8 / 4.0 s                      1.7–4.4 / 1.7–4.6 / 8.7 s               86 s, 0.8 GB
48     14065   145  23–27 / 72 s                     15 / 45 s / —                           —
=====  ======  ===  ==============================  ======================================  ============

(Givens: the same chase by plane rotations, LAPACK ``dsbtrd``'s scheme, which this replaced; its update of a
column of the band is a strided loop. Unbatched QL: each sweep applied to H at once, which streams H once per
sweep; at N = 24 H fits the cache and batching makes no measurable difference within this machine's drift.
MRRR, ``dstemr``, needs the n × n eigenvectors: 0.4 GB at N = 24.)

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
    """The lower band of the symmetric (n, n) ``T`` in the layout of :func:`tridiagonalize`: (n, b + 1),
    ``a[j, d] = T[j + d, j]`` for d ≤ b (LAPACK's lower band storage, transposed)."""
    T = np.asarray(T, dtype=float)
    n = T.shape[0]
    a = np.zeros((n, b + 1))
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
    a = np.zeros((int(at[-1]), b + 1))
    a[cols[nz], (rows - cols)[nz]] = vals[nz]
    return a, b


# The kernels below work on the lower band stored by rows, L[r, D + c − r] = S[r, c] for r − D ≤ c ≤ r, with
# D = 2b − 1: wide enough for the bulges. A block of S (rows r0 …, columns c0 … c0 + w) is then, row by row,
# a contiguous slice, and every inner loop is a vector operation on one or two slices. Reassociation and
# contraction (FMA) are allowed so that the dot products vectorise: that changes rounding only, and both the
# reduction and its tests are backward-stable to rounding.
_FAST = {"reassoc", "contract", "nsz"}


@njit(cache=True, nogil=True, fastmath=_FAST)
def _householder(x):    # pragma: no cover (compiled; exercised through tridiagonalize)
    # (τ, β) with (I − τ v vᵀ) x = β e_1 and v[0] = 1; x is overwritten by v (LAPACK dlarfg's choice of sign).
    sigma = 0.0
    for i in range(1, x.size):
        sigma += x[i] * x[i]
    x0 = x[0]
    if sigma == 0.0:
        x[0] = 1.0
        return 0.0, x0
    beta = -np.copysign(np.sqrt(x0 * x0 + sigma), x0)
    tau = (beta - x0) / beta
    scale = 1.0 / (x0 - beta)
    for i in range(1, x.size):
        x[i] *= scale
    x[0] = 1.0
    return tau, beta


@njit(cache=True, nogil=True, fastmath=_FAST)
def _left(M, r0, base, shift, w, v, tau, work):    # pragma: no cover (compiled)
    # Rows r0 … r0 + len(v) − 1 of a block ← (I − τ v vᵀ) · those rows, where row r0 + i of the block is
    # M[r0 + i, base − shift·i : … + w]: the row-stored band (shift 1, base = D + c0 − r0 for the block's first
    # column c0) or a dense array (shift 0, base 0)
    acc = work[:w]
    acc[:] = 0.0
    for i in range(v.size):
        row = M[r0 + i, base - shift * i: base - shift * i + w]
        vi = v[i]
        for c in range(w):
            acc[c] += vi * row[c]
    for i in range(v.size):
        row = M[r0 + i, base - shift * i: base - shift * i + w]
        ti = tau * v[i]
        for c in range(w):
            row[c] -= ti * acc[c]


@njit(cache=True, nogil=True, fastmath=_FAST)
def _right(L, D, r0, r1, c0, v, tau):    # pragma: no cover (compiled)
    # S[r0 : r1, c0 : c0 + len(v)] ← that block · (I − τ v vᵀ)
    for r in range(r0, r1):
        row = L[r, D + c0 - r: D + c0 - r + v.size]
        acc = 0.0
        for c in range(v.size):
            acc += row[c] * v[c]
        acc *= tau
        for c in range(v.size):
            row[c] -= acc * v[c]


@njit(cache=True, nogil=True, fastmath=_FAST)
def _two_sided(L, D, s, v, tau, p):    # pragma: no cover (compiled)
    # The symmetric diagonal block A = S[s : s + len(v)] (its lower triangle) ← (I − τ v vᵀ) A (I − τ v vᵀ),
    # as A − v wᵀ − w vᵀ with w = τ A v − (τ² vᵀ A v / 2) v (LAPACK dsytrd's update).
    nb = v.size
    q = p[:nb]
    q[:] = 0.0
    for i in range(nb):                                          # q = A v from the lower triangle, by rows
        row = L[s + i, D - i: D + 1]
        vi = v[i]
        acc = 0.0
        for c in range(i):
            acc += row[c] * v[c]
            q[c] += row[c] * vi
        q[i] += acc + row[i] * vi
    k = 0.0
    for i in range(nb):
        q[i] *= tau
        k += q[i] * v[i]
    k *= 0.5 * tau
    for i in range(nb):
        q[i] -= k * v[i]
    for i in range(nb):
        row = L[s + i, D - i: D + 1]
        vi = v[i]
        qi = q[i]
        for c in range(i + 1):
            row[c] -= vi * q[c] + qi * v[c]


@njit(cache=True, nogil=True, fastmath=_FAST)
def _column_reflector(L, D, r0, r1, c, v):    # pragma: no cover (compiled)
    # The reflector that annihilates S[r0 + 1 : r1, c] into S[r0, c] = β; v[: r1 − r0] ← its vector. Returns τ.
    for i in range(r1 - r0):
        v[i] = L[r0 + i, D + c - r0 - i]
    tau, beta = _householder(v[:r1 - r0])
    L[r0, D + c - r0] = beta
    for i in range(1, r1 - r0):
        L[r0 + i, D + c - r0 - i] = 0.0
    return tau


@njit(cache=True, nogil=True, fastmath=_FAST)
def _reduce(L, b, D, H):    # pragma: no cover (compiled; exercised through tridiagonalize)
    # Householder band reduction with bulge chasing (Lang 1993; the band-to-tridiagonal stage of SBR, Bischof,
    # Lang & Sun 2000). Sweep j: a reflector on rows j + 1 … j + b annihilates column j below its first
    # sub-diagonal; applied two-sidedly to the diagonal block and from the right to the b rows below, it makes a
    # full b × b bulge there. The next reflector annihilates only the bulge's first column and moves it b rows
    # down, to the end of the matrix. The rest of each bulge is left for the next sweep, whose blocks lie one row
    # lower and take it as their first column: so every sweep chases to the end, even where its own column
    # needed no reflector. The band never exceeds 2b − 1 = D.
    n = L.shape[0]
    top = H.shape[1] - 1                                         # rows of H below it are zero (see tridiagonalize)
    v = np.empty(b)
    work = np.empty(max(b, H.shape[1]))
    p = np.empty(b)
    for j in range(n - 2):
        nb = min(b, n - 1 - j)
        tau = _column_reflector(L, D, j + 1, j + 1 + nb, j, v)
        s = j + 1
        while True:
            r0, r1 = s + nb, min(n, s + nb + b)                  # the rows below the current block
            if tau != 0.0:
                vs = v[:nb]
                if s <= top:
                    _left(H, s, 0, 0, H.shape[1], vs, tau, work)
                    top = max(top, s + nb - 1)
                _two_sided(L, D, s, vs, tau, p)
                _right(L, D, r0, r1, s, vs, tau)
            if r1 - r0 < 2:
                break
            tau = _column_reflector(L, D, r0, r1, s, v)
            if tau != 0.0:
                _left(L, r0, D + s + 1 - r0, 1, nb - 1, v[:r1 - r0], tau, work)
            s, nb = r0, r1 - r0


@njit(cache=True, nogil=True)
def _apply_sweeps(X, C, S, lo, hi, count):    # pragma: no cover (compiled; exercised through tridiagonal_first_rows)
    # Apply ``count`` recorded QL sweeps to the rows of X: sweep k rotates the planes (i, i + 1) for i from hi[k]
    # down to lo[k], with cosines C[k, i] and sines S[k, i]. In a wavefront: at front f sweep k takes its plane
    # f + 2k. Sweep k + 1's plane i only needs sweep k's planes i + 1, i and i − 1 done (the others touch other
    # rows and commute exactly), which lie on earlier fronts; the planes of one front are two apart. So the
    # result is bitwise that of applying the sweeps one after the other, while each row of X, once loaded, takes
    # the rotations of every sweep in the batch (Van Zee, van de Geijn & Quintana-Ortí 2011): one pass over X
    # per batch in place of one per sweep, which made the unbatched loop memory-bound.
    if count == 0:
        return
    top = hi[:count].max()
    bottom = lo[:count].min()
    for f in range(top, bottom - 2 * (count - 1) - 1, -1):
        for k in range(count):
            i = f + 2 * k
            if i < lo[k] or i > hi[k]:
                continue
            c = C[k, i]
            s = S[k, i]
            xi = X[i]                                            # two rows as slices: vectorised
            xj = X[i + 1]
            for t in range(xi.size):
                x = xj[t]
                xj[t] = s * xi[t] + c * x
                xi[t] = c * xi[t] - s * x


@njit(cache=True, nogil=True)
def _norm2(x, y):    # pragma: no cover (compiled)
    # √(x² + y²): directly where the squares can neither overflow nor underflow (libm's hypot, which scales
    # every call, took most of QL's scalar recurrence), by hypot elsewhere
    h = x * x + y * y
    if 1e-290 < h < 1e290:
        return np.sqrt(h)
    return np.hypot(x, y)


@njit(cache=True, nogil=True)
def _implicit_ql(d, e, X, max_sweeps, batch):    # pragma: no cover (compiled; exercised through tridiagonal_first_rows)
    # Implicit QL with Wilkinson's shift on the tridiagonal (d, e): d ← eigenvalues, and X ← Zᵀ X for its
    # orthonormal eigenvectors Z by applying every plane rotation to two contiguous rows of X (EISPACK tql2,
    # Bowdler, Martin, Reinsch & Wilkinson 1968). The recurrence on (d, e) does not depend on X: its rotations
    # are recorded, ``batch`` sweeps at a time, and applied together (:func:`_apply_sweeps`). ``e`` has n
    # entries, e[i] = S[i + 1, i] and e[n − 1] = 0; it is overwritten. Returns False if an eigenvalue needs more
    # than ``max_sweeps`` sweeps.
    n = d.shape[0]
    eps = 2.220446049250313e-16
    C = np.empty((batch, n))
    S = np.empty((batch, n))
    lo = np.empty(batch, np.int64)
    hi = np.empty(batch, np.int64)
    count = 0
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
                r = _norm2(f, g)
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
                C[count, i] = c
                S[count, i] = s
                i -= 1
            lo[count] = i + 1                                    # planes m − 1 … i + 1 were rotated
            hi[count] = m - 1
            if lo[count] <= hi[count]:
                count += 1
                if count == batch:
                    _apply_sweeps(X, C, S, lo, hi, count)
                    count = 0
            if restart:
                continue
            d[l] -= p
            e[l] = g
            e[m] = 0.0
    _apply_sweeps(X, C, S, lo, hi, count)
    return True


#: Sweeps of implicit QL recorded and applied to the tracked rows together (:func:`_apply_sweeps`).
QL_BATCH = 32
#: Sweeps of implicit QL allowed per eigenvalue (LAPACK's dsteqr allows 30 on average; 2–3 are typical).
QL_MAX_SWEEPS = 50


def tridiagonalize(a: np.ndarray, b: int, m: int):
    """Reduce the banded symmetric matrix in ``a`` (:func:`band_storage`, half-bandwidth ``b``) to tridiagonal.

    Returns ``(d, e, H)``: the diagonal (n,) and off-diagonal (n − 1,) of S = R T Rᵀ and H = R E_m (n, m),
    the first m columns of R (so Hᵀ = E_mᵀ Rᵀ). ``a`` is not modified.

    H starts as E_m and a reflector mixes only the rows it spans: those of the reflector that annihilates a
    column j (rows j + 1 … j + b) meet rows filled before, those that chase a bulge lie below every filled row
    and are skipped on H (exactly). So tracking H costs O(n b m), not O(n² m).
    """
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != b + 1:
        raise ValueError(f"band storage must have shape (n, b + 1) = (n, {b + 1}), got {a.shape}")
    n = a.shape[0]
    if not 1 <= m <= n:
        raise ValueError(f"m (tracked rows) must be in [1, {n}], got {m}")
    H = np.zeros((n, m))
    H[np.arange(m), np.arange(m)] = 1.0
    if b < 2 or n < 3:                                           # already tridiagonal
        e = a[: n - 1, 1].copy() if b >= 1 else np.zeros(max(n - 1, 0))
        return a[:, 0].copy(), e, H
    D = 2 * b - 1
    L = np.zeros((n, D + 1))                                     # L[r, D − d] = S[r, r − d]
    for d in range(b + 1):
        L[d:, D - d] = a[: n - d, d]
    _reduce(L, b, D, H)
    return L[:, D].copy(), L[1:, D - 1].copy(), H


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
        if not _implicit_ql(d, ee, X, QL_MAX_SWEEPS, QL_BATCH):
            raise RuntimeError(f"implicit QL did not converge within {QL_MAX_SWEEPS} sweeps for one eigenvalue "
                               f"of a tridiagonal matrix of order {n}")
    order = np.argsort(d, kind="stable")
    return d[order], X[order].T.copy()


def first_rows_eigh(a: np.ndarray, m: int, b: int | None = None):
    """Eigenvalues θ (n,), ascending, and the first ``m`` rows U (m, n) of the orthonormal eigenvectors of the
    symmetric banded matrix in ``a`` (:func:`band_storage`; ``b`` defaults to ``a.shape[1] − 1``).

    Both steps are compiled without the GIL and hold no array larger than the band and n × m, so concurrent
    calls on several threads run in parallel.
    """
    b = a.shape[1] - 1 if b is None else int(b)
    d, e, H = tridiagonalize(a, b, m)
    return tridiagonal_first_rows(d, e, H)
