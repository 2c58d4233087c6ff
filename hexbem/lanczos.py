r"""The expensive part of the modal far field: the block Lanczos recurrence of the far field from Γ.

For the far field's symmetric positive operator A = M^{-1/2} K M^{-1/2} on the far-field patch
(:func:`hexbem.farfield.far_field_patch`, or the layered one), block Lanczos from the starting block E_Γ
gives the block-tridiagonal (block Jacobi) matrix T_k whose Gauss quadrature is the modal fit
(:mod:`hexbem.modal`, which explains the method, its accuracy and its costs). The k-block recurrence
depends only on the moments m_j = [(M⁻¹K)^j M⁻¹]_ΓΓ for j ≤ 2k − 1, which see only the particles within
j/2 hops of Γ, so a patch with a fixed edge at dimension N + k + 2 gives the half-plane's T_k exactly.

The recurrence runs separately on the two mirror parities of Γ (:func:`parity_bases`: half the block size,
an eighth of the eigen-solve's work), on two threads. It does not depend on ζ, the window or the
tolerance: :func:`lanczos_coefficients` keeps the longest recurrence computed per N and medium in this
process and serves shorter requests from its prefix.

Units: dimensionless (hexbem.conventions §1). Paper: Eqs. (7)–(8) define β, whose Γ-block of the
resolvent this recurrence discretises.
"""

from __future__ import annotations

import math
import threading
import time as _time
from dataclasses import dataclass, replace
from functools import partial
from typing import Callable

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from . import geometry as geo
from .boundary import inverse_far_mass
from .farfield import far_field_patch, layered_far_field_patch
from .threads import Stopped, on_threads

__all__ = ["DEFLATION_TOL", "LanczosCoefficients", "lanczos_coefficients", "parity_bases"]

#: A new Lanczos direction with a QR diagonal below this (the operator's scale is O(1)) is dependent: dropped.
DEFLATION_TOL = 1e-10


def parity_bases(N: int):
    """Orthonormal bases (n, n_s) and (n, n_a) of the Γ dofs symmetric and antisymmetric under x → −x.

    The mirror maps Γ particle i to 3N − i (canonical order), x to −x and z to z. Symmetric vectors
    have u_x antisymmetric and u_z symmetric in i; for even N the middle particle (0, N) gives its z
    to the symmetric and its x to the antisymmetric basis.

    >>> S, A = parity_bases(2)
    >>> S.shape, A.shape, bool(np.allclose(S @ S.T + A @ A.T, np.eye(14)))
    ((14, 7), (14, 7), True)
    """
    N = geo._check_dimension(N)
    J = 3 * N + 1
    n = 2 * J
    sym, anti = [], []
    r = 1 / math.sqrt(2)
    for i in range(J):
        j = 3 * N - i
        if i > j:
            continue
        for c, sign_sym in ((0, -1.0), (1, 1.0)):
            if i == j:
                e = np.zeros(n)
                e[2 * i + c] = 1.0
                (sym if c == 1 else anti).append(e)
                continue
            a = np.zeros(n)
            a[2 * i + c], a[2 * j + c] = r, r * sign_sym
            b = np.zeros(n)
            b[2 * i + c], b[2 * j + c] = r, -r * sign_sym
            sym.append(a)
            anti.append(b)
    return np.array(sym).T, np.array(anti).T


@dataclass(frozen=True, eq=False)
class LanczosCoefficients:
    """Block Lanczos recurrence A Q_j = Q_{j−1} B_{j−1}ᵀ + Q_j A_j + Q_{j+1} B_j of one mirror parity.

    ``diag`` (k arrays b_j × b_j) are the symmetric A_j, ``sub`` (k−1 arrays b_{j+1} × b_j) the B_j
    (upper triangular while no direction deflates), ``basis`` (n, b_0) the parity's Γ basis (starting
    block E_Γ·basis), ``scale`` (n,) = M_F^{-1/2} per dof. The first k blocks are those of the far field
    (the patch's fixed edge is beyond their reach). Block sizes stay b_0 = n/2 for the half-plane; a thin
    layer on a rigid base can make the Krylov space grow by fewer directions (``deflated`` counts them).
    """

    N: int
    parity: str
    diag: np.ndarray
    sub: np.ndarray
    basis: np.ndarray
    scale: np.ndarray
    seconds: float
    min_subdiagonal: float
    deflated: int = 0

    @property
    def blocks(self) -> int:
        return len(self.diag)


