"""Mass, stiffness and damping matrices by the triangle rule (hexbem.conventions §3).

Each triangle gives 1/6 of the particle mass to each vertex and half an
element to each of its three edges. Assembly loops over the three local
edges of a triangle, vectorised over all triangles at once, into COO data, in
the manner of scikit-fem's bilinear-form assembly.

Dofs interleave as [x0, z0, x1, z1, …] over the particles of the set.
Everything is dimensionless (hexbem.conventions §1): a full element has stiffness
1/3 and damping 2ζ/3, so the damping matrix is C = 2ζ K for a uniform medium
(and stays so with weak clusters, which scale K_e and C_e alike).

>>> from hexbem.geometry import near_field_particles, regular_position, triangles_within
>>> mn = near_field_particles(1)
>>> K = stiffness_matrix(regular_position(mn), triangles_within(mn))
>>> bool(abs(K - K.T).max() < 1e-15), K.shape
(True, (10, 10))
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .geometry import triangle_edges, vertex_triangle_count

#: Stiffness of a full element in units of M ω0² (K_e = 1/3, hexbem.conventions §1).
ELEMENT_STIFFNESS = 1.0 / 3.0


def lumped_mass(triangles: np.ndarray, n_particles: int) -> np.ndarray:
    """Particle masses (units of M): 1/6 per triangle touching each particle."""
    return vertex_triangle_count(triangles, n_particles) / 6.0


def mass_matrix(triangles: np.ndarray, n_particles: int) -> sp.csr_matrix:
    """Diagonal mass matrix over the interleaved dofs."""
    return sp.diags(np.repeat(lumped_mass(triangles, n_particles), 2)).tocsr()


def bond_matrix_data(position: np.ndarray, pairs: np.ndarray, stiffness: np.ndarray):
    """COO data (rows, cols, values) of springs ``stiffness`` between ``pairs`` (shape (B, 2)) at ``position``.

    A spring k along unit vector d between particles i and j contributes
    k d dᵀ to the (i, i) and (j, j) blocks and −k d dᵀ to (i, j) and (j, i).
    """
    pairs = np.asarray(pairs)
    d = position[pairs[:, 1]] - position[pairs[:, 0]]
    d = d / np.linalg.norm(d, axis=1)[:, None]
    rows, cols, vals = [], [], []
    # The few local pairs (a, b) of an element and the 2×2 components, each vectorised over all bonds.
    for a in (0, 1):
        for b in (0, 1):
            sign = 1.0 if a == b else -1.0
            for p in (0, 1):
                for q in (0, 1):
                    rows.append(2 * pairs[:, a] + p)
                    cols.append(2 * pairs[:, b] + q)
                    vals.append(sign * stiffness * d[:, p] * d[:, q])
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)


def stiffness_matrix(position: np.ndarray, triangles: np.ndarray, edge_factor: np.ndarray | None = None,
                     n_particles: int | None = None) -> sp.csr_matrix:
    """Linear stiffness matrix of a triangle set: half an element (1/6) on each triangle edge.

    ``edge_factor`` (T, 3) scales each triangle edge (weak clusters); the
    directions come from ``position`` (perturbed or regular).
    """
    triangles = np.asarray(triangles)
    n = len(position) if n_particles is None else n_particles
    pairs = triangle_edges(triangles).reshape(-1, 2)
    k = np.full(len(pairs), 0.5 * ELEMENT_STIFFNESS)
    if edge_factor is not None:
        k = k * np.asarray(edge_factor).reshape(-1)
    r, c, v = bond_matrix_data(position, pairs, k)
    return sp.coo_matrix((v, (r, c)), shape=(2 * n, 2 * n)).tocsr()


def lattice_matrices(lattice, zeta: float):
    """(M, C, K) of a :class:`~hexbem.lattice.Lattice` near field (dimensionless, sparse CSR).

    C = 2ζ K because every element, weak or not, has C_e / K_e = 2ζ (in units of 1/ω0). A layered lattice
    (``lattice.layer_weights``, :func:`hexbem.lattice.build_layered_reference`) weighs each triangle by its
    layer instead: r in M, e in K and 2ζ′e in C (``zeta`` unused).
    """
    edge = lattice.factor[lattice.edge_bond]
    if lattice.layer_weights is not None:
        r, e, d = lattice.layer_weights
        M = sp.diags(np.repeat(lattice.mass, 2)).tocsr()
        return (M, stiffness_matrix(lattice.position, lattice.triangles, edge * d[:, None]),
                stiffness_matrix(lattice.position, lattice.triangles, edge * e[:, None]))
    M = mass_matrix(lattice.triangles, lattice.n_particles)
    K = stiffness_matrix(lattice.position, lattice.triangles, edge)
    return M, (2.0 * zeta) * K, K
