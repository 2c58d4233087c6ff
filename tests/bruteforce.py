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
import scipy.sparse as sp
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
    fd = _dofs(P["free"])
    Z = (s * s * P["M"] + (1 + 2 * zeta * s) * P["K"]).astype(complex).tocsr()[fd][:, fd].tocsc()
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
