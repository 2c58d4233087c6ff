"""Geometry of the hexagonal lattice: particles, triangles, bonds and the interface Γ.

Everything here is dimensionless: lengths are in units of the interparticle
distance ℓ (hexbem.conventions §1).

Indexing (hexbem.conventions §2). A particle is a pair (m, n) of integers with
m + n even and n ≥ 0; its regular position is x = m/2, z = n·√3/2, with z
pointing into the medium and n = 0 the free surface. The six neighbours of
(m, n) are (m ± 2, n) and (m ± 1, n ± 1).

The near field of dimension N is the half-hexagon with corners (−2N, 0),
(−N, N), (N, N) and (2N, 0), i.e. the particles with 0 ≤ n ≤ N and
|m| ≤ 2N − n (Section 4.2, Fig. 4). Its boundary with the far field is the
interface Γ (3N + 1 particles), walked in the *canonical order*: down the left
slope, along the bottom, up the right slope.

The medium is a set of triangles of three mutual neighbours (hexbem.conventions §3).
A triangle is "inside" a particle set when all three of its vertices are in
it; because the half-hexagon is convex, these are exactly the triangles of the
near field.

Examples
--------
>>> len(near_field_particles(8)), len(interface(8))
(117, 25)
>>> interface(1)
[(-2, 0), (-1, 1), (1, 1), (2, 0)]
"""

from __future__ import annotations

import numpy as np

SQRT3 = float(np.sqrt(3.0))

#: Neighbour offsets (dm, dn) of a particle, in a fixed order.
NEIGHBOUR_OFFSETS = ((2, 0), (1, 1), (-1, 1), (-2, 0), (-1, -1), (1, -1))

#: Names of the seven cell configurations of a Γ particle (paper, Fig. 15), by code 1..7.
CELL_CONFIGURATIONS = {
    1: "left surface",
    2: "left slope",
    3: "left corner",
    4: "bottom",
    5: "right corner",
    6: "right slope",
    7: "right surface",
}


def check_particle(m: int, n: int, what: str = "particle") -> None:
    """Raise ``ValueError`` unless (m, n) is a particle of the half-plane (m + n even, n ≥ 0)."""
    if int(m) != m or int(n) != n:
        raise ValueError(f"{what} ({m}, {n}): m and n must be integers")
    if n < 0:
        raise ValueError(f"{what} ({m}, {n}): n must be >= 0 (n = 0 is the free surface)")
    if (int(m) + int(n)) % 2:
        raise ValueError(f"{what} ({m}, {n}): m + n must be even on the hexagonal lattice")


def _check_dimension(N) -> int:
    if isinstance(N, bool) or int(N) != N or N < 1:
        raise ValueError(f"near-field dimension N must be an integer >= 1, got {N!r}")
    return int(N)


def regular_position(mn) -> np.ndarray:
    """Regular positions (x, z) = (m/2, n√3/2) of particles ``mn`` (shape (..., 2)), in ℓ.

    >>> regular_position([[2, 0], [1, 1]]).round(4).tolist()
    [[1.0, 0.0], [0.5, 0.866]]
    """
    mn = np.asarray(mn, dtype=float)
    return np.stack([mn[..., 0] / 2.0, mn[..., 1] * SQRT3 / 2.0], axis=-1)


def in_near_field(mn, N: int) -> np.ndarray:
    """Boolean mask: which of the particles ``mn`` (shape (..., 2)) lie in the near field of dimension N."""
    mn = np.asarray(mn)
    m, n = mn[..., 0], mn[..., 1]
    return (n >= 0) & (n <= N) & (np.abs(m) <= 2 * N - n)


def near_field_particles(N: int) -> np.ndarray:
    """Particles (m, n) of the near field of dimension N, row by row (n, then m), shape (P, 2).

    P = (N + 1)(2N + 1) − N(N + 1)/2 (hexbem.conventions §2).

    >>> near_field_particles(1).tolist()
    [[-2, 0], [0, 0], [2, 0], [-1, 1], [1, 1]]
    """
    N = _check_dimension(N)
    rows = [np.stack([np.arange(-(2 * N - n), 2 * N - n + 1, 2), np.full(2 * N - n + 1, n)], axis=1)
            for n in range(N + 1)]
    return np.concatenate(rows).astype(np.int64)