def _hop_levels(K, n: int) -> np.ndarray:
    """Graph distance (in couplings of K) of every dof from the first n (the Γ dofs)."""
    pattern = (abs(K) > 0).astype(np.int8).tocsr()
    level = np.full(K.shape[0], -1, dtype=np.int64)
    level[:n] = 0
    frontier = np.zeros(K.shape[0], dtype=np.int8)
    frontier[:n] = 1
    lvl = 0
    while frontier.any():
        lvl += 1
        reach = (pattern @ frontier) > 0
        new = reach & (level < 0)
        level[new] = lvl
        frontier = new.astype(np.int8)
    level[level < 0] = lvl + 1                                 # unreachable (none expected)
    return level


def _cholesky_qr2(W):
    """W = Q R with orthonormal Q and upper triangular R of positive diagonal (the unique QR), by CholeskyQR2.

    Two passes of Q ← Q R_k⁻¹, R_kᵀ R_k = QᵀQ (Yamamoto, Nakatsukasa, Yanagisawa & Fukaya 2015): level-3 BLAS
    only, orthogonal to rounding while cond(W) ≲ u^{-1/2}. Measured at N = 24 (101 blocks, tall blocks of
    up to ~10⁵ rows and 73 columns): the recurrence's QRs took 22 of its 43 s with Householder
    (``numpy.linalg.qr``). Returns ``(None, None)`` when W is too ill-conditioned for it (the first pass leaves
    QᵀQ off the identity by more than 1e-4, i.e. cond(W) ≳ 10⁶, or its Cholesky fails): the caller then
    uses Householder QR.
    """
    Q, R = W, None
    for sweep in range(2):
        G = Q.T @ Q
        if sweep == 1 and np.abs(G - np.eye(G.shape[0])).max() > 1e-4:
            return None, None
        try:
            Rk = np.linalg.cholesky(G).T
        except np.linalg.LinAlgError:
            return None, None
        # Q Rk⁻¹ as one GEMM with the small triangular inverse (a TRSM on the tall Q took 3× as long)
        Q = Q @ sla.solve_triangular(Rk, np.eye(Rk.shape[0]), check_finite=False)
        R = Rk if R is None else Rk @ R
    return Q, R


def _block_lanczos(A, levels_cum, Q0, k, on_block=None, stop=None):
    """k blocks of the block Lanczos recurrence of the symmetric sparse A from the orthonormal Q0.

    Vectors of block j are supported on the dofs within j hops of Γ (the first ``levels_cum[j]``
    rows, dofs sorted by level), so every product works on that prefix only. Each new block is
    reorthogonalised once more against the two previous ones (local reorthogonalisation). A new block
    whose QR has a diagonal below :data:`DEFLATION_TOL` is re-factorised with column pivoting and its
    (numerically) dependent directions are dropped: the next blocks are smaller (deflation).
    ``on_block(j)`` is called after block j (1-based); if the :class:`threading.Event` ``stop`` is set, the
    recurrence gives up before the next block (:class:`Stopped`). Returns ``(diag, sub, min_sub, deflated)``.
    """
    D, b = Q0.shape
    top = len(levels_cum) - 1
    Q = Q0.copy()
    Qp = np.zeros((D, 0))
    Bp = np.zeros((b, 0))
    diag, sub = [], []
    min_sub = np.inf
    deflated = 0
    for j in range(k):
        if stop is not None and stop.is_set():
            raise Stopped
        c = levels_cum[min(j, top)]
        r = levels_cum[min(j + 1, top)]
        W = A[:r, :c] @ Q[:c]
        W -= Qp[:r] @ Bp.T
        Aj = Q[:r].T @ W
        Aj = 0.5 * (Aj + Aj.T)
        W -= Q[:r] @ Aj
        W -= Q[:r] @ (Q[:r].T @ W)
        W -= Qp[:r] @ (Qp[:r].T @ W)
        diag.append(Aj)
        if on_block is not None:
            on_block(j + 1)
        if j == k - 1:
            break
        Qn, R = _cholesky_qr2(W)
        if Qn is None:
            Qn, R = np.linalg.qr(W)
            # A sign convention that makes B_j's diagonal positive (unique QR), as CholeskyQR's.
            sgn = np.where(np.diag(R) < 0, -1.0, 1.0)
            Qn, R = Qn * sgn, sgn[:, None] * R
        if np.abs(np.diag(R)).min() < DEFLATION_TOL:
            Qn, R, piv = sla.qr(W, mode="economic", pivoting=True)
            keep = int(np.count_nonzero(np.abs(np.diag(R)) >= DEFLATION_TOL))
            if keep == 0:
                raise RuntimeError(f"block Lanczos: the Krylov space of the far field from Γ is exhausted at "
                                   f"block {j + 1}; the far field should be unbounded")
            deflated += R.shape[1] - keep
            strength = np.abs(np.diag(R))[:keep]
            B = np.empty((keep, R.shape[1]))
            B[:, piv] = R[:keep]                               # W = Qn[:, :keep] B up to the dropped directions
            Qn, R = Qn[:, :keep], B
        else:
            strength = np.abs(np.diag(R))
        min_sub = min(min_sub, float(strength.min()))
        sub.append(R)
        Qp, Bp = Q, R
        Q = np.zeros((D, Qn.shape[1]))
        Q[:r] = Qn
    return tuple(diag), tuple(sub), min_sub, deflated


