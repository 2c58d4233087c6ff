"""Brute-force truncated half-plane for the tests (hexbem.conventions §5): plain functions, no hexbem.greens.

A patch is the half-hexagon of dimension L (hexbem.geometry), assembled by the
triangle rule (hexbem.assembly) and fixed on its outer boundary (its own Γ,
surface corners included); the free surface stays free. For Re s ≳ 0.3 the
fixed edge's reflection decays like exp(−Re(s)·2d/c_P) over the round trip
2d, so a few dozen rows reproduce the half-plane to ~1e-12.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.sparse.linalg as spl

from hexbem import geometry as geo
from hexbem.assembly import mass_matrix, stiffness_matrix


@lru_cache(maxsize=8)
def patch(L: int):
    """Half-hexagon of dimension L: particles, lookup, triangles, K0 (bond 1/3), M, free particle indices."""
    mn = geo.near_field_particles(L)
    tri = geo.triangles_within(mn)
    K = stiffness_matrix(geo.regular_position(mn), tri)
    M = mass_matrix(tri, len(mn))
    fixed = set(geo.interface(L))
    free = np.array([i for i, p in enumerate(map(tuple, mn.tolist())) if p not in fixed])
    lookup = {tuple(p): i for i, p in enumerate(mn.tolist())}
    return dict(mn=mn, tri=tri, K=K, M=M, free=free, lookup=lookup)


def _dofs(idx):
    idx = np.asarray(idx)
    return np.ravel(np.stack([2 * idx, 2 * idx + 1], axis=1))


def greens(s, zeta, source, receivers, L):
    """g_u(s) (len(receivers), 2, 2) of the patch: (s²M + (1 + 2ζs)K0) u = unit load at ``source``."""
    P = patch(L)
    return _point_load(P, (s * s * P["M"] + (1 + 2 * zeta * s) * P["K"]).astype(complex).tocsr(), source, receivers)


def _point_load(P, Z, source, receivers):
    """Displacements (len(receivers), 2, 2) at ``receivers`` of Z u = unit load at ``source``, on P's free dofs."""
    fd = _dofs(P["free"])
    Z = Z[fd][:, fd].tocsc()
    where = -np.ones(2 * len(P["mn"]), dtype=np.int64)
    where[fd] = np.arange(len(fd))
    src = P["lookup"][tuple(source)]
    rhs = np.zeros((len(fd), 2), dtype=complex)
    rhs[where[2 * src], 0] = 1.0
    rhs[where[2 * src + 1], 1] = 1.0
    x = spl.splu(Z).solve(rhs)
    rec = _dofs([P["lookup"][tuple(r)] for r in receivers])
    return x[where[rec]].reshape(len(receivers), 2, 2)


def far_field_stiffness(s, zeta, N, L):
    """χ(s) of the patch: Schur complement of the far-field triangles (patch minus near field) onto Γ_N.

    The Γ particles carry only their far-field mass share and far-field bond
    halves, because only far-field triangles are assembled.
    """
    P = patch(L)
    mn, tri = P["mn"], P["tri"]
    far = ~geo.in_near_field(mn, N)[tri].all(axis=1)
    trif = tri[far]
    K = stiffness_matrix(geo.regular_position(mn), trif, n_particles=len(mn))
    M = mass_matrix(trif, len(mn))
    Z = (s * s * M + (1 + 2 * zeta * s) * K).astype(complex).tocsr()
    gam = [P["lookup"][p] for p in geo.interface(N)]
    outer = set(geo.interface(L))
    inner = np.array([i for i, p in enumerate(map(tuple, mn.tolist()))
                      if p not in outer and not geo.in_near_field(np.array(p), N)])
    g, e = _dofs(gam), _dofs(inner)
    Zgg = Z[g][:, g].toarray()
    Zge = Z[g][:, e]
    Zee = Z[e][:, e].tocsc()
    X = spl.splu(Zee).solve(Zge.T.toarray())
    return Zgg - Zge @ X


