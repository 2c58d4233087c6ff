r"""A passive modal representation of the half-plane compliance β(s) on Γ (recursive far field).

What it computes
----------------
By the correspondence principle (hexbem.conventions §4) β(s) = β0(w)/(1 + 2ζs), w = −s²/(1 + 2ζs), and
β0 is the Γ-block of the resolvent of the far field's symmetric positive operator A = M^{-1/2} K M^{-1/2}
(far-field triangles, undamped; K, M from :func:`hexbem.farfield.far_field_patch`):

    β0(w) = D E_Γᵀ (A − w)⁻¹ E_Γ D = ∫ dμ(λ) / (λ − w),   D = M_F^{-1/2},

a matrix Stieltjes function with a PSD matrix measure μ of total mass μ([0, ∞)) = M_F⁻¹ on the bulk
band [0, 2] plus the Γ-localised eigenvalues just above it (N = 8: 2.00079, 2.02245 double). Any
discretisation Σ_q W_q/(λ_q − w) with λ_q > 0 and W_q = v_q v_qᵀ gives

    β(s) ≈ Σ_q v_q v_qᵀ / (s² + 2ζλ_q s + λ_q),                                    (1)

a sum of damped oscillators, stable and passive by construction, which
:class:`hexbem.convolution.ModalConvolution` advances exactly per step (Eqs. 45–46 without a history
sum). This module chooses the discretisation: the **block Gauss quadrature of μ**, obtained by block
Lanczos on A from the starting block E_Γ, i.e. the poles and first-block eigenvector rows of the
block-tridiagonal (block Jacobi) matrix T_k:

    β0(w) ≈ D E_1ᵀ (T_k − w)⁻¹ E_1 D = Σ_i (D Y_{1i})(D Y_{1i})ᵀ / (θ_i − w),   T_k = Y Θ Yᵀ.

Every Ritz value θ_i is one pole with a rank-one residue, so the number of poles equals the number
of rank-one components, k·n for k blocks (n = 2(3N+1); fewer where directions deflate, see Layered far fields).

Why this quadrature (instead of a density on the real axis and a graded rule)
------------------------------------------------------------------------------
* *Exact data, no boundary values.* The k-block recurrence depends only on the moments
  m_j = [(M⁻¹K)^j M⁻¹]_ΓΓ for j ≤ 2k − 1, and m_j only sees particles within j/2 hops of Γ. So a
  finite far-field patch with a fixed edge at dimension L = N + k + 2 gives the half-plane's T_k
  exactly (up to rounding): the Γ-localised eigenvalues above the band, the log behaviour at λ → 0
  and the van Hove points need no special treatment.
* *Exact invariants.* The sum rule Σ_q W_q = D E_1ᵀ Y Yᵀ E_1 D = M_F⁻¹ holds to rounding (Y is
  orthogonal), so s²β(s) → M_F⁻¹ and β̇(0) = M_F⁻¹ (hexbem.conventions §4); the moments Σ W_q λ_q^j = m_j
  hold for j ≤ 2k − 1 (so β̈(0⁺) = −2ζ m_1 is exact); θ_i lies inside the spectrum's hull, so
  0 < λ_q ≤ 2.05 (passive, stable).
* *Accuracy in time.* T_k is a chain of k blocks; its response from block 1 equals the half-plane's
  until the signal reflected at the chain's end returns. Measured (N = 8, ζ = 0.2, against
  :func:`hexbem.kernel.compute_kernel`, max |Δβ̈| / max|β̈|): k = 25 blocks stays below 1e-8 up to
  t = 42.5, k = 35 up to 66, k = 45 up to 90, k = 55 beyond 100; before that the difference is the
  direct kernel's own error (3e-11), after it the error jumps within ~20 time units to 1e-3; to
  t = 200, k = 85 gives 5e-7 and k = 97 1.1e-10. Hence the rule k = ceil(t_window/2.3) + 10
  (:func:`blocks_for_window`), checked a posteriori. The recurrence uses local reorthogonalisation
  only; measured: no loss of accuracy up to k = 130 (N = 8, to t = 100).
* *Limits.* β_fit(0) is finite while the half-plane's static compliance is logarithmically infinite
  (Flamant), and the fit's β(t) has no algebraic tail after the window: in s it is accurate only
  away from s = 0 and from the spectral arc (:func:`check_points`; e.g. N = 8, t_window = 100:
  1.4e-4 at s = 0.05, 2e-2 at s = 0.3i), in t only on (0, t_window].

Error estimates
---------------
``error_t`` is max over 0 < t ≤ t_window (grid ``dt_check``) of |β̈_k − β̈_{k−Δ}| / max|β̈_k| with
Δ = :data:`BLOCK_DELTA` = 4 blocks: the (k−Δ)-block quadrature reflects earlier, so this difference is
essentially *its* error and overestimates the error of the k-block fit (pessimistic, like the
coarser-resolution estimate of :mod:`hexbem.kernel`). If it exceeds ``tol``, k grows by Δ.
``error_s`` is the same comparison of β(s) (relative to max |β_k(s)| per point) at
:func:`check_points`, points off the spectrum in the right half-plane and near the spectral arc
where a fit for the window can be accurate (close to s = 0 and to the arc it cannot, see Limits).
Neither estimate uses the direct kernel; tests/test_modal.py and validation/bench_modal.py compare
against it and against
:func:`hexbem.boundary.compliance`.

Costs and figures (this 2-core machine)
---------------------------------------
The expensive part is split from the cheap one and cached: :func:`lanczos_coefficients` (sparse
products on the patch; independent of ζ, t_window and tol; kept in memory per N; the two parities'
recurrences on two threads, one BLAS thread each) and :func:`gauss_quadrature`: per mirror parity, the
eigenvalues and the first block row of the eigenvectors of T_k by band reduction and implicit QL with those
rows tracked (:mod:`hexbem.bandeig`, O((k b)² b) for b = n/2, in place of the O((k b)³) of a dense ``eigh``,
which also returned the k b − b rows that are not used). The mirror symmetry x → −x of the far field splits
Γ into a symmetric and an antisymmetric half of n/2 dofs each, and the two parities' (and the k and k − Δ
quadratures') eigen-solves run on two threads.
ζ = 0.2, tol = 1e-8; the β̈ and β(s) columns are errors against :func:`hexbem.kernel.compute_kernel`
(max abs / max|β̈|) and :func:`hexbem.boundary.compliance` at :func:`check_points`, measured with the
dense eigen-solve (validation/bench_modal.py; the band eigen-solve agrees with it to 1e-13,
tests/test_bandeig.py); wall times and peak memory (``python /usr/bin/time``) with the first band
eigen-solve (Givens rotations and MRRR, since replaced), and, in the last column, the dense one
(OPENBLAS_NUM_THREADS=1, load ≈ 2):

====  ========  ======  =====  =========  ==========  ==========  =======  ====================  ======  ==========
N     t_window  blocks  P      error_t    β̈ to t_w   β(s)        wall     Lanczos / eigen / est  memory  dense eigh
====  ========  ======  =====  =========  ==========  ==========  =======  ====================  ======  ==========
8     100       54      2700   1.8e-9     1.4e-11     3.4e-14     4.3 s    2.0 / 1.5 / 0.7 s     268 MB  6.7 s
8     200       97      4850   2.6e-11    1.1e-10     4.3e-13     12 s     4.2 / 4.4 / 2.9 s     290 MB  28 s
12    100       54      3996   1.6e-9     3.8e-11     3.4e-14     10 s     4.9 / 3.3 / 1.7 s     352 MB  17 s
12    200       97      7178   2.2e-11    7.9e-11     3.6e-13     23 s     6.9 / 10 / 4.9 s      372 MB  88 s
24    100       54      7884   1.3e-9     (not run)   2.7e-14     33 s     10 / 16 / 6.4 s       625 MB  86 s
24    200       97      14162  1.7e-11    (not run)   (not run)   97 s     28 / 55 / 13 s        840 MB  446 s
====  ========  ======  =====  =========  ==========  ==========  =======  ====================  ======  ==========

The β̈ differences are the direct kernel's own accuracy (its estimates: 3.5e-9 and 1.4e-9; for N = 24
the direct kernel was not computed: more than 20 min on the shared machine). A fit
for t_window = 100 used to t = 200 is off by 9e-4: the window is a hard limit, not a soft one.

The table's times predate changes that leave the fit itself unchanged to rounding (β̈ of N = 24,
t_window = 200 agrees with the older code's to 4e-14): the recurrence's QRs by CholeskyQR2
(:func:`_cholesky_qr2`), an estimate that forms each parity's G(t) once, packed by symmetry
(:func:`_parity_gram_series`), the eigen-solve by Householder reduction and QL (:mod:`hexbem.bandeig`) and the
parities' recurrences side by side. Measured in ``validation/bench_scale.py`` (README "Scale") at
t_window = 200, Lanczos / eigen / estimate: N = 24 10.5 / 9.3 / 10.6 s (33 s, 740 MB), N = 48 45 / 113 / 44 s
(207 s, 1.8 GB).

Layered far fields
------------------
With ``medium`` a :class:`hexbem.layers.Layering` the operator is that of the layered patch
(:func:`hexbem.farfield.layered_far_field_patch`: each far-field triangle weighted by its layer, the row
of a rigid base held fixed), the same recurrence and quadrature, and M_F its layers' far-field masses.
This needs the correspondence principle, so every layer must have the same C_e/K_e (ζ√(r/e) equal,
:func:`check_proportional`; ζ is then that common value, the top layer's damping ratio). A far field
whose layers differ in C_e/K_e is damped non-proportionally: C does not commute with M⁻¹K, its modes are
complex and coupled by C, and a sum of real damped oscillators (1) cannot represent it — such media are
refused and run with the direct kernel. (A passive representation would need the damped system's own
quadratic eigenproblem, e.g. a congruence projection of M, C, K on the Krylov space; not built.)

Measured (N = 4, t_window = 200, against :func:`hexbem.layeredkernel.compute_layered_kernel`, max
|Δβ̈| / max|β̈|; /tmp scripts recorded in the issue-15 note):

* 16 rows on a rigid base (the ringing layer): k = 60 blocks hold 1e-8 to t = 129, k = 80 to 181,
  k = 97 the whole window (5.6e-11, the direct kernel's level). The reflection rule of the half-plane
  holds unchanged: the ringing below the cut-off is in the measure's poles near the cut-off
  (λ_min ≈ ω_1² = 0.0016), not in the number of blocks; it is the window that must cover the run.
* 8 rows at E over 8 rows at 4E (ζ = 0.2, 0.4: proportional): k = 97 holds to t = 121, k = 130 to 170,
  k = 160 the whole window (1.6e-10): the chain answers sooner where waves are faster, so the rule is
  scaled by :func:`medium_speed` (here 2: 184 blocks for t = 200, conservative by ~15 %).

A thin layer on a rigid base (a few rows under Γ) makes some new Lanczos directions dependent on the
earlier ones to rounding (|diag R| ~ 1e-11): they are dropped (deflation, :data:`DEFLATION_TOL`) and the
later blocks are smaller; ``info["deflated_directions"]`` counts them. The half-plane never deflates.

Storage and reuse
-----------------
:func:`modal_fit_for_case` keeps fits in the far-field store (:mod:`hexbem.cache`), shared by every case
directory and process, keyed by :func:`modal_hash` (N, ζ, tol, check grid, code version — not the
window). The fit for a window T serves every request T' ≤ T (:meth:`ModalFit.serves`: the quadrature
is accurate on its whole window; measured in tests/test_cache.py), so ``hexbem run --t-end 50`` then
``--t-end 30`` fits once, and a longer request fits anew and replaces the shorter fit.

Units: everything is dimensionless (hexbem.conventions §1). Paper: Eqs. (7)–(8) define β, Eqs. (44)–(46) the
boundary equation that :class:`~hexbem.convolution.ModalConvolution` evaluates with (1).

>>> fit = modal_fit(1, 0.2, t_window=10.0)
>>> bool(fit.error_t < 1e-8), fit.n_poles == fit.vectors.shape[1]
(True, True)
>>> bool(np.allclose(fit.vectors @ fit.vectors.T, np.diag(inverse_far_mass(1)), rtol=0, atol=1e-14))
True
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import time as _time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from . import __version__
from . import bandeig
from . import geometry as geo
from . import greens as gr
from .farfield import far_field_patch, layered_far_field_patch

__all__ = [
    "MODAL_CODE_VERSION", "BLOCK_DELTA", "check_points", "ModalFit", "LanczosCoefficients", "modal_fit",
    "lanczos_coefficients", "gauss_quadrature", "parity_bases", "blocks_for_window", "modal_series",
    "modal_compliance", "modal_kernels", "modal_hash", "save_modal_fit", "load_modal_fit", "modal_store_path",
    "modal_fit_for_case", "inverse_far_mass", "medium_speed", "check_proportional",
]

#: Bumped whenever the numerics of the fit change (part of :func:`modal_hash`).
MODAL_CODE_VERSION = "modal-1 (block Lanczos Gauss quadrature, parity split, k vs k-4 estimate)"
#: Blocks between the fit and the coarser quadrature it is judged against.
BLOCK_DELTA = 4
#: A new Lanczos direction with a QR diagonal below this (the operator's scale is O(1)) is dependent: dropped.
DEFLATION_TOL = 1e-10


def check_points(zeta: float, t_window: float) -> np.ndarray:
    """Points s off the spectrum where a fit for the window (0, t_window] can be accurate in s.

    The fit's β(t) differs from the half-plane's after t_window by O(β) (the chain's reflection), so in
    s its error is about e^{−σ t_window} on Re s = σ, and on the imaginary axis, at distance ≈ ζΩ²
    from the spectral arc, about e^{−ζΩ² t_window}. The points: σ_w·{1, 2, 5} and σ_w + i{0.3, 0.7, 1.0,
    1.4} with σ_w = 20/t_window (right half-plane), and iΩ for five Ω from √(20/(ζ t_window)) to 1.6
    (near the arc; none for ζ = 0, where the arc is the imaginary axis itself).

    >>> check_points(0.2, 100.0).round(3).tolist()[:4]
    [(0.2+0j), (0.4+0j), (1+0j), (0.2+0.3j)]
    """
    sw = 20.0 / float(t_window)
    pts = [sw, 2 * sw, 5 * sw] + [sw + 1j * y for y in (0.3, 0.7, 1.0, 1.4)]
    if zeta > 0:
        lo = math.sqrt(20.0 / (zeta * t_window))
        if lo < 1.6:
            pts += [1j * y for y in np.linspace(lo, 1.6, 5)]
    return np.asarray(pts, dtype=complex)


def inverse_far_mass(N: int, medium=None) -> np.ndarray:
    """M_F⁻¹ per Γ dof (interleaved x, z), the measure's total mass (as :func:`hexbem.kernel.inverse_far_mass`;
    of a layered ``medium``, :class:`hexbem.layers.Layering`, its layers' far-field masses)."""
    from .boundary import far_field_masses

    return np.repeat(1.0 / far_field_masses(N, medium), 2)


# ---------------------------------------------------------------------------------------------
# The expensive part: block Lanczos recurrence of the far field from Γ, per mirror parity
# ---------------------------------------------------------------------------------------------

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
    recurrence gives up before the next block (:class:`_Stopped`). Returns ``(diag, sub, min_sub, deflated)``.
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
            raise _Stopped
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
        out = _on_threads([partial(recurrence, i) for i in range(len(bases))], poll=poll, stop=stop)
    poll()
    seconds = _time.perf_counter() - t0
    scale = np.sqrt(inverse_far_mass(N, medium))
    return tuple(LanczosCoefficients(N, p, dg, sb, bs, scale, seconds, ms, df)
                 for p, bs, (dg, sb, ms, df) in zip(("symmetric", "antisymmetric"), bases, out))


class _Stopped(Exception):
    """A Lanczos recurrence on a worker thread gave up because the calling thread stopped waiting for it."""


def _on_threads(jobs, workers: int = 2, poll=None, on_done=None, stop=None):
    """The results of the callables ``jobs`` (in their order), run on up to ``workers`` threads.

    The calling thread waits, calling ``poll()`` about every 0.2 s and ``on_done()`` as each job finishes, so
    that progress is reported from it only. If it is interrupted (Ctrl-C) or a job fails, the jobs not yet
    started are cancelled and the :class:`threading.Event` ``stop`` is set for running jobs that check it;
    the exception is raised at once, without waiting for them.
    """
    results = [None] * len(jobs)
    pool = ThreadPoolExecutor(max_workers=max(1, min(workers, len(jobs))))
    futures = {pool.submit(job): i for i, job in enumerate(jobs)}
    try:
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for f in finished:
                results[futures[f]] = f.result()
                if on_done is not None:
                    on_done()
            if poll is not None:
                poll()
    except BaseException:
        if stop is not None:
            stop.set()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return results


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


# ---------------------------------------------------------------------------------------------
# The cheap part: Gauss quadrature from the recurrence, and the modal series
# ---------------------------------------------------------------------------------------------

def _parity_quadrature(c: LanczosCoefficients, k: int):
    """(poles, U): Ritz values of the k-block Jacobi matrix T_k and the first block rows of its eigenvectors
    (b, Σ b_j), by band reduction with the first block rows tracked (:mod:`hexbem.bandeig`, O((k b)² b))."""
    if k > c.blocks:
        raise ValueError(f"{k} blocks requested, {c.blocks} computed")
    band, width = bandeig.block_band_storage(c.diag[:k], c.sub[: k - 1])
    return bandeig.first_rows_eigh(band, c.diag[0].shape[0], width)


def gauss_quadrature(coefficients, k: int):
    """Poles (P,) and rank-one residue vectors (n, P) of the k-block Gauss quadrature, P = k·n (less deflation).

    β0(w) ≈ Σ_q v_q v_qᵀ / (λ_q − w), in the canonical Γ order (hexbem.conventions §2), sorted by pole.

    >>> lam, V = gauss_quadrature(lanczos_coefficients(1, 3), 3)
    >>> lam.shape, V.shape, bool(lam.min() > 0)
    ((24,), (8, 24), True)
    """
    return _assemble(coefficients, [_parity_quadrature(c, k) for c in coefficients])


def modal_series(t, poles, zeta: float, derivative: int = 2) -> np.ndarray:
    """Impulse responses of z̈ + 2ζλż + λz = δ(t): z (0), ż (1) or z̈ (2, the t > 0 part) at times t, (T, P).

    β(t) = Σ_q W_q z_q(t), β̇ = Σ W_q ż_q, β̈ = L⁻¹[s²β − ΣW_q] = Σ W_q z̈_q (no Dirac).
    """
    lam = np.asarray(poles, dtype=float)
    t = np.asarray(t, dtype=float).ravel()
    disc = np.sqrt((zeta * lam) ** 2 - lam + 0j)
    r1, r2 = -zeta * lam + disc, -zeta * lam - disc
    over = zeta * zeta * lam > 1.0
    if not over.any():
        # r2 = r̄1: (r1ᵈ e^{r1 t} − r2ᵈ e^{r2 t}) / (r1 − r2) = Im(r1ᵈ e^{r1 t}) / Im r1, one exponential
        return np.imag(r1**derivative * np.exp(np.outer(t, r1))) / r1.imag
    e1, e2 = np.exp(np.outer(t, r1)), np.exp(np.outer(t, r2))
    return np.real((r1**derivative * e1 - r2**derivative * e2) / (r1 - r2))


def modal_compliance(s, poles, vectors, zeta: float) -> np.ndarray:
    """β(s) = Σ_q v_q v_qᵀ / (s² + 2ζλ_q s + λ_q), shape s.shape + (n, n)."""
    s = np.asarray(s, dtype=complex)
    lam = np.asarray(poles, dtype=float)
    V = np.asarray(vectors, dtype=float)
    inv = 1.0 / (s.ravel()[:, None] ** 2 + 2 * zeta * lam[None, :] * s.ravel()[:, None] + lam[None, :])
    out = np.empty((inv.shape[0], V.shape[0], V.shape[0]), dtype=complex)
    for p, w in enumerate(inv):                  # two real GEMMs per point (an einsum path was 10× slower)
        out[p] = (V * w.real) @ V.T + 1j * ((V * w.imag) @ V.T)
    return out.reshape(s.shape + (V.shape[0], V.shape[0]))


def modal_kernels(t, poles, vectors, zeta: float, derivatives=(0, 1, 2), chunk: int = 512):
    """(β, β̇, β̈)(t) of the modal sum (or those of ``derivatives``), each (len(t), n, n)."""
    t = np.asarray(t, dtype=float).ravel()
    V = np.asarray(vectors, dtype=float)
    n = V.shape[0]
    VV = (V[:, None, :] * V[None, :, :]).reshape(n * n, -1)
    out = [np.empty((t.size, n, n)) for _ in derivatives]
    for a in range(0, t.size, chunk):
        sl = slice(a, a + chunk)
        for o, d in zip(out, derivatives):
            o[sl] = (modal_series(t[sl], poles, zeta, d) @ VV.T).reshape(-1, n, n)
    return tuple(out)


def _parity_gram_series(t, theta, U, zeta, mode_block: int = 2048) -> np.ndarray:
    """G(t) = U diag(z̈(t)) Uᵀ of one parity's quadrature (θ, U) at the times t, packed: (len(t), b(b+1)/2),
    the entries a ≤ b of the symmetric G in :func:`numpy.triu_indices` order.

    Summed over blocks of ``mode_block`` modes, so that the products U_a U_b of one block, not of all
    P modes (b(b+1)/2 × P: 1.2 GB at N = 48), are held at a time; the symmetry halves the GEMM.
    """
    iu, ju = np.triu_indices(U.shape[0])
    out = np.zeros((np.size(t), iu.size))
    for a in range(0, theta.size, mode_block):
        sl = slice(a, a + mode_block)
        out += modal_series(t, theta[sl], zeta, 2) @ (U[iu, sl] * U[ju, sl]).T
    return out


def _canonical(c: LanczosCoefficients, packed) -> np.ndarray:
    """C G Cᵀ (T, n, n) in canonical coordinates from one parity's packed G (T, b(b+1)/2), C = M_F^{-1/2}·basis."""
    b = c.basis.shape[1]
    iu, ju = np.triu_indices(b)
    G = np.empty((packed.shape[0], b, b))
    G[:, iu, ju] = packed
    G[:, ju, iu] = packed
    C = c.scale[:, None] * c.basis
    return np.einsum("ia,tab,jb->tij", C, G, C, optimize=True)


def _parity_ddot(t, c: LanczosCoefficients, theta, U, zeta):
    """β̈(t) contribution of one parity in canonical coordinates, (len(t), n, n).

    Evaluated as C G(t) Cᵀ with G = U diag(z̈(t)) Uᵀ in the parity's b = n/2 coordinates
    (:func:`_parity_gram_series`): a quarter of the work of the canonical outer products.
    """
    return _canonical(c, _parity_gram_series(t, theta, U, zeta))


def _estimate_t(coefficients, quads, quads_coarse, zeta, t, chunk: int = 256):
    """max_t |β̈_k − β̈_{k−Δ}| / max_t |β̈_k| over the grid t (parity-wise evaluation).

    Returns that number, the per-time difference relative to the same max (len(t),) and the per-time
    max |β̈_k(t)| over the entries (len(t),), which give the estimate of any shorter window
    (:meth:`ModalFit.error_t_within`).

    Each parity's G(t) is formed once on the whole grid, packed (:func:`_parity_gram_series`: 43 MB per
    parity and quadrature at N = 24 and t_window = 200, 170 MB at N = 48); the canonical n × n values,
    whose maxima are wanted, only per ``chunk`` of times.
    """
    fine = [_parity_gram_series(t, th, U, zeta) for (th, U) in quads]
    diff = []
    for f, (th, U) in zip(fine, quads_coarse):
        d = _parity_gram_series(t, th, U, zeta)
        np.subtract(f, d, out=d)
        diff.append(d)
    err = np.zeros(t.size)
    peak_t = np.zeros(t.size)
    for a in range(0, t.size, chunk):
        sl = slice(a, a + chunk)
        peak_t[sl] = np.abs(sum(_canonical(c, f[sl]) for c, f in zip(coefficients, fine))).max(axis=(1, 2))
        err[sl] = np.abs(sum(_canonical(c, d[sl]) for c, d in zip(coefficients, diff))).max(axis=(1, 2))
    peak = float(peak_t.max())
    return float(err.max() / peak), err / peak, peak_t


def _assemble(coefficients, quads):
    poles, vecs = [], []
    for c, (theta, U) in zip(coefficients, quads):
        poles.append(theta)
        vecs.append(c.scale[:, None] * (c.basis @ U))
    lam = np.concatenate(poles)
    V = np.concatenate(vecs, axis=1)
    order = np.argsort(lam, kind="stable")
    return lam[order], V[:, order]


# ---------------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------------

def blocks_for_window(t_window: float, speed: float = 1.0) -> int:
    """Blocks of the quadrature for a window: ceil(speed · t_window / 2.3) + 10 (measured reflection rule).

    ``speed``: the fastest wave speed of the far field relative to the half-plane's (of a layered medium,
    :func:`medium_speed`): the chain's end reflects after a time inversely proportional to it.

    >>> blocks_for_window(100.0), blocks_for_window(200.0), blocks_for_window(100.0, speed=2.0)
    (54, 97, 97)
    """
    return int(math.ceil(float(speed) * float(t_window) / 2.3)) + 10


def medium_speed(medium) -> float:
    """max √(e/r) over the layers (1 for the half-plane, ``medium`` None): the far field's fastest waves
    relative to the top layer's, which set how soon a k-block chain's end answers (:func:`blocks_for_window`)."""
    return 1.0 if medium is None else medium.speed_ratio


@dataclass(frozen=True, eq=False)
class ModalFit:
    """A passive modal compliance β(s) ≈ Σ_q v_q v_qᵀ / (s² + 2ζλ_q s + λ_q) on Γ (dimensionless).

    Attributes
    ----------
    N, zeta : near-field dimension and damping ratio.
    t_window, tol : the time window (0, t_window] and the target the fit was chosen for.
    poles : (P,) λ_q > 0, ascending (frequency squared of the undamped far field).
    vectors : (n, P) residue vectors v_q in the canonical Γ order, n = 2(3N+1); every pole has a
        rank-one residue, so P is both the number of poles and of rank-one components.
    error_t : estimated max |Δβ̈(t)| / max |β̈| over the window (see the module docstring).
    error_s : estimated max |Δβ(s)| / max|β(s)| over :func:`check_points` (per point: ``info``).
    blocks : quadrature blocks k (P = k n, less deflated directions).
    info : provenance and diagnostics (hash, timings, sum-rule and moment residuals, per-point errors).
    medium : the layered far field (:class:`hexbem.layers.Layering`, proportionally damped, ζ its common
        ζ′) or None for the half-plane.
    """

    N: int
    zeta: float
    t_window: float
    tol: float
    poles: np.ndarray
    vectors: np.ndarray
    error_t: float
    error_s: float
    blocks: int
    info: Mapping = field(default_factory=dict)
    medium: object = None

    @property
    def n_poles(self) -> int:
        return int(self.poles.size)

    @property
    def n_components(self) -> int:
        return int(self.vectors.shape[1])

    @property
    def reached(self) -> bool:
        return bool(self.error_t <= self.tol)

    def error_t_within(self, t_window: float) -> float:
        """The estimate ``error_t`` restricted to (0, t_window]: max |Δβ̈| / max|β̈| over the check times ≤ t_window.

        A fit is accurate on its whole window, so on any shorter one; only the normalisation changes (max|β̈|
        over the shorter window; it is reached at t ≈ 0.7, so the two agree for t_window ≥ 1). From the
        per-time histories in ``info`` (``error_t_history``, ``beta_ddot_peak_history``, grid
        ``dt_check``·1, 2, …); inf beyond the fit's window, ``error_t`` for its own window when the
        histories are missing (a fit built by hand).
        """
        t_window = float(t_window)
        if t_window > self.t_window * (1 + 1e-12):
            return math.inf
        diff = self.info.get("error_t_history")
        peak = self.info.get("beta_ddot_peak_history")
        if diff is None or peak is None:
            return float(self.error_t) if t_window >= self.t_window else math.nan
        diff, peak = np.asarray(diff, dtype=float), np.asarray(peak, dtype=float)
        # the check grid of modal_fit: t_j = j dt_check, j = 1..ceil(t_window/dt_check)
        j = min(len(diff), max(1, int(math.ceil(t_window / float(self.info["dt_check"]) - 1e-9))))
        return float(diff[:j].max() * peak.max() / peak[:j].max())

    def serves(self, t_window: float) -> bool:
        """Whether this fit meets its tolerance on (0, t_window] (:meth:`error_t_within` ≤ ``tol``)."""
        return bool(self.error_t_within(t_window) <= self.tol)

    def compliance(self, s) -> np.ndarray:
        """β(s) of the fit, shape s.shape + (n, n)."""
        return modal_compliance(s, self.poles, self.vectors, self.zeta)

    def kernels(self, t, derivatives=(0, 1, 2)):
        """(β, β̇, β̈)(t) of the fit (closed-form oscillator originals), each (len(t), n, n)."""
        return modal_kernels(t, self.poles, self.vectors, self.zeta, derivatives)

    def convolution(self, stabilization: float = 0.0):
        """The recursive history convolution :class:`~hexbem.convolution.ModalConvolution` of this fit."""
        from .convolution import ModalConvolution

        # Every residue vector lies in one mirror parity: the products with V run on the two parity blocks.
        conv = ModalConvolution(self.poles, self.vectors, self.zeta, np.diag(inverse_far_mass(self.N, self.medium)),
                                subspaces=parity_bases(self.N))
        if stabilization:
            conv.stabilization = stabilization
        return conv


def _check(N, zeta, t_window, tol, medium=None):
    N = geo._check_dimension(N)
    medium, zeta = gr.check_medium(medium, zeta)
    if medium is not None:
        check_proportional(medium)
        medium.check_row(N, "the near field's bottom row (Γ)")
    for name, v in (("t_window", t_window), ("tol", tol)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if tol >= 1:
        raise ValueError(f"tol must be < 1 (relative accuracy), got {tol!r}")
    if zeta * zeta * gr.W_MAX_INTERFACE * medium_speed(medium) ** 2 >= 1 - 1e-6:
        raise ValueError(f"zeta = {zeta} makes some far-field modes (nearly) critically damped, which "
                         "ModalConvolution does not support; the modal fit needs zeta^2 * 2.05 * max(E/rho "
                         "ratio) < 1")
    return N, zeta, float(t_window), float(tol), medium


def check_proportional(medium) -> None:
    """``ValueError`` unless every layer of ``medium`` has the same C_e/K_e (ζ√(r/e)): only then is the far
    field an undamped operator with C = 2ζ′K (correspondence principle) and the Gauss quadrature a sum of
    damped oscillators. A non-proportionally damped far field (modes coupled by C) has no such passive
    representation here."""
    if not medium.proportional:
        losses = ", ".join(f"{layer.loss:.4g}" for layer in medium.layers)
        raise ValueError("the modal fit needs every layer's C_e/K_e equal, i.e. damping_ratio * sqrt(density / "
                         f"youngs_modulus) the same in units of the top layer (here {losses}): the layers are not "
                         "proportionally damped")


def modal_fit(N: int, zeta: float | None = None, t_window: float = 100.0, tol: float = 1e-8,
              progress: Callable[[int, int], None] | None = None, blocks: int | None = None,
              dt_check: float = 0.1, max_growth: int = 6, medium=None) -> ModalFit:
    """The far field's compliance on Γ as damped oscillators, accurate on 0 < t ≤ t_window.

    The half-plane with damping ratio ``zeta`` (default 0.2), or a proportionally damped layered
    ``medium`` (:class:`hexbem.layers.Layering`; ζ is then its common ζ′, the top layer's damping ratio:
    leave ``zeta`` out). Block Gauss quadrature of the Stieltjes measure of β0 (module docstring): k
    blocks, starting from :func:`blocks_for_window` with the medium's :func:`medium_speed` (or ``blocks``),
    grown by :data:`BLOCK_DELTA` while the estimate
    ``error_t`` (β̈ of k against k − Δ blocks on the grid ``dt_check``) exceeds ``tol``, at most
    ``max_growth`` times (with ``blocks`` given: exactly that many, no growth). If the estimate still
    exceeds ``tol`` the result has ``reached`` False (this function does not refuse,
    :func:`modal_fit_for_case` does). ``progress(done, total)`` is called as Lanczos blocks complete
    (total = 2·blocks; not called when the recurrence is already in memory), then
    ``progress(done, total, "eigen-solve")`` per eigen-decomposition of one parity's block Jacobi
    matrix (two per quadrature, at k and k − Δ blocks: about half of the fit's time at N = 48).

    Returns a :class:`ModalFit` (dimensionless; Eqs. 7–8 and 44–46; hexbem.conventions §4).
    """
    t0 = _time.perf_counter()
    N, zeta, t_window, tol, medium = _check(N, zeta, t_window, tol, medium)
    k = int(blocks) if blocks is not None else blocks_for_window(t_window, medium_speed(medium))
    k = max(k, BLOCK_DELTA + 1)
    budget = k + BLOCK_DELTA * (max_growth if blocks is None else 0)
    coeffs = lanczos_coefficients(N, k if blocks is not None else k + BLOCK_DELTA, progress, medium)
    t = dt_check * np.arange(1, int(math.ceil(t_window / dt_check - 1e-9)) + 1)
    timing = {"eigh": 0.0, "estimate": 0.0}
    cache = {}
    solves = {"done": 0, "total": 2 * len(coeffs)}

    def quads(*kks):
        nonlocal coeffs
        todo = [kk for kk in kks if kk not in cache]
        if todo and max(todo) > coeffs[0].blocks:
            coeffs = lanczos_coefficients(N, min(budget, max(todo) + BLOCK_DELTA), progress, medium)
        a = _time.perf_counter()
        jobs = [(kk, i) for kk in todo for i in range(len(coeffs))]

        def solved():
            solves["done"] += 1
            if progress is not None:
                progress(solves["done"], max(solves["total"], solves["done"]), "eigen-solve")

        # The eigen-solves release the GIL (hexbem.bandeig): those of the two parities (and of the k and
        # k − Δ quadratures) run on two threads.
        results = _on_threads([partial(_parity_quadrature, coeffs[i], kk) for kk, i in jobs], on_done=solved)
        done = dict(zip(jobs, results))
        for kk in todo:
            cache[kk] = tuple(done[(kk, i)] for i in range(len(coeffs)))
        timing["eigh"] += _time.perf_counter() - a
        return tuple(cache[kk] for kk in kks)

    history = []
    while True:
        fine, coarse = quads(k, k - BLOCK_DELTA)
        a = _time.perf_counter()
        err_t, err_hist, peak_hist = _estimate_t(coeffs, fine, coarse, zeta, t)
        timing["estimate"] += _time.perf_counter() - a
        history.append((k, err_t))
        if err_t <= tol or k + BLOCK_DELTA > budget:
            break
        cache.pop(k - BLOCK_DELTA, None)
        k += BLOCK_DELTA
        solves["total"] += len(coeffs)    # the next quadrature (k − Δ is the current one, cached)
    lam, V = _assemble(coeffs, fine)
    lam_c, V_c = _assemble(coeffs, coarse)
    s_check = check_points(zeta, t_window)
    b_f = modal_compliance(s_check, lam, V, zeta)
    b_c = modal_compliance(s_check, lam_c, V_c, zeta)
    err_s_pts = np.abs(b_f - b_c).max(axis=(1, 2)) / np.abs(b_f).max(axis=(1, 2))
    # invariants: sum rule and moments (against the exact moments of the patch, hexbem.kernel.MomentSeries)
    minv = inverse_far_mass(N, medium)
    sum_rule = float(np.abs(V @ V.T - np.diag(minv)).max() / minv.max())
    if zeta * zeta * lam.max() >= 1 - 1e-6:   # the a-priori bound of _check should make this unreachable
        raise ValueError(f"zeta = {zeta}: the far-field mode at lambda = {lam.max():.4g} is (nearly) critically "
                         "damped, which ModalConvolution does not support")
    wall = _time.perf_counter() - t0
    info = {
        "hash": modal_hash(N, zeta, tol, dt_check=dt_check, medium=medium),
        "code_version": MODAL_CODE_VERSION,
        "method": "block Gauss quadrature (block Lanczos from Gamma on the far-field patch, both parities)",
        "medium": "half-plane" if medium is None else medium.describe(),
        "block_delta": BLOCK_DELTA,
        "dt_check": dt_check,
        "growth_history": history,
        "error_t_history": err_hist,
        "beta_ddot_peak_history": peak_hist,
        "error_s_points": err_s_pts,
        "s_check": s_check,
        "sum_rule_residual": sum_rule,
        "min_pole": float(lam.min()),
        "max_pole": float(lam.max()),
        "min_subdiagonal": min(c.min_subdiagonal for c in coeffs),
        "deflated_directions": int(sum(c.deflated for c in coeffs)),
        "time_lanczos": coeffs[0].seconds,
        "time_eigh": timing["eigh"],
        "time_estimate": timing["estimate"],
        "wall_time": wall,
        "hexbem_version": __version__,
    }
    return ModalFit(N=N, zeta=zeta, t_window=t_window, tol=tol, poles=lam, vectors=V, error_t=err_t,
                    error_s=float(err_s_pts.max()), blocks=k, info=info, medium=medium)


# ---------------------------------------------------------------------------------------------
# Storage: files and the far-field store (hexbem.cache)
# ---------------------------------------------------------------------------------------------

def modal_hash(N: int, zeta: float, tol: float, *, dt_check: float = 0.1, medium=None) -> str:
    """SHA-256 (hex) of what defines a fit except its window: N, ζ, tol, dt_check, :data:`MODAL_CODE_VERSION`
    and a layered ``medium``'s :meth:`~hexbem.layers.Layering.fingerprint` (the half-plane's key has none).

    The key of the far-field store (:mod:`hexbem.cache`): a fit for a window serves every shorter one of the
    same key (:meth:`ModalFit.serves`), so the window is recorded in the file, not hashed.

    >>> modal_hash(8, 0.2, 1e-8) == modal_hash(8, 0.2, 1.0e-8, dt_check=0.1)
    True
    >>> modal_hash(8, 0.2, 1e-8) == modal_hash(8, 0.25, 1e-8)
    False
    """
    doc = {"code": MODAL_CODE_VERSION, "N": int(N), "zeta": repr(float(zeta)), "tol": repr(float(tol)),
           "dt_check": repr(float(dt_check))}
    if medium is not None:
        doc["medium"] = medium.fingerprint()
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _jsonable(obj):
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return [_jsonable(x) for x in obj.tolist()]
    if isinstance(obj, (list, tuple)):
        return [_jsonable(x) for x in obj]
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


#: info entries stored as variables on ``check_time`` (per check time) rather than in the JSON attribute.
_HISTORIES = {"error_t_history": "estimated |beta_ddot_k - beta_ddot_(k-4)| per check time, max over entries, "
                                 "relative to max |beta_ddot_k| over the window",
              "beta_ddot_peak_history": "max |beta_ddot_k| over the entries per check time"}
#: info entries that are not kept in a file (the origin and path of a loaded fit are where it was found).
_NOT_STORED = ("hash", "origin", "path", "t_requested", "error_t_requested", *_HISTORIES)


def _modal_dataset(fit: ModalFit):
    import xarray as xr

    from .results import REFERENCE

    n = fit.vectors.shape[0]
    parts = np.asarray(geo.interface(fit.N), dtype=np.int32)
    data = {"poles": xr.Variable(("pole",), fit.poles, {"units": "1", "long_name": "pole lambda_q (frequency squared, undamped)"}),
            "vectors": xr.Variable(("row", "pole"), fit.vectors,
                                   {"units": "1", "long_name": "rank-one residue vector v_q on Gamma (canonical order)"})}
    coords = {"row": ("row", np.arange(n, dtype=np.int32)),
              "dof_m": ("row", np.repeat(parts[:, 0], 2)), "dof_n": ("row", np.repeat(parts[:, 1], 2)),
              "dof_component": ("row", np.tile(np.array([0, 1], dtype=np.int8), n // 2))}
    if all(fit.info.get(name) is not None for name in _HISTORIES):
        hist = {name: np.asarray(fit.info[name], dtype=np.float64) for name in _HISTORIES}
        dt_check = float(fit.info["dt_check"])
        coords["check_time"] = ("check_time", dt_check * np.arange(1, len(hist["error_t_history"]) + 1),
                                {"units": "1", "long_name": "check times of the error estimate"})
        for name, long_name in _HISTORIES.items():
            data[name] = xr.Variable(("check_time",), hist[name], {"units": "1", "long_name": long_name})
    ds = xr.Dataset(data, coords=coords)
    info = {k: v for k, v in fit.info.items() if k not in _NOT_STORED}
    ds.attrs.update({
        "title": f"hexbem modal far-field compliance on Gamma, N = {fit.N}",
        "references": REFERENCE, "hexbem_version": __version__, "N": np.int32(fit.N), "zeta": fit.zeta,
        "t_window": fit.t_window, "tol": fit.tol, "error_t": fit.error_t, "error_s": fit.error_s,
        "blocks": np.int32(fit.blocks), "modal_hash": str(fit.info["hash"]),
        "info": json.dumps(_jsonable(info)),
    })
    if fit.medium is not None:
        ds.attrs["medium"] = json.dumps(fit.medium.fingerprint())
    return ds


def _fit_from_dataset(ds, path) -> ModalFit:
    if "poles" not in ds or "modal_hash" not in ds.attrs:
        raise ValueError(f"{path}: not a hexbem modal fit file")
    info = json.loads(ds.attrs.get("info", "{}"))
    for name in _HISTORIES:
        if name in ds:
            info[name] = np.asarray(ds[name].values, dtype=float)
    info.update(hash=str(ds.attrs["modal_hash"]), path=str(path))
    medium = None
    if "medium" in ds.attrs:
        from .layers import Layering

        medium = Layering.from_fingerprint(json.loads(ds.attrs["medium"]))
    return ModalFit(N=int(ds.attrs["N"]), zeta=float(ds.attrs["zeta"]), t_window=float(ds.attrs["t_window"]),
                    tol=float(ds.attrs["tol"]), poles=np.asarray(ds.poles.values, dtype=float),
                    vectors=np.ascontiguousarray(ds.vectors.values, dtype=float),
                    error_t=float(ds.attrs["error_t"]), error_s=float(ds.attrs["error_s"]),
                    blocks=int(ds.attrs["blocks"]), info=info, medium=medium)


def save_modal_fit(fit: ModalFit, path) -> Path:
    """Write a fit to netCDF (atomic, float64, with a checksum: :func:`hexbem.cache.write_checked`).

    Variables ``poles`` (pole), ``vectors`` (row, pole) and, on ``check_time``, the per-time error
    estimate ``error_t_history`` and ``beta_ddot_peak_history`` (what :meth:`ModalFit.error_t_within`
    needs); attributes N, zeta, t_window, tol, error_t, error_s, blocks, ``modal_hash`` and ``info`` (JSON).
    """
    from . import cache

    return cache.write_checked(_modal_dataset(fit), path)


def load_modal_fit(path) -> ModalFit:
    """Read a fit written by :func:`save_modal_fit`; raises :class:`hexbem.cache.DamagedEntry` (a ValueError)
    if its checksum does not match (files written before checksums are read unverified)."""
    from . import cache

    return _fit_from_dataset(cache.read_checked(path, require=False), path)


def _case_request(case, t_end):
    """(N, ζ, window, tol, key) of a case's modal fit."""
    N = case.lattice.N
    zeta = float(case.medium.damping_ratio)
    t_win = float(case.time.end if t_end is None else t_end)
    tol = float(case.boundary.kernel_tolerance)
    return N, zeta, t_win, tol, modal_hash(N, zeta, tol, medium=case.layering)


def modal_store_path(case, t_end: float | None = None, store=None) -> Path | None:
    """The store file that :func:`modal_fit_for_case` would try first for ``case`` (window ``t_end``, default
    ``case.time.end``), or None if no stored fit is long enough (the next call fits).

    By name only (:func:`hexbem.cache.serving_entry`); the file is verified when it is used.
    """
    from . import cache

    N, _, t_win, _, key = _case_request(case, t_end)
    return cache.serving_entry("modal", N, key, t_win, store)


def modal_fit_for_case(case, t_end: float | None = None, progress=None, store=None) -> ModalFit:
    """The modal fit of a ``bem`` case's far field (the half-plane, or its proportionally damped layered medium),
    from the far-field store or fitted and stored.

    N = ``case.lattice.N``, ζ = ``case.medium.damping_ratio``, window = ``t_end`` (default
    ``case.time.end``), tol = ``case.boundary.kernel_tolerance``. The store (:mod:`hexbem.cache`; root
    ``store``, default ``$HEXBEM_CACHE_DIR`` or the user cache directory) is shared by every case: the
    shortest stored fit of the same :func:`modal_hash` whose window is ≥ the requested one and that
    :meth:`~ModalFit.serves` it is reused; otherwise a fit for exactly this window is computed
    (``progress`` as in :func:`modal_fit`) and stored — only if its estimate meets the tolerance — and
    the shorter fits of the key are deleted. A fit found damaged is removed with a warning and replaced.

    The returned fit keeps its own window (``t_window`` ≥ the request); ``info`` adds ``origin``
    ("reused" or "computed"), ``path`` (the store file), ``t_requested`` and ``error_t_requested``
    (:meth:`~ModalFit.error_t_within` the request).

    Raises ``ValueError`` ("requested accuracy not reached …") when the fit does not meet the tolerance.
    """
    from . import cache

    N, zeta, t_win, tol, key = _case_request(case, t_end)

    def load(path):
        fit = _fit_from_dataset(cache.read_checked(path), path)
        cache.check_key(path, fit.info["hash"], key)
        return fit

    def compute():
        fit = modal_fit(N, zeta, t_win, tol, progress=progress, medium=case.layering)
        if not fit.reached:
            raise ValueError(f"requested accuracy not reached: modal fit estimate {fit.error_t:.2e} > tolerance "
                             f"{tol:.2e} (N = {N}, t_window = {t_win:g}, {fit.blocks} blocks); raise "
                             "[boundary] kernel_tolerance")
        return fit

    fit, path, origin = cache.fetch("modal", N, key, t_win, load=load, compute=compute, save=save_modal_fit,
                                    accept=lambda f: f.serves(t_win), store=store)
    info = dict(fit.info)
    info.update(origin=origin, path=str(path), t_requested=t_win, error_t_requested=fit.error_t_within(t_win))
    return replace(fit, info=info)