#: (N, medium) → the coefficients with the most blocks computed so far in this process (ζ-independent).
_CACHE: dict = {}


def _compute_lanczos(N: int, blocks: int, progress=None, medium=None):
    t0 = _time.perf_counter()
    if medium is None:
        K, m, n = far_field_patch(N, N + blocks + 2)
    else:
        # The undamped operator K0 of the correspondence principle (every layer's C_e/K_e equal, checked by
        # the caller): C = 2ζ′K0 is left out as the half-plane's 2ζK0 is.
        K, _, m, n = layered_far_field_patch(N, N + blocks + 2, medium)
    levels = _hop_levels(K, n)
    order = np.argsort(levels, kind="stable")                  # Γ dofs (level 0) stay first, in order
    cum = np.searchsorted(levels[order], np.arange(levels.max() + 1), side="right")
    d = 1.0 / np.sqrt(m[order])
    A = (sp.diags(d) @ K.tocsr()[order][:, order] @ sp.diags(d)).tocsr()
    bases = parity_bases(N)
    done = [0] * len(bases)
    stop = threading.Event()

    def recurrence(i):
        Q0 = np.zeros((K.shape[0], bases[i].shape[1]))
        Q0[:n] = bases[i]
        return _block_lanczos(A, cum, Q0, blocks, on_block=lambda j: done.__setitem__(i, j), stop=stop)

    reported = [0]

    def poll():
        if progress is not None and sum(done) > reported[0]:
            reported[0] = sum(done)
            progress(reported[0], len(bases) * blocks)

    # The parities' recurrences are independent: one thread each, with one BLAS thread each. Their products
    # are tall and skinny (~10⁵ × b by b × b); measured at N = 24, 101 blocks: 12 s on two threads so, 26 s one
    # after the other with one BLAS thread, and 34 s one after the other with BLAS on both cores.
    with threadpool_limits(limits=1, user_api="blas"):
        out = on_threads([partial(recurrence, i) for i in range(len(bases))], poll=poll, stop=stop)
    poll()
    seconds = _time.perf_counter() - t0
    scale = np.sqrt(inverse_far_mass(N, medium))
    return tuple(LanczosCoefficients(N, p, dg, sb, bs, scale, seconds, ms, df)
                 for p, bs, (dg, sb, ms, df) in zip(("symmetric", "antisymmetric"), bases, out))


def lanczos_coefficients(N: int, blocks: int, progress: Callable[[int, int], None] | None = None,
                         medium=None):
    """The first ``blocks`` blocks of the far field's block Lanczos recurrence from Γ, both parities.

    Returns ``(symmetric, antisymmetric)`` :class:`LanczosCoefficients`. Independent of ζ: one
    computation serves every damping ratio, window and tolerance (kept in memory per N and medium; a
    request for fewer blocks than already computed reuses the prefix). ``progress(done, total)``, from the
    calling thread, as blocks of the two parities complete (about every 0.2 s; total = 2·blocks). ``medium``:
    a layered far field (:class:`hexbem.layers.Layering`, its undamped operator; the mirror symmetry holds for
    horizontal layers), None for the half-plane.

    >>> s, a = lanczos_coefficients(1, 3)
    >>> len(s.diag), s.diag[0].shape, len(a.sub), a.sub[0].shape, s.deflated
    (3, (4, 4), 2, (4, 4), 0)
    """
    N = geo._check_dimension(N)
    blocks = int(blocks)
    if blocks < 1:
        raise ValueError(f"blocks must be >= 1, got {blocks}")
    have = _CACHE.get((N, medium))
    if have is None or have[0].blocks < blocks:
        have = _CACHE[(N, medium)] = _compute_lanczos(N, blocks, progress, medium)
    return tuple(_prefix(c, blocks) for c in have)


def _prefix(c: LanczosCoefficients, k: int) -> LanczosCoefficients:
    return c if k == c.blocks else replace(c, diag=c.diag[:k], sub=c.sub[: k - 1])
