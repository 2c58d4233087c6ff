"""Laplace-domain Green's displacements of the viscoelastic half-plane of particles (Section 3).

Everything is dimensionless (hexbem.conventions §1); ζ is the damping ratio.

Method
------
*Correspondence principle* (hexbem.conventions §4). With w = −s²/(1 + 2ζs) the
damped lattice's dynamic stiffness is (1 + 2ζs)(K0 − w M), K0 the undamped
stiffness (full bond 1/3). So g_u(s) = G0(w)/(1 + 2ζs) and all work is done
for the undamped lattice at "frequency squared" w.

*Sheared coordinates.* Particle (m, n) = p·a1 + n·a2 with p = (m − n)/2,
a1 = (1, 0), a2 = (1/2, √3/2). The half-plane p ∈ ℤ, n ≥ 0 is translation
invariant in p; a Fourier series u_{p,n} = (1/2π)∫ û_n(θ) e^{iθp} dθ turns
each θ ∈ [0, 2π) into a block-tridiagonal chain in n with 2×2 blocks. The
blocks are assembled by the triangle rule (hexbem.conventions §3) from the two
triangle kinds of a layer between rows n and n + 1, so the free surface
(mass 1/2, half bonds, Eq. 31 with both R_x and R_z = 0) comes out by itself.
θ relates to the paper's wavenumber by θ = −κ_x, and a chain mode
u_n ∝ λⁿ to its vertical wavenumber by λ = e^{i√3κ_z/2} e^{−iκ_x/2}.

*Radiation condition.* Below the deepest row needed, the bulk recursion
A₋u_{n−1} + A₀u_n + A₊u_{n+1} = 0 has four modes per θ that come in pairs
λ, λ̃ with |λ| < 1 < |λ̃| whenever w is off the spectrum (|λ| = 1 means a
real Bloch wave, i.e. w an eigenvalue of a Hermitian dynamical matrix). The
two decaying ones give u_{n+1} = T u_n; the semi-infinite rest of the chain is
replaced by the effective last block S = A₀ + A₊T, computed by cyclic
reduction (no eigenvectors, no growing exponentials). Because the split
2 + 2 never degenerates on the connected set C \\ [0, w_max], S(θ, w) and
hence G0(w) are analytic there: the function computed is the analytic
continuation of the Laplace transform, on its principal branch, everywhere off
the spectral cut. In s the cut is the pair of arcs
s = −ζw ± i√(w − ζ²w²), 0 ≤ w ≤ w_max (see :func:`spectral_arc`).

*Quadrature.* The θ-integrand is periodic and analytic, so the trapezoid rule
converges geometrically. The number of points L is doubled (nested grids, old
points reused) until two levels agree to ``tol`` relative to the largest
entry; the finer level is returned. An L-point grid is processed as shifted
copies of a base grid of L0 points, each transformed by one FFT, so memory
stays bounded for any L.

>>> g = displacement(0.5, (0, 0), [(0, 0), (2, 0)])
>>> g.shape
(2, 2, 2)
>>> bool(abs(g[0, 0, 1]) < 1e-12 and abs(g[1, 0, 1] + g[1, 1, 0]) < 1e-12)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import geometry as geo

#: Stiffness of a half element (one triangle's share of a bond), in units of M ω0².
HALF_BOND = 1.0 / 6.0
#: Mass one triangle gives to each vertex, in units of M.
TRIANGLE_MASS = 1.0 / 6.0
#: Largest number of quadrature points before giving up (s too close to the spectrum).
MAX_POINTS = 2**19
#: θ points processed at once (bounds memory: one point costs ~64 (n_max+1)² bytes).
CHUNK_POINTS = 2048


# ---------------------------------------------------------------------------------------------
# Input checks and the s -> w map
# ---------------------------------------------------------------------------------------------

def check_zeta(zeta) -> float:
    """Return ζ as a float; ``ValueError`` unless it is a finite number ≥ 0."""
    try:
        z = float(zeta)
    except (TypeError, ValueError):
        raise ValueError(f"zeta (damping ratio) must be a real number >= 0, got {zeta!r}") from None
    if not (math.isfinite(z) and z >= 0):
        raise ValueError(f"zeta (damping ratio) must be a finite number >= 0, got {zeta!r}")
    return z


def check_tol(tol) -> float:
    t = float(tol)
    if not (0 < t < 1):
        raise ValueError(f"tol must be in (0, 1), got {tol!r}")
    return max(t, 1e-15)


def frequency_squared(s, zeta=0.2) -> np.ndarray:
    """w = −s²/(1 + 2ζs), the undamped lattice's frequency squared that corresponds to s (hexbem.conventions §4).

    >>> complex(frequency_squared(1j, zeta=0.0)).real
    1.0
    """
    s = np.asarray(s, dtype=complex)
    return -(s * s) / (1.0 + 2.0 * check_zeta(zeta) * s)


def _band_maximum(points: int = 721) -> float:
    """Top of the bulk band: max over the Brillouin zone of the largest eigenvalue of the dynamical matrix."""
    # D(q) = Σ_j (2/3)(1 − cos q·a_j) d_j d_jᵀ over the three bond directions (bond stiffness 1/3, mass 1).
    t = np.linspace(-np.pi, np.pi, points)
    t1, t2 = np.meshgrid(t, t, indexing="ij")
    dirs = [(1.0, 0.0), (0.5, geo.SQRT3 / 2), (-0.5, geo.SQRT3 / 2)]
    phases = [t1, t2, t2 - t1]
    D = np.zeros(t1.shape + (2, 2))
    for (dx, dz), ph in zip(dirs, phases):
        d = np.array([dx, dz])
        D += (2.0 / 3.0) * (1.0 - np.cos(ph))[..., None, None] * np.outer(d, d)
    return float(np.linalg.eigvalsh(D).max())


#: Top of the bulk spectrum of the undamped lattice in w (frequency squared): the band is [0, W_MAX].
#: The maximum is at the M points of the Brillouin zone, where D = (4/3)(d1 d1ᵀ + d2 d2ᵀ) has eigenvalue 2.
W_MAX = 2.0


def spectral_arc(zeta=0.2, num: int = 201, w_max: float = W_MAX) -> np.ndarray:
    """The upper spectral arc in s: s(w) = −ζw + i√(w − ζ²w²) for w ∈ [0, w_max] (complex array).

    β(s), χ(s) and g_u(s) are analytic in the whole s-plane except on this arc,
    its mirror image in the real axis and (for ζ > 0) the removable point
    s = −1/(2ζ). Inverse-Laplace contours must pass to the right of both arcs.
    For ζ²w > 1 the arc would leave the imaginary direction; for the lattice's
    w_max = 2 this needs ζ > 0.707, and then the arc also covers the negative
    real points s = −ζw ± √(ζ²w² − w).

    >>> arc = spectral_arc(0.2, num=3)
    >>> arc.round(3).tolist()
    [0j, (-0.2+0.98j), (-0.4+1.356j)]
    """
    z = check_zeta(zeta)
    w = np.linspace(0.0, w_max, num)
    return -z * w + 1j * np.sqrt((w - z * z * w * w).astype(complex))


#: Upper end of the real w-interval on which the far field *with its cavity* (the operator whose Γ-block
#: resolvent is β0) can be singular: besides the band [0, 2] it has a few eigenvalues of modes localised
#: at Γ just above the band, measured at w ≈ 2.0007, 2.02247 (twice) for N = 8 and 12, ≤ 2.0485 for N = 1.
W_MAX_INTERFACE = 2.05


def spectral_distance(w) -> np.ndarray:
    """Distance of w (complex) from the spectral interval [0, W_MAX] of the undamped half-plane."""
    w = np.asarray(w, dtype=complex)
    x = np.clip(w.real, 0.0, W_MAX)
    return np.abs(w - x)


def check_laplace_parameter(s, zeta=0.2, what: str = "s", w_max: float = W_MAX) -> np.ndarray:
    """Validate s (scalar or array); return w = −s²/(1 + 2ζs).

    ``ValueError`` if s is not finite, lies on a spectral arc (w on [0, w_max],
    including s = 0 itself) or at s = −1/(2ζ) where the bonds carry no stiffness.
    Points with Re s < 0 off the arcs are in the analytic region and allowed.
    """
    z = check_zeta(zeta)
    s = np.asarray(s, dtype=complex)
    if not np.all(np.isfinite(s)):
        raise ValueError(f"{what} must be finite")
    k = 1.0 + 2.0 * z * s
    if np.any(np.abs(k) < 1e-12):
        raise ValueError(f"{what} = -1/(2 zeta) = {-0.5 / z:g} makes the bond stiffness 1 + 2 zeta s vanish; "
                         "shift the point (beta is regular there but not computed)")
    w = -(s * s) / k
    bad = _on_spectrum(w, w_max)
    if np.any(bad):
        sb = s[bad].ravel()[0]
        raise ValueError(
            f"{what} = {complex(sb):.6g} lies on the spectral arc of the half-plane (w = -s^2/(1+2 zeta s) in "
            f"[0, {w_max:g}]), where the Green's functions are singular; allowed are all s off the arcs "
            f"s = -zeta w +/- i sqrt(w - zeta^2 w^2), 0 <= w <= {w_max:g} (e.g. any Re s > 0)")
    return w


def _on_spectrum(w, w_max=W_MAX) -> np.ndarray:
    w = np.asarray(w, dtype=complex)
    x = np.clip(w.real, 0.0, w_max)
    return np.abs(w - x) <= 1e-13 * np.maximum(1.0, np.abs(w))


def check_frequency_squared(w, what: str = "w", w_max: float = W_MAX) -> np.ndarray:
    """Validate w (scalar or array) for the undamped lattice: ``ValueError`` if not finite or on [0, w_max].

    ``w_max`` is :data:`W_MAX` for the half-plane's Green's functions and
    :data:`W_MAX_INTERFACE` for χ and β, whose far field with a cavity also
    has isolated eigenvalues just above the band.
    """
    w = np.asarray(w, dtype=complex)
    if not np.all(np.isfinite(w)):
        raise ValueError(f"{what} must be finite")
    bad = _on_spectrum(w, w_max)
    if np.any(bad):
        wb = w[bad].ravel()[0]
        raise ValueError(f"{what} = {complex(wb):.6g} lies on the real interval [0, {w_max:g}] where the undamped "
                         "lattice's operator has its spectrum and the Green's functions are singular; "
                         "use any w off that interval")
    return w


# ---------------------------------------------------------------------------------------------
# Chain blocks by the triangle rule
# ---------------------------------------------------------------------------------------------
#
# Internally a batch of 2×2 matrices is stored component-first, shape (2, 2, *batch): numpy's stacked
# matmul is an order of magnitude slower than explicit component arithmetic for 2×2 blocks.

# The two triangle kinds of the layer between rows n (top, r = 0) and n + 1 (bottom, r = 1), as
# (p offset, row) of their vertices: "up" {(m, n), (m+2, n), (m+1, n+1)} anchored at p = 0, row n, and
# "down" {(m, n+1), (m+1, n), (m+2, n+1)} anchored at p = 0, row n + 1.
_LAYER_TRIANGLES = (((0, 0), (1, 0), (0, 1)), ((0, 1), (1, 0), (1, 1)))


def _layer_terms():
    """Constant data of the layer: list of (row_a, row_b, dp = p_b − p_a, k d dᵀ) for each triangle edge."""
    terms = []
    for tri in _LAYER_TRIANGLES:
        for a, b in ((0, 1), (1, 2), (2, 0)):
            (pa, ra), (pb, rb) = tri[a], tri[b]
            xa, za = pa + ra / 2.0, ra * geo.SQRT3 / 2.0
            xb, zb = pb + rb / 2.0, rb * geo.SQRT3 / 2.0
            d = np.array([xb - xa, zb - za])
            d /= np.linalg.norm(d)
            terms.append((ra, rb, pb - pa, HALF_BOND * np.outer(d, d)))
    return terms


_TERMS = _layer_terms()


def _layer_stiffness_cf(theta) -> np.ndarray:
    """Layer stiffness symbol, component-first: shape (2, 2, 2, 2) + θ.shape as [r, r', a, b, ...]."""
    theta = np.asarray(theta, dtype=float)
    ex = theta.ndim * (None,)
    K = np.zeros((2, 2, 2, 2) + theta.shape, dtype=complex)
    for ra, rb, dp, kd in _TERMS:
        kd_ = kd[(...,) + ex]
        K[ra, ra] += kd_
        K[rb, rb] += kd_
        if dp == 0:
            K[ra, rb] -= kd_
            K[rb, ra] -= kd_
        else:
            ph = np.exp(1j * dp * theta)
            K[ra, rb] -= ph * kd_
            K[rb, ra] -= ph.conj() * kd_
    return K


def layer_stiffness(theta) -> np.ndarray:
    """Stiffness symbol of one layer of triangles: shape (2, 2) + θ.shape + (2, 2).

    ``K[r, r']`` couples row r (0 = top, 1 = bottom of the layer) to row r';
    an edge (a, b) with half bond k = 1/6 along d adds k ddᵀ to both diagonal
    blocks and −k ddᵀ e^{iθ(p_b − p_a)} to [r_a, r_b] (and its mirror). The
    layer gives mass 1/2 to each of its two rows (three vertices of 1/6 each).

    >>> K = layer_stiffness(np.array([0.0]))
    >>> bool(np.allclose(K[0, 0] + K[0, 1], 0) and np.allclose(K[1, 1] + K[1, 0], 0))
    True
    """
    K = _layer_stiffness_cf(theta)
    return np.moveaxis(np.moveaxis(K, 2, -1), 2, -1)


def _chain_blocks_cf(theta, w):
    K = _layer_stiffness_cf(theta)
    eye = np.eye(2)[(...,) + np.ndim(theta) * (None,)]
    A_s = K[0, 0] - (0.5 * w) * eye
    A0 = K[0, 0] + K[1, 1] - w * eye
    return A_s, A0, K[0, 1], K[1, 0]


def chain_blocks(theta, w):
    """Blocks of the half-plane chain at θ for frequency squared w (scalar).

    Returns ``(A_s, A0, Ap, Am)``, each θ.shape + (2, 2): the surface row's
    diagonal (one layer: mass 1/2, half surface bonds), the bulk diagonal (two
    layers: mass 1), and the couplings to the row below (A₊) and above (A₋).

    >>> A_s, A0, Ap, Am = chain_blocks(np.array([0.7]), 0.0)
    >>> bool(np.allclose(A0 + Ap + Am, 2 * A_s + Ap + Am))  # interior row = two surface halves
    True
    """
    return tuple(_cl(b) for b in _chain_blocks_cf(np.asarray(theta, dtype=float), w))


# ---------------------------------------------------------------------------------------------
# Small batched 2×2 algebra (component-first)
# ---------------------------------------------------------------------------------------------

def _cl(a: np.ndarray) -> np.ndarray:
    """Component-first (2, 2, ...) to component-last (..., 2, 2)."""
    return np.moveaxis(np.moveaxis(a, 0, -1), 0, -1)


def _cf(a: np.ndarray) -> np.ndarray:
    """Component-last (..., 2, 2) to component-first (2, 2, ...)."""
    return np.moveaxis(np.moveaxis(a, -1, 0), -1, 0)


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched 2×2 product, component-first, broadcasting over the batch dimensions."""
    out = a[:, 0:1] * b[0:1]
    out += a[:, 1:2] * b[1:2]
    return out


def _inv2(a: np.ndarray) -> np.ndarray:
    r = 1.0 / (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])
    out = np.empty_like(a)
    out[0, 0] = a[1, 1] * r
    out[1, 1] = a[0, 0] * r
    out[0, 1] = -a[0, 1] * r
    out[1, 0] = -a[1, 0] * r
    return out


def _norm2(a: np.ndarray) -> np.ndarray:
    return np.abs(a).max(axis=(0, 1))


# ---------------------------------------------------------------------------------------------
# Radiation closure by cyclic reduction
# ---------------------------------------------------------------------------------------------

def _bulk_closure_cf(A0, Ap, Am, max_iter: int = 80):
    eps_s = A0
    eps = A0
    alpha = Ap
    beta = Am
    scale = float((_norm2(A0) + _norm2(Ap)).max())
    for _ in range(max_iter):
        g = _inv2(eps)
        ag = _mm(alpha, g)
        bg = _mm(beta, g)
        agb = _mm(ag, beta)
        eps_s = eps_s - agb
        eps = eps - agb - _mm(bg, alpha)
        alpha = -_mm(ag, alpha)
        beta = -_mm(bg, beta)
        if float((_norm2(alpha) * _norm2(beta)).max()) <= 1e-20 * scale * scale:
            return eps_s
    raise ValueError("cyclic reduction for the radiation condition did not converge: w is on (or numerically "
                     "at) the bulk spectrum, where decaying and growing modes cannot be told apart")


def bulk_closure(A0, Ap, Am, max_iter: int = 80):
    """Effective block S = A₀ + A₊T of the semi-infinite bulk chain below a row, by cyclic reduction.

    Blocks in the usual (..., 2, 2) layout. T is the transfer matrix of the
    decaying modes, u_{n+1} = T u_n, i.e. the minimal solvent of
    A₋ + A₀T + A₊T² = 0; T = −S⁻¹A₋. Cyclic reduction (Sancho–Rubio
    decimation) converges quadratically, like (|λ_2|/|λ_3|)^(2^k) with λ_2 the
    slower decaying and λ_3 the slower growing mode; it fails only on the
    spectrum (|λ| = 1), reported as ``ValueError``.
    """
    return _cl(_bulk_closure_cf(_cf(np.asarray(A0)), _cf(np.asarray(Ap)), _cf(np.asarray(Am)), max_iter))


def transfer_matrix(theta, w):
    """Decaying-mode transfer T(θ, w) with u_{n+1} = T u_n in the bulk, shape θ.shape + (2, 2).

    Its eigenvalues are the two chain modes λ with |λ| < 1. In the paper's
    notation λ = e^{i√3κ_z/2} e^{−iκ_x/2} with κ_x = −θ (Eqs. 12–16).

    >>> T = transfer_matrix(np.array([0.3]), -0.5 + 0.2j)
    >>> bool(np.all(np.abs(np.linalg.eigvals(T)) < 1))
    True
    """
    _, A0, Ap, Am = _chain_blocks_cf(np.asarray(theta, dtype=float), complex(w))
    S = _bulk_closure_cf(A0, Ap, Am)
    return _cl(-_mm(_inv2(S), Am))


# ---------------------------------------------------------------------------------------------
# The chain's Green's matrix, per θ
# ---------------------------------------------------------------------------------------------

def _chain_greens_cf(theta, w, n_max: int, source_rows=None) -> np.ndarray:
    """Component-first chain Green's matrix of the half-plane: shape (2, 2, n_max + 1, n_src, L)."""
    theta = np.asarray(theta, dtype=float).ravel()
    A_s, A0, Ap, Am = _chain_blocks_cf(theta, complex(w))
    S = _bulk_closure_cf(A0, Ap, Am)
    n = n_max + 1
    D = [A0] * n
    D[0] = A_s
    D[-1] = D[-1] - A0 + S      # last row closed by the decaying modes: D + A₊T
    return _chain_solve_cf(D, [Ap] * (n - 1), [Am] * (n - 1), source_rows)


def _layered_chain_cf(theta, layering, coef, n_max: int, source_rows=None) -> np.ndarray:
    """Component-first chain Green's matrix of a layered medium (:class:`hexbem.layers.Layering` with
    :class:`~hexbem.layers.BandCoefficients` ``coef``): shape (2, 2, n_max + 1, n_src, L).

    Band b (rows b, b + 1) of layer k adds a_k K_layer(θ) − m_k/2 to both rows' diagonals and a_k K₀₁, a_k K₁₀
    to their couplings. A rigid base ends the chain at the row above it; an unbounded last layer closes it by
    its decaying modes, from a row whose bands above and below both belong to it.
    """
    theta = np.asarray(theta, dtype=float).ravel()
    K = _layer_stiffness_cf(theta)
    eye = np.eye(2)[..., None]
    depth = layering.depth
    n = depth if layering.rigid else max(n_max, depth + 1) + 1
    if n_max + 1 > n:
        raise ValueError(f"row {n_max} is not above the rigid base (row {depth}, fixed)")
    a, m = coef.a, coef.m
    top = [a[k] * K[0, 0] - (0.5 * m[k]) * eye for k in range(len(a))]
    bottom = [a[k] * K[1, 1] - (0.5 * m[k]) * eye for k in range(len(a))]
    up = [a[k] * K[0, 1] for k in range(len(a))]
    down = [a[k] * K[1, 0] for k in range(len(a))]
    # Rows 0 … n − 1 above a rigid base; without one the last row is the closure S, and the rows above it
    # (n − 1 of them) are built from their bands.
    built = n if layering.rigid else n - 1
    band = layering.band_layer(built)
    D = [top[band[0]]] + [bottom[band[i - 1]] + top[band[i]] for i in range(1, built)]
    if not layering.rigid:
        L = len(a) - 1
        D.append(_bulk_closure_cf(top[L] + bottom[L], up[L], down[L]))
    G = _chain_solve_cf(D, [up[band[i]] for i in range(n - 1)], [down[band[i]] for i in range(n - 1)],
                        source_rows)
    return G[:, :, : n_max + 1]


def _chain_solve_cf(D, Ap, Am, source_rows=None) -> np.ndarray:
    """Green's matrix of a block-tridiagonal chain, component-first (2, 2, n, n_src, L).

    ``D`` (n blocks) are the diagonal, ``Ap[i]`` couples row i to row i + 1 and ``Am[i]`` row i + 1 to row i
    (n − 1 each); every block is (2, 2, L). O(n) 2×2 operations per source row, vectorised over θ and sources.
    """
    n = len(D)
    # Left-connected (rows above eliminated) and right-connected (rows below) Green's blocks.
    sigL = [D[0]]
    gL = [_inv2(D[0])]
    for i in range(1, n):
        sigL.append(D[i] - _mm(_mm(Am[i - 1], gL[i - 1]), Ap[i - 1]))
        gL.append(_inv2(sigL[i]))
    gR = [None] * n
    gR[-1] = _inv2(D[-1])
    for i in range(n - 2, -1, -1):
        gR[i] = _inv2(D[i] - _mm(_mm(Ap[i], gR[i + 1]), Am[i]))
    rows = list(range(n)) if source_rows is None else [int(j) for j in source_rows]
    L = D[0].shape[-1]
    G = np.zeros((2, 2, n, len(rows), L), dtype=complex)
    rows_a = np.asarray(rows)
    for c, j in enumerate(rows):
        sig = sigL[j] if j == n - 1 else sigL[j] - _mm(_mm(Ap[j], gR[j + 1]), Am[j])
        G[:, :, j, c] = _inv2(sig)
    # Propagate away from each source row, vectorised over the source columns: below the source
    # u_i = −gR_i A₋ u_{i−1}, above it u_i = −gL_i A₊ u_{i+1}.
    full = rows == list(range(n))
    for i in range(1, n):
        cols = slice(0, i) if full else np.flatnonzero(rows_a < i)
        if full or len(cols):
            down = -_mm(gR[i], Am[i - 1])
            G[:, :, i, cols] = _mm(down[:, :, None], G[:, :, i - 1, cols])
    for i in range(n - 2, -1, -1):
        cols = slice(i + 1, n) if full else np.flatnonzero(rows_a > i)
        if full or len(cols):
            up = -_mm(gL[i], Ap[i])
            G[:, :, i, cols] = _mm(up[:, :, None], G[:, :, i + 1, cols])
    return G


def chain_greens(theta, w, n_max: int, source_rows=None) -> np.ndarray:
    """Green's matrix Ĝ_{n n'}(θ) of the half-plane chain for rows 0..n_max, at frequency squared w.

    Returns shape (n_max + 1, len(source_rows), L, 2, 2) for ``theta`` of length L
    (all rows as sources if ``source_rows`` is None). Rows below n_max are
    closed by the radiation condition. Block-tridiagonal elimination,
    O(n_max) 2×2 operations per source row, vectorised over θ and sources.

    >>> G = chain_greens(np.array([0.4, 2.0]), -1.0, 3)
    >>> G.shape, bool(np.allclose(G[1, 2], G[2, 1].swapaxes(-1, -2).conj()))  # Hermitian for real w
    ((4, 4, 2, 2, 2), True)
    """
    return _cl(_chain_greens_cf(theta, w, n_max, source_rows))


# ---------------------------------------------------------------------------------------------
# Trapezoid rule over θ with nested doubling
# ---------------------------------------------------------------------------------------------

@dataclass
class FourierTable:
    """g0[n, c, k] = (1/2π)∫ Ĝ_{n, rows[c]}(θ) e^{iθ dp[k]} dθ by an L-point trapezoid rule (undamped, at w)."""

    w: complex
    n_max: int
    rows: tuple
    dp: np.ndarray
    L: int
    values: np.ndarray          # (n_max+1, len(rows), len(dp), 2, 2)
    error: float = float("nan")  # estimated error of the previous (coarser) level, absolute

    def lookup(self, receiver_rows, source_col, dps):
        """Values for receivers at rows ``receiver_rows`` with offsets ``dps`` (index arrays) from source column."""
        pos = {int(d): k for k, d in enumerate(self.dp)}
        kk = np.asarray([pos[int(d)] for d in np.ravel(dps)])
        return self.values[np.asarray(receiver_rows).ravel(), source_col, kk]


class TrapezoidLevels:
    """Nested trapezoid levels L0, 2L0, 4L0, … for the Fourier table of the chain Green's matrix.

    ``next()`` returns the table of the next level; evaluations of earlier
    levels are reused (each level adds the midpoints of the previous grid).
    ``chain(theta, n_max, rows)`` gives the component-first Ĝ at the points
    ``theta``; by default the half-plane's at w (:func:`_chain_greens_cf`).
    ``w`` labels the table (and the error messages).
    """

    def __init__(self, w, n_max, rows, dp, L0=None, chain=None):
        self.w = complex(w)
        self.chain = chain
        self.n_max = int(n_max)
        self.rows = tuple(int(r) for r in rows)
        self.dp = np.asarray(dp, dtype=np.int64)
        span = int(np.abs(self.dp).max()) if len(self.dp) else 0
        if L0 is None:
            L0 = max(32, 1 << int(math.ceil(math.log2(2 * span + 8))))
        self.L0 = int(L0)
        self.level = -1
        self.sum = None       # Σ over processed subgrids of their (1/L0)-normalised sums
        self.count = 0        # number of processed subgrids

    def _greens_on(self, theta):
        """Component-first Ĝ at the points ``theta`` (2, 2, n, c, len(theta))."""
        if self.chain is not None:
            return self.chain(theta, self.n_max, self.rows)
        return _chain_greens_cf(theta, self.w, self.n_max, self.rows)

    def _greens_on_subgrids(self, sig, partner_of):
        """Ĝ on the subgrids σ + 2πl/L0 for the shifts ``sig``, shape (2, 2, n, c, len(sig), L0).

        Reciprocity gives Ĝ_{ij}(−θ) = Ĝ_{ji}(θ)ᵀ (the chain at −θ is the
        transpose of the chain at θ), and every level's grid is closed under
        θ → −θ; so when all rows are sources only one point of each pair ±θ is
        solved. ``partner_of[k]`` is the position in ``sig`` of the subgrid
        holding the negatives of subgrid k.
        """
        L0 = self.L0
        base = 2.0 * np.pi * np.arange(L0) / L0
        theta = (sig[:, None] + base[None, :])
        full = self.rows == tuple(range(self.n_max + 1))
        if not full:
            G = self._greens_on(theta.ravel())
            return G.reshape(G.shape[:4] + theta.shape)
        # Partner point of (k, l): subgrid partner_of[k]; index (L0 − l) mod L0 for σ = 0, else L0 − 1 − l.
        k = np.repeat(np.arange(len(sig)), L0)
        l = np.tile(np.arange(L0), len(sig))
        pk = np.asarray(partner_of)[k]
        pl = np.where(sig[k] == 0.0, (L0 - l) % L0, L0 - 1 - l)
        flat, pflat = k * L0 + l, pk * L0 + pl
        rep = flat <= pflat
        Grep = self._greens_on(theta.ravel()[rep])
        n = self.n_max + 1
        G = np.empty((2, 2, n, n, len(sig) * L0), dtype=complex)
        G[..., flat[rep]] = Grep
        G[..., pflat[rep]] = Grep.transpose(1, 0, 3, 2, 4)
        return G.reshape(G.shape[:4] + theta.shape)

    def _subgrid_sums(self, shifts):
        """Σ over subgrids θ = σ + 2πl/L0 of (1/L0)Σ_l Ĝ(θ) e^{iθ dp}, for the given shifts σ (a level)."""
        L0 = self.L0
        shifts = np.asarray(shifts, dtype=float)
        # Pair each shift with the one holding its negatives: σ' = (2π/L0 − σ) for σ > 0, 0 for 0.
        h = 2.0 * np.pi / L0
        partner = np.array([int(np.argmin(np.abs(shifts - ((h - x) if x > 0 else 0.0)))) for x in shifts])
        order = []
        seen = set()
        for a in range(len(shifts)):
            if a not in seen:
                order.append(a if partner[a] == a else (a, int(partner[a])))
                seen.update((a, int(partner[a])))
        per_chunk = max(1, CHUNK_POINTS // L0)
        total = 0.0
        idx = self.dp % L0
        chunk = []

        def flush(chunk):
            sel = np.asarray(chunk)
            sig = shifts[sel]
            pos = {int(x): i for i, x in enumerate(sel)}
            G = self._greens_on_subgrids(sig, [pos[int(partner[x])] for x in sel])
            F = np.fft.ifft(G, axis=-1)[..., idx]                     # (2, 2, n, c, nsig, ndp)
            if len(sig) == 1:
                return F[..., 0, :] * np.exp(1j * sig[0] * self.dp)
            phase = np.exp(1j * sig[:, None] * self.dp[None, :])      # (nsig, ndp)
            return np.einsum("abncsd,sd->abncd", F, phase)

        for item in order:
            members = [item] if isinstance(item, int) else list(item)
            if chunk and len(chunk) + len(members) > per_chunk:
                total = total + flush(chunk)
                chunk = []
            chunk.extend(members)
        if chunk:
            total = total + flush(chunk)
        return total

    def next(self) -> FourierTable:
        self.level += 1
        if self.level == 0:
            shifts = np.array([0.0])
        else:
            L = self.L0 << self.level
            shifts = 2.0 * np.pi * (2 * np.arange(1 << (self.level - 1)) + 1) / L
        part = self._subgrid_sums(shifts)
        self.sum = part if self.sum is None else self.sum + part
        self.count += len(shifts)
        values = np.moveaxis(np.moveaxis(self.sum / self.count, 0, -1), 0, -1)   # (n, c, ndp, 2, 2)
        return FourierTable(self.w, self.n_max, self.rows, self.dp, self.L0 << self.level, values)


#: Safety factor on the geometric error prediction of :func:`converge`.
PREDICTION_SAFETY = 10.0
#: Relative level-to-level change regarded as rounding noise (the rule then stops on stagnation).
ROUNDING_LEVEL = 1e-13


def converge(levels: TrapezoidLevels, quantity, tol: float, max_points: int = MAX_POINTS):
    """Refine ``levels`` until ``quantity(table)`` is accurate to ``tol`` relative to its largest entry.

    With d_L = max|q_L − q_{L/2}| / max|q_L| the change at level L, the trapezoid
    rule's geometric convergence (err(L) ≈ C ρ^L, so err(L/2) ≈ d_L) predicts
    err(L) ≈ d_L (d_L / d_{L/2})². A level is accepted when either

    * d_L ≤ tol (the plain doubling rule: then err(L) ≪ tol), or
    * d_L < d_{L/2} and 10·d_L (d_L / d_{L/2})² ≤ tol (the prediction, with a
      safety factor 10; measured predictions are within a factor 2), or
    * d_L ≤ 1e-13 has stopped decreasing (rounding noise).

    Returns ``(value, table, error)`` of the accepted level, ``error`` being the
    predicted relative error (or d_L under the first and last rules, an upper
    bound). ``table.error`` holds the same number.
    """
    prev = quantity(levels.next())
    d_prev = None
    while True:
        table = levels.next()
        cur = quantity(table)
        scale = float(np.abs(cur).max())
        d = float(np.abs(cur - prev).max()) / (scale if scale > 0 else 1.0)
        err = None
        if d <= tol:
            err = d
        elif d_prev is not None and d < d_prev and PREDICTION_SAFETY * d * (d / d_prev) ** 2 <= tol:
            err = PREDICTION_SAFETY * d * (d / d_prev) ** 2
        elif d_prev is not None and d <= ROUNDING_LEVEL and d >= 0.5 * d_prev:
            err = d
        if err is not None:
            table.error = err
            return cur, table, err
        if table.L >= max_points:
            where = (f"w = {levels.w:.6g} is too close to the spectrum [0, {W_MAX:g}]" if levels.chain is None
                     else f"s = {levels.w:.6g} is too close to the layered medium's spectrum")
            raise ValueError(f"the trapezoid rule over theta did not reach tol = {tol:g} with {table.L} points "
                             f"(reached {d:.2e}); {where}")
        prev, d_prev = cur, d


# ---------------------------------------------------------------------------------------------
# Public: Green's displacements
# ---------------------------------------------------------------------------------------------

def sheared_index(m, n) -> int:
    """Horizontal index p = (m − n)/2 of particle (m, n) in the sheared lattice basis."""
    return (int(m) - int(n)) // 2


def _check_points(points, what):
    pts = [tuple(int(v) for v in p) for p in np.asarray(points, dtype=np.int64).reshape(-1, 2)]
    for m, n in pts:
        geo.check_particle(m, n, what)
    return pts


def _point_table(source, receivers, tol, levels_for):
    """Converged Green's values [receiver, a, b] for one source, with ``levels_for(n_max, row, dps)`` giving
    the :class:`TrapezoidLevels`; returns ``(values, table)``."""
    ms, ns = _check_points([source], "source")[0]
    rec = _check_points(receivers, "receiver")
    n_max = max([ns] + [n for _, n in rec])
    ps = sheared_index(ms, ns)
    dps = np.array([sheared_index(m, n) - ps for m, n in rec], dtype=np.int64)
    udp = np.unique(dps)
    levels = levels_for(n_max, ns, udp)
    rrows = np.array([n for _, n in rec])
    pos = np.searchsorted(udp, dps)

    def gather(table):
        return table.values[rrows, 0, pos]

    val, table, _ = converge(levels, gather, check_tol(tol))
    return val, table


def displacement0(w, source, receivers, tol=1e-12, return_info=False):
    """Undamped Green's displacements G0(w) (w scalar, off the spectrum): shape (len(receivers), 2, 2).

    ``[r, a, b]`` = displacement component a at receiver r due to a unit force
    in component b at ``source`` (0 = x, 1 = z) for K0 − wM.
    """
    w = complex(check_frequency_squared(w))
    val, table = _point_table(source, receivers, tol, lambda n_max, ns, udp: TrapezoidLevels(w, n_max, [ns], udp))
    return (val, table) if return_info else val


def layered_levels(s, layering, coef, n_max, rows, dp):
    """:class:`TrapezoidLevels` of a layered medium (:class:`hexbem.layers.Layering`) at one s, Re s > 0, with
    its :class:`~hexbem.layers.BandCoefficients` ``coef`` there (the values are then to be divided by
    ``coef.factor``: 1 + 2ζ′s on the correspondence path, else 1)."""
    layering.check_row(n_max, "a point")

    def chain(theta, n, rws):
        return _layered_chain_cf(theta, layering, coef, n, rws)

    return TrapezoidLevels(s, n_max, rows, dp, chain=chain)


def check_medium(medium, zeta):
    """``(layering, ζ)``: ``medium`` as a :class:`hexbem.layers.Layering` (None: the half-plane) and the
    damping ratio (for a medium, its top layer's; ``zeta`` must then be None or equal to it)."""
    if medium is None:
        return None, check_zeta(0.2 if zeta is None else zeta)
    from .layers import Layering

    if not isinstance(medium, Layering):
        raise TypeError(f"medium must be a hexbem.layers.Layering or None, got {type(medium).__name__}")
    top = medium.layers[0].damping_ratio
    if zeta is not None and check_zeta(zeta) != top:
        raise ValueError(f"zeta = {zeta!r} conflicts with the medium's top layer (damping_ratio {top:g}); "
                         "a layered medium carries each layer's damping: leave zeta out")
    return medium, top


def displacement(s, source, receivers, zeta=None, tol=1e-12, medium=None):
    """Green's displacements g_u(s) of the half-plane or of a layered medium: shape s.shape + (len(receivers), 2, 2).

    ``[..., r, a, b]`` is the displacement component a (0 = x, 1 = z) at
    receiver r due to a unit force in component b at ``source``. Source and
    receivers are particles (m, n) anywhere in the medium (above a rigid base).
    ``tol`` is the relative accuracy aimed at (trapezoid levels agree to ``tol``).

    - ``medium=None``: the homogeneous half-plane with damping ratio ``zeta``
      (default 0.2), as G0(w)/(1 + 2ζs) with w = −s²/(1 + 2ζs)
      (correspondence principle), for any s off the spectral arcs.
    - ``medium`` a :class:`hexbem.layers.Layering`: the layered chain per θ,
      on its "w" path (correspondence) when every layer has the same C_e/K_e
      and on its "s" path otherwise (:meth:`~hexbem.layers.Layering.coefficients`);
      Re s > 0, and ``zeta`` is the top layer's (leave it out).

    >>> g = displacement(np.array([0.5, 1.0 + 1.0j]), (0, 0), [(0, 0), (3, 1)])
    >>> g.shape
    (2, 2, 2, 2)
    >>> bool(np.allclose(g[:, 1], displacement(np.array([0.5, 1.0 + 1.0j]), (3, 1), [(0, 0)])[:, 0].swapaxes(-1, -2)))
    True
    """
    layering, z = check_medium(medium, zeta)
    s = np.asarray(s, dtype=complex)
    n_rec = len(_check_points(receivers, "receiver"))
    out = np.empty(s.shape + (n_rec, 2, 2), dtype=complex)
    if layering is None:
        w = check_laplace_parameter(s, z)
        for idx in np.ndindex(s.shape):
            out[idx] = displacement0(w[idx], source, receivers, tol) / (1.0 + 2.0 * z * s[idx])
        return out
    for idx in np.ndindex(s.shape):
        coef = layering.coefficients(s[idx])
        val, _ = _point_table(source, receivers, tol, lambda n_max, ns, udp, si=s[idx], c=coef:
                              layered_levels(si, layering, c, n_max, [ns], udp))
        out[idx] = val / coef.factor
    return out
