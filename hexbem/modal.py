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
:class:`hexbem.modalconvolution.ModalConvolution` advances exactly per step (Eqs. 45–46 without a history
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
(:func:`hexbem.lanczos._cholesky_qr2`), an estimate that forms each parity's G(t) once, packed by symmetry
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
earlier ones to rounding (|diag R| ~ 1e-11): they are dropped (deflation, :data:`hexbem.lanczos.DEFLATION_TOL`) and the
later blocks are smaller; ``info["deflated_directions"]`` counts them. The half-plane never deflates.

Units: everything is dimensionless (hexbem.conventions §1). Paper: Eqs. (7)–(8) define β, Eqs. (44)–(46) the
boundary equation that :class:`~hexbem.modalconvolution.ModalConvolution` evaluates with (1).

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
import time as _time
from dataclasses import dataclass, field
from functools import partial
from typing import Callable, Mapping

import numpy as np

from . import __version__
from . import bandeig
from . import geometry as geo
from . import greens as gr
from .boundary import inverse_far_mass
from .lanczos import LanczosCoefficients, lanczos_coefficients, parity_bases
from .threads import on_threads

__all__ = [
    "MODAL_CODE_VERSION", "BLOCK_DELTA", "check_points", "ModalFit", "LanczosCoefficients", "modal_fit",
    "lanczos_coefficients", "gauss_quadrature", "parity_bases", "blocks_for_window", "modal_series",
    "modal_compliance", "modal_kernels", "modal_hash", "inverse_far_mass", "medium_speed", "check_proportional",
]

#: Bumped whenever the numerics of the fit change (part of :func:`modal_hash`).
MODAL_CODE_VERSION = "modal-1 (block Lanczos Gauss quadrature, parity split, k vs k-4 estimate)"
#: Blocks between the fit and the coarser quadrature it is judged against.
BLOCK_DELTA = 4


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
        """The recursive history convolution :class:`~hexbem.modalconvolution.ModalConvolution` of this fit."""
        from .modalconvolution import ModalConvolution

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
    :func:`hexbem.modalstore.modal_fit_for_case` does). ``progress(done, total)`` is called as Lanczos blocks
    complete (total = 2·blocks; not called when the recurrence is already in memory), then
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
        results = on_threads([partial(_parity_quadrature, coeffs[i], kk) for kk, i in jobs], on_done=solved)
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
# The fit's identity (the far-field store's key, hexbem.modalstore)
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