def interface(N: int) -> list[tuple[int, int]]:
    """The interface Γ of the near field of dimension N in canonical order (hexbem.conventions §2).

    The walk starts at the left surface particle (−2N, 0), goes down the left
    slope (−2N + k, k), along the bottom (−N + 2k, N) and up the right slope
    (N + k, N − k), ending at (2N, 0). There are 3N + 1 particles. Matrices on
    Γ (g_u, g_R, χ, β) interleave dofs as [x0, z0, x1, z1, …] in this order.

    >>> interface(2)
    [(-4, 0), (-3, 1), (-2, 2), (0, 2), (2, 2), (3, 1), (4, 0)]
    """
    N = _check_dimension(N)
    left = [(-2 * N + k, k) for k in range(N)]
    bottom = [(-N + 2 * k, N) for k in range(N)]
    right = [(N + k, N - k) for k in range(N + 1)]
    return left + bottom + right


def cell_configuration(N: int) -> np.ndarray:
    """Cell configuration code 1..7 (Fig. 15, :data:`CELL_CONFIGURATIONS`) of each Γ particle, in canonical order.

    >>> cell_configuration(2).tolist()
    [1, 2, 3, 4, 5, 6, 7]
    """
    N = _check_dimension(N)
    codes = []
    for m, n in interface(N):
        if n == 0:
            codes.append(1 if m < 0 else 7)
        elif n == N and abs(m) == N:
            codes.append(3 if m < 0 else 5)
        elif n == N:
            codes.append(4)
        else:
            codes.append(2 if m < 0 else 6)
    return np.asarray(codes, dtype=np.int8)


def triangles_within(mn) -> np.ndarray:
    """Triangles whose three vertices are all among the particles ``mn`` (shape (P, 2)).

    Each triangle is returned once, as three row indices into ``mn``, with a
    positive orientation (x_b − x_a) × (x_c − x_a) > 0 in the (x, z) plane. The
    two kinds per particle (m, n) are {(m, n), (m+2, n), (m+1, n+1)} and
    {(m, n), (m+1, n−1), (m+2, n)}.

    >>> triangles_within(near_field_particles(1)).tolist()
    [[0, 1, 3], [1, 2, 4], [3, 1, 4]]
    """
    mn = np.asarray(mn, dtype=np.int64)
    lookup = {(int(a), int(b)): i for i, (a, b) in enumerate(mn)}
    tris = []
    for i, (m, n) in enumerate(mn.tolist()):
        for second, third in (((m + 2, n), (m + 1, n + 1)), ((m + 1, n - 1), (m + 2, n))):
            j, k = lookup.get(second), lookup.get(third)
            if j is not None and k is not None:
                tris.append((i, j, k))
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def triangle_edges(triangles: np.ndarray) -> np.ndarray:
    """The three local edges (0,1), (1,2), (2,0) of every triangle, shape (T, 3, 2) of particle indices."""
    t = np.asarray(triangles)
    return np.stack([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]], axis=1)


def bonds_from_triangles(triangles: np.ndarray, n_particles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique bonds of a triangle set and how many of the triangles share each.

    Returns ``(bonds, multiplicity, edge_bond)``: ``bonds`` (E, 2) with
    i < j sorted lexicographically, ``multiplicity`` (E,) = 1 or 2 triangles,
    and ``edge_bond`` (T, 3) the bond index of each local edge. By the triangle
    rule a bond carries multiplicity/2 of a full element (hexbem.conventions §3).
    """
    edges = np.sort(triangle_edges(triangles).reshape(-1, 2), axis=1)
    key = edges[:, 0] * n_particles + edges[:, 1]
    uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    bonds = np.stack([uniq // n_particles, uniq % n_particles], axis=1)
    return bonds, counts, inverse.reshape(-1, 3)


def vertex_triangle_count(triangles: np.ndarray, n_particles: int) -> np.ndarray:
    """How many of the triangles touch each particle; by the triangle rule its mass is that count / 6."""
    return np.bincount(np.asarray(triangles).ravel(), minlength=n_particles)


def half_plane_triangle_count(mn) -> np.ndarray:
    """Triangles of the whole half-plane touching each particle: 6 in the interior, 3 on the surface n = 0."""
    mn = np.asarray(mn)
    return np.where(mn[:, 1] == 0, 3, 6)
