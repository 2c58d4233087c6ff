"""The near-field lattice as plain data: particles, Γ, triangles, bonds, perturbation and weak clusters.

All lengths are in units of ℓ, masses in units of the interior particle mass M
(hexbem.conventions §1). A :class:`Lattice` is built once per case by
:func:`build_lattice` and is then read-only.

Masses and bond fractions follow the triangle rule (hexbem.conventions §3): a
triangle gives 1/6 of M to each vertex and half an element to each edge. On Γ
this gives near-field masses 1/6 at (±2N, 0), 1/3 at (±N, N) and 1/2
elsewhere, and half elements along Γ (Section 4.2).

Random perturbation (Section 4.4). Interior particles, never Γ, are moved by
independent Gaussian offsets of standard deviation σ (in ℓ); free-surface
particles (n = 0) move horizontally only, so the free surface stays at z = 0.
Rest lengths are the perturbed distances, so the lattice starts unstressed.
A *matched* lattice of dimension N ≥ N_match carries exactly the perturbation
of the N_match lattice drawn with the same seed inside that lattice's
interior, and is regular elsewhere, because those particles belong to the
regular far field of the smaller lattice.

>>> lat = build_lattice(8)
>>> lat.n_particles, len(lat.gamma), lat.n_bonds
(117, 25, 308)
>>> lat.mass[lat.gamma][:3].tolist()
[0.16666666666666666, 0.5, 0.5]
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import geometry as geo


@dataclass(frozen=True)
class WeakCluster:
    """A set of weak elements whose stiffness, damping and friction are scaled by ``factor``.

    Chosen either by a region (every element whose midpoint lies within
    ``radius`` of ``center`` = (x, z), both in ℓ, regular positions) or by an
    explicit list of elements ``elements`` = [(m1, n1, m2, n2), …].
    """

    factor: float = 0.2
    center: tuple[float, float] | None = None
    radius: float | None = None
    elements: tuple[tuple[int, int, int, int], ...] | None = None

    def __post_init__(self):
        if not (0.0 < self.factor):
            raise ValueError(f"weak cluster factor must be > 0, got {self.factor}")
        by_region = self.center is not None or self.radius is not None
        if by_region == (self.elements is not None):
            raise ValueError("a weak cluster takes either center and radius, or elements, not both")
        if by_region and (self.center is None or self.radius is None or self.radius <= 0):
            raise ValueError("a weak cluster chosen by region needs center = [x, z] and radius > 0")


@dataclass(frozen=True, eq=False)
class Lattice:
    """A near-field lattice of dimension ``N`` (dimensionless; see module docstring).

    Attributes
    ----------
    N : int
    mn : (P, 2) int array of particle indices (m, n), row by row.
    position : (P, 2) reference positions (x, z) in ℓ, perturbed where requested.
    mass : (P,) near-field masses in units of M (triangle rule).
    gamma : (3N+1,) particle indices of Γ in canonical order.
    configuration : (3N+1,) cell configuration codes 1..7 of Γ (Fig. 15).
    triangles : (T, 3) particle indices of the near-field triangles.
    bonds : (E, 2) particle indices of the elements, i < j.
    fraction : (E,) share of a full element each bond carries: 1 inside, 1/2 along Γ and the surface.
    factor : (E,) weak-cluster scale of stiffness, damping and friction (1 where not weak).
    rest_length : (E,) rest lengths in ℓ (from the perturbed positions).
    direction : (E, 2) unit vectors from bonds[:, 0] to bonds[:, 1] at rest.
    on_gamma : (P,) mask of Γ particles; touches_gamma : (E,) mask of elements with an end on Γ.
    layer_weights : per triangle (density r, stiffness e, damping 2ζ′e) of its layer, or None (one medium);
        masses and elements follow from them by the triangle rule (``mass``, :func:`hexbem.model.element_constants`).

    A layered reference lattice (:func:`build_layered_reference`) holds in ``gamma`` every particle held
    fixed: its lateral edges and its rigid base, in no canonical order.
    """

    N: int
    mn: np.ndarray
    position: np.ndarray
    mass: np.ndarray
    gamma: np.ndarray
    configuration: np.ndarray
    triangles: np.ndarray
    bonds: np.ndarray
    fraction: np.ndarray
    factor: np.ndarray
    edge_bond: np.ndarray = field(repr=False)
    sigma: float = 0.0
    seed: int = 0
    match_N: int | None = None
    layer_weights: tuple | None = field(default=None, repr=False)   # per triangle (r, e, 2ζ′e), layered only

    @property
    def n_particles(self) -> int:
        return len(self.mn)

    @property
    def n_bonds(self) -> int:
        return len(self.bonds)

    @property
    def on_gamma(self) -> np.ndarray:
        mask = np.zeros(self.n_particles, dtype=bool)
        mask[self.gamma] = True
        return mask

    @property
    def touches_gamma(self) -> np.ndarray:
        return self.on_gamma[self.bonds].any(axis=1)

    @property
    def rest_vector(self) -> np.ndarray:
        return self.position[self.bonds[:, 1]] - self.position[self.bonds[:, 0]]

    @property
    def rest_length(self) -> np.ndarray:
        return np.linalg.norm(self.rest_vector, axis=1)

    @property
    def direction(self) -> np.ndarray:
        return self.rest_vector / self.rest_length[:, None]

    @property
    def far_mass_gamma(self) -> np.ndarray:
        """Far-field masses M_F of the Γ particles, canonical order: half-plane mass minus near-field mass."""
        full = geo.half_plane_triangle_count(self.mn[self.gamma]) / 6.0
        return full - self.mass[self.gamma]

    def index(self, m: int, n: int) -> int:
        """Row index of particle (m, n); ``KeyError`` naming the particle if it is not in the lattice."""
        hit = np.flatnonzero((self.mn[:, 0] == m) & (self.mn[:, 1] == n))
        if len(hit) == 0:
            raise KeyError(f"particle ({m}, {n}) is not in the near field of dimension N = {self.N}")
        return int(hit[0])

    def bond_index(self, a: tuple[int, int], b: tuple[int, int]) -> int:
        """Element index of the bond between particles ``a`` and ``b`` (each (m, n))."""
        i, j = sorted((self.index(*a), self.index(*b)))
        hit = np.flatnonzero((self.bonds[:, 0] == i) & (self.bonds[:, 1] == j))
        if len(hit) == 0:
            raise KeyError(f"particles {tuple(a)} and {tuple(b)} are not neighbours")
        return int(hit[0])


def perturbation_offsets(match_N: int, sigma: float, seed: int) -> dict[tuple[int, int], np.ndarray]:
    """Gaussian offsets (dx, dz) in ℓ of the interior particles of the lattice of dimension ``match_N``.

    One standard-normal pair is drawn per particle of that lattice in its row
    order, Γ and surface-z components are then zeroed, so the draw for a given
    (match_N, seed) never depends on any bigger lattice it is embedded in.
    """
    rng = np.random.default_rng(seed)
    mn = geo.near_field_particles(match_N)
    draw = sigma * rng.standard_normal(mn.shape)
    gamma = set(geo.interface(match_N))
    offsets = {}
    for (m, n), d in zip(mn.tolist(), draw):
        if (m, n) in gamma:
            continue
        offsets[(m, n)] = np.array([d[0], 0.0 if n == 0 else d[1]])
    return offsets


def _check_triangles(position: np.ndarray, triangles: np.ndarray, sigma: float, seed: int) -> None:
    """Refuse perturbations that invert a triangle or nearly collapse a bond (they have no physical meaning)."""
    a, b, c = (position[triangles[:, k]] for k in range(3))
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    edges = np.concatenate([b - a, c - b, a - c])
    shortest = np.linalg.norm(edges, axis=1).min()
    if (cross <= 0).any() or shortest < 0.25:
        raise ValueError(
            f"perturbation sigma = {sigma} with seed = {seed} inverts a triangle or shortens a bond "
            f"below 0.25 ℓ (shortest {shortest:.3f} ℓ); choose another seed or a smaller perturbation"
        )


def select_weak_bonds(mn: np.ndarray, position: np.ndarray, bonds: np.ndarray,
                      cluster: WeakCluster) -> np.ndarray:
    """Indices of the bonds chosen by a weak cluster (region on regular midpoints, or explicit list)."""
    if cluster.elements is not None:
        lookup = {(int(m), int(n)): i for i, (m, n) in enumerate(mn)}
        bond_of = {(int(i), int(j)): k for k, (i, j) in enumerate(bonds)}
        chosen = []
        for el in cluster.elements:
            m1, n1, m2, n2 = el
            if (m1, n1) not in lookup or (m2, n2) not in lookup:
                raise ValueError(f"weak element {list(el)} has an end outside the near field")
            key = tuple(sorted((lookup[(m1, n1)], lookup[(m2, n2)])))
            if key not in bond_of:
                raise ValueError(f"weak element {list(el)}: particles ({m1}, {n1}) and ({m2}, {n2}) are not neighbours")
            chosen.append(bond_of[key])
        return np.asarray(sorted(set(chosen)), dtype=np.int64)
    regular = geo.regular_position(mn)
    mid = 0.5 * (regular[bonds[:, 0]] + regular[bonds[:, 1]])
    dist = np.linalg.norm(mid - np.asarray(cluster.center, dtype=float), axis=1)
    return np.flatnonzero(dist <= cluster.radius)


def build_lattice(N: int, sigma: float = 0.0, seed: int = 0, match_N: int | None = None,
                  weak_clusters: tuple[WeakCluster, ...] = ()) -> Lattice:
    """Build the near-field lattice of dimension ``N``.

    Parameters
    ----------
    N : int ≥ 1, near-field dimension.
    sigma : standard deviation of the Gaussian perturbation of interior particles, in ℓ (0 = regular).
    seed : seed of the perturbation.
    match_N : dimension of the lattice whose perturbation is used (``N`` if None); must be ≤ N.
    weak_clusters : clusters of weak elements; none may touch Γ (Section 4.2: elements at Γ match the far field).

    >>> small = build_lattice(8, sigma=1/6, seed=3)
    >>> big = build_lattice(12, sigma=1/6, seed=3, match_N=8)
    >>> i, j = small.index(2, 2), big.index(2, 2)
    >>> bool(np.allclose(small.position[i], big.position[j]))
    True
    """
    N = geo._check_dimension(N)
    if sigma < 0:
        raise ValueError(f"perturbation sigma must be >= 0, got {sigma}")
    match = N if match_N is None else geo._check_dimension(match_N)
    if match > N:
        raise ValueError(f"match_N = {match} must not exceed N = {N}")
    mn = geo.near_field_particles(N)
    position = geo.regular_position(mn)
    if sigma > 0:
        offsets = perturbation_offsets(match, sigma, seed)
        for i, (m, n) in enumerate(mn.tolist()):
            d = offsets.get((m, n))
            if d is not None:
                position[i] += d
    triangles = geo.triangles_within(mn)
    if sigma > 0:
        _check_triangles(position, triangles, sigma, seed)
    bonds, multiplicity, edge_bond = geo.bonds_from_triangles(triangles, len(mn))
    mass = geo.vertex_triangle_count(triangles, len(mn)) / 6.0
    lookup = {(int(m), int(n)): i for i, (m, n) in enumerate(mn)}
    gamma = np.asarray([lookup[p] for p in geo.interface(N)], dtype=np.int64)
    factor = np.ones(len(bonds))
    on_gamma = np.zeros(len(mn), dtype=bool)
    on_gamma[gamma] = True
    for cluster in weak_clusters:
        chosen = select_weak_bonds(mn, position, bonds, cluster)
        if on_gamma[bonds[chosen]].any():
            raise ValueError("a weak cluster touches the interface Γ; elements at Γ must match the far field")
        factor[chosen] *= cluster.factor
    return Lattice(N=N, mn=mn, position=position, mass=mass, gamma=gamma,
                   configuration=geo.cell_configuration(N), triangles=triangles, bonds=bonds,
                   fraction=multiplicity / 2.0, factor=factor, edge_bond=edge_bond,
                   sigma=float(sigma), seed=int(seed), match_N=match)


def _layer_weights(mn, triangles, layering):
    """Per triangle (r, e, 2ζ′e) of its layer (:meth:`hexbem.layers.Layering.triangle_layer`) and the particle
    masses they give by the triangle rule (r/6 per vertex)."""
    layer = layering.triangle_layer(mn, triangles)
    r = np.array([lay.density for lay in layering.layers])[layer]
    e = np.array([lay.stiffness for lay in layering.layers])[layer]
    d = np.array([2.0 * lay.loss * lay.stiffness for lay in layering.layers])[layer]
    mass = np.zeros(len(mn))
    np.add.at(mass, np.asarray(triangles).ravel(), np.repeat(r / 6.0, 3))
    return (r, e, d), mass


def layered_near_field(base: Lattice, layering) -> Lattice:
    """The near field ``base`` (of :func:`build_lattice`) in a layered medium (:class:`hexbem.layers.Layering`),
    for ``boundary.kind = "bem"``: the same particles, Γ and elements, each triangle weighted by its layer
    (masses r/6 per vertex, half elements e and 2ζ′e), so that a near field may reach across layer interfaces.
    Γ must lie above a rigid base.

    >>> from hexbem.layers import Layer, Layering
    >>> lat = layered_near_field(build_lattice(3), Layering((Layer(1), Layer(None, density=2.0, stiffness=4.0))))
    >>> [round(float(lat.mass[lat.index(*p)]), 12) for p in ((0, 0), (1, 1), (0, 2))]  # 1/2 in layer 1; 1/2 + 1; 2
    [0.5, 1.5, 2.0]
    """
    layering.check_row(base.N, "the near field's bottom row (Γ)")
    weights, mass = _layer_weights(base.mn, base.triangles, layering)
    return replace(base, mass=mass, layer_weights=weights)


def build_layered_reference(base: Lattice, layering) -> Lattice:
    """The lattice ``base`` (of :func:`build_lattice`, dimension N) in a layered medium
    (:class:`hexbem.layers.Layering`), for ``boundary.kind = "fixed"``: the half-hexagon cut by the rigid base,
    its triangles weighted by their layers (as :func:`layered_near_field`), its outer edge Γ_N and the base
    row held fixed (``gamma``). The perturbation and weak clusters are ``base``'s (inside ``match_N``, which
    must lie above the base).

    >>> from hexbem.layers import Layer, Layering
    >>> lat = build_layered_reference(build_lattice(6), Layering((Layer(2), Layer(2, density=3.0, stiffness=2.0)),
    ...                                                          base="rigid"))
    >>> int(lat.mn[:, 1].max()), float(lat.mass[lat.index(0, 2)]), float(lat.mass[lat.index(1, 3)])  # (1 + 3)/2, 3
    (4, 2.0, 3.0)
    """
    depth = layering.depth if layering.rigid else None
    if depth is not None and base.match_N is not None and base.sigma > 0 and base.match_N >= depth:
        raise ValueError(f"the perturbed region (match_N = {base.match_N}) reaches the rigid base at row {depth}")
    keep = np.ones(base.n_particles, bool) if depth is None else base.mn[:, 1] <= depth
    idx = -np.ones(base.n_particles, dtype=np.int64)
    idx[keep] = np.arange(int(keep.sum()))
    mn, position = base.mn[keep], base.position[keep]
    triangles = idx[base.triangles[keep[base.triangles].all(axis=1)]]
    bonds, multiplicity, edge_bond = geo.bonds_from_triangles(triangles, len(mn))
    weights, mass = _layer_weights(mn, triangles, layering)
    # The weak factors of the elements, carried over by their particles (the bond set differs below the base).
    key = {tuple(sorted((int(i), int(j)))): f for (i, j), f in zip(idx[base.bonds], base.factor) if i >= 0 and j >= 0}
    factor = np.array([key[(int(i), int(j))] for i, j in bonds])
    held = np.zeros(len(mn), bool)
    held[idx[base.gamma][idx[base.gamma] >= 0]] = True
    if depth is not None:
        held[mn[:, 1] == depth] = True
    return Lattice(N=base.N, mn=mn, position=position, mass=mass, gamma=np.flatnonzero(held),
                   configuration=np.zeros(0, dtype=np.int64), triangles=triangles, bonds=bonds,
                   fraction=multiplicity / 2.0, factor=factor, edge_bond=edge_bond, sigma=base.sigma,
                   seed=base.seed, match_N=base.match_N, layer_weights=weights)