def converged(func, L, dL=6):
    """``func(L + dL)`` and its relative change from ``func(L)`` (the brute force's self-convergence)."""
    a, b = func(L), func(L + dL)
    return b, float(np.abs(b - a).max() / np.abs(b).max())


# --- a layered strip ---------------------------------------------------------------------------------

@lru_cache(maxsize=8)
def strip(layering, half_width: int, depth: int):
    """Rectangular strip |x| ≤ half_width, rows 0 … bottom of a :class:`hexbem.layers.Layering`, assembled
    layer by layer by the triangle rule (band n of triangles, rows n and n + 1, belongs to its layer).

    The bottom row (the rigid base, or row ``depth`` for an unbounded last layer) and the particles at the
    sides' last column are fixed. Returns particles, lookup, triangles, their layer, per-layer K0 and M, and
    the free particle indices.
    """
    bottom = layering.depth if layering.rigid else depth
    mn = np.array([(m, n) for n in range(bottom + 1) for m in range(-2 * half_width - 1, 2 * half_width + 2)
                   if (m + n) % 2 == 0 and abs(m) <= 2 * half_width])
    tri = geo.triangles_within(mn)
    layer = layering.band_layer(bottom)[mn[tri, 1].min(axis=1)]
    pos = geo.regular_position(mn)
    K = [stiffness_matrix(pos, tri[layer == k], n_particles=len(mn)) for k in range(len(layering.layers))]
    M = [mass_matrix(tri[layer == k], len(mn)) for k in range(len(layering.layers))]
    free = np.flatnonzero((mn[:, 1] < bottom) & (np.abs(mn[:, 0]) < 2 * half_width - 1))
    lookup = {tuple(p): i for i, p in enumerate(mn.tolist())}
    return dict(mn=mn, tri=tri, layer=layer, K=K, M=M, free=free, lookup=lookup)


def layered_dynamic_stiffness(s, layering, K, M):
    """Σ_k e_k (1 + 2ζ′_k s) K_k + s² r_k M_k: the damped dynamic stiffness, straight from each layer's
    E, ρ and ζ (ζ′ = ζ √(r/e), hexbem.layers)."""
    Z = 0
    for L, Kk, Mk in zip(layering.layers, K, M):
        Z = Z + L.stiffness * (1 + 2 * L.damping_ratio * np.sqrt(L.density / L.stiffness) * s) * Kk \
            + s * s * L.density * Mk
    return Z.astype(complex).tocsr()


def layered_greens(s, layering, source, receivers, half_width, depth):
    """g_u(s) (len(receivers), 2, 2) of the layered strip for a unit load at ``source``."""
    P = strip(layering, half_width, depth)
    return _point_load(P, layered_dynamic_stiffness(s, layering, P["K"], P["M"]), source, receivers)


def layered_far_field_stiffness(s, layering, N, half_width, depth):
    """χ(s) of the layered strip: the Schur complement of its far-field triangles onto Γ of dimension N."""
    P = strip(layering, half_width, depth)
    mn, tri = P["mn"], P["tri"]
    far = ~geo.in_near_field(mn, N)[tri].all(axis=1)
    K = [stiffness_matrix(geo.regular_position(mn), tri[far & (P["layer"] == k)], n_particles=len(mn))
         for k in range(len(layering.layers))]
    M = [mass_matrix(tri[far & (P["layer"] == k)], len(mn)) for k in range(len(layering.layers))]
    Z = layered_dynamic_stiffness(s, layering, K, M)
    gam = [P["lookup"][p] for p in geo.interface(N)]
    inner = np.setdiff1d(P["free"], np.flatnonzero(geo.in_near_field(mn, N)))
    g, e = _dofs(gam), _dofs(inner)
    X = spl.splu(Z[e][:, e].tocsc()).solve(Z[g][:, e].T.toarray())
    return Z[g][:, g].toarray() - Z[g][:, e] @ X
