"""The far field as seen from Γ: the interface data the DAE needs, and exact kernels of finite far fields.

:class:`FarFieldInterface` bundles what :class:`hexbem.model.LatticeDAE` uses on Γ: the Γ particles,
their far-field masses M_F and the history convolution with the kernel β̈(t).

:func:`finite_far_field_kernel` gives the exact β(t), β̇(t), β̈(t) of a *finite* far field: the
regular lattice of dimension L outside the near field of dimension N, with its own outer edge Γ_L
held fixed (the paper's Section 5 mentions such bounded far fields). With C = 2ζK the far field
decouples into damped modes, K_F φ = λ M_F φ, so

    β(s) = Σ_q φ_q,Γ φ_q,Γᵀ / (s² + 2ζλ_q s + λ_q),

and each term has a closed-form original. It serves as an independent, exactly known kernel for
testing the time-domain boundary coupling against the fixed big lattice it stands for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from . import assembly, geometry as geo
from .convolution import HistoryConvolution, SampledKernel


@dataclass(frozen=True, eq=False)
class FarFieldInterface:
    """Γ data for the DAE: particle indices ``gamma`` (canonical order), their positions ``rows`` among
    the DAE's free particles, the far-field masses ``far_mass`` and the ``history`` convolution."""

    gamma: np.ndarray
    rows: np.ndarray
    far_mass: np.ndarray
    history: HistoryConvolution


def _patch(N: int, L: int, layering=None):
    """The far-field triangles between Γ_N and a fixed Γ_L (and above a rigid base), with their particles
    ordered Γ_N first: ``(x, far_tris, order, dofs, n_particles, n)``, and each triangle's layer."""
    if L <= N:
        raise ValueError(f"far-field dimension L = {L} must exceed N = {N}")
    mn = geo.near_field_particles(L)
    x = geo.regular_position(mn)
    tris = geo.triangles_within(mn)
    far_tris = tris[~geo.in_near_field(mn, N)[tris].all(axis=1)]
    lookup = {tuple(p): i for i, p in enumerate(mn.tolist())}
    gamma = [lookup[p] for p in geo.interface(N)]
    skip = {lookup[p] for p in geo.interface(L)} | set(gamma)
    layer = np.zeros(len(far_tris), dtype=np.int64)
    if layering is not None:
        if layering.rigid:
            far_tris = far_tris[mn[far_tris, 1].max(axis=1) <= layering.depth]
            skip |= set(np.flatnonzero(mn[:, 1] >= layering.depth).tolist())
        layer = layering.triangle_layer(mn, far_tris)
    order = np.asarray(gamma + [i for i in np.unique(far_tris).tolist() if i not in skip])
    dofs = (2 * order[:, None] + np.arange(2)).ravel()
    return x, far_tris, order, dofs, len(mn), 2 * len(gamma), layer


def far_field_patch(N: int, L: int):
    """Stiffness and masses of the regular far field between Γ_N and a fixed Γ_L (its triangles only).

    Returns ``(K, m, n)``: K sparse CSR and m the lumped masses over the free far-field dofs, ordered
    with the n = 2(3N+1) Γ_N dofs first (canonical order, interleaved x, z), then the others.
    """
    x, far_tris, order, dofs, n_p, n, _ = _patch(N, L)
    K = assembly.stiffness_matrix(x, far_tris, n_particles=n_p).tocsr()[dofs][:, dofs]
    m = np.repeat(assembly.lumped_mass(far_tris, n_p)[order], 2)
    return K, m, n


def layered_far_field_patch(N: int, L: int, layering):
    """The far field of a layered medium (:class:`hexbem.layers.Layering`) between Γ_N and a fixed Γ_L,
    above its rigid base if it has one, in the top layer's units: ``(K, C, m, n)`` with K = Σ e_k K_k,
    C = Σ 2ζ′_k e_k K_k (sparse CSR) and m = Σ r_k m_k over the free far-field dofs, Γ_N's n dofs first.

    >>> from hexbem.layers import Layer, Layering
    >>> K, C, m, n = layered_far_field_patch(2, 4, Layering((Layer(2), Layer(None, density=2.0))))
    >>> n, (6 * m[:n:2]).round(6).tolist()   # Γ_2's far masses ×6: the three triangles under row 2 weigh 2 each
    (14, [2.0, 3.0, 7.0, 6.0, 7.0, 3.0, 2.0])
    """
    x, far_tris, order, dofs, n_p, n, layer = _patch(N, L, layering)
    K = C = 0
    m = np.zeros(n_p)
    for k, lay in enumerate(layering.layers):
        sel = far_tris[layer == k]
        if not len(sel):
            continue
        Kk = lay.stiffness * assembly.stiffness_matrix(x, sel, n_particles=n_p).tocsr()[dofs][:, dofs]
        K = K + Kk
        C = C + 2.0 * lay.loss * Kk
        m += lay.density * assembly.lumped_mass(sel, n_p)
    return K.tocsr(), C.tocsr(), np.repeat(m[order], 2), n


def finite_far_field_modes(N: int, L: int):
    """Modes of the regular far field between Γ_N and a fixed Γ_L: poles λ_q (K_F φ = λ M_F φ) and the
    Γ rows of the mass-normalised modes, shape (n, Q) with n = 2(3N+1), so that
    β(s) = Σ_q φ_q,Γ φ_q,Γᵀ / (s² + 2ζλ_q s + λ_q) (correspondence principle, hexbem.conventions §4)."""
    K, m, n = far_field_patch(N, L)
    lam, phi = sla.eigh(K.toarray(), np.diag(m))
    return lam, phi[:n]


def finite_far_field_kernel(N: int, L: int, zeta: float, dt: float, t_end: float) -> SampledKernel:
    """Exact β, β̇, β̈ on Γ_N (canonical order, interleaved x, z) of the regular far field between Γ_N and
    a fixed Γ_L, sampled at t = 0, dt, …, ≥ t_end (dimensionless)."""
    lam, phiG = finite_far_field_modes(N, L)
    disc = np.sqrt((zeta * lam) ** 2 - lam + 0j)
    r1, r2 = -zeta * lam + disc, -zeta * lam - disc
    J = int(np.ceil(t_end / dt)) + 1
    t = np.arange(J) * dt
    e1, e2 = np.exp(np.outer(t, r1)), np.exp(np.outer(t, r2))
    den = r1 - r2

    def series(w):
        # Σ_q φ_q,Γ φ_q,Γᵀ w_q(t), with w_q real for the real-valued modal originals.
        return np.einsum("iq,tq,jq->tij", phiG, np.real(w), phiG, optimize=True)

    beta = series((e1 - e2) / den)
    beta_dot = series((r1 * e1 - r2 * e2) / den)
    beta_ddot = series((r1**2 * e1 - r2**2 * e2) / den)
    return SampledKernel(dt=dt, beta=beta, beta_dot=beta_dot, beta_ddot=beta_ddot)
