"""The triangle rule for masses and elements, perturbation, matched lattices and weak clusters."""

import numpy as np
import pytest
import scipy.sparse as sp

from hexbem import assembly, geometry as geo
from hexbem.lattice import WeakCluster, build_lattice


def test_mass_split_on_gamma():
    # Section 4.2: 1/6 at (±2N, 0), 1/3 at the corners (±N, N), 1/2 elsewhere on Γ; far field owns the rest
    # of a half-plane particle (1/2 at the surface, 1 inside). Exact fractions, so exact comparison.
    for N in (2, 8, 12):
        lat = build_lattice(N)
        near = lat.mass[lat.gamma]
        expected = np.full(3 * N + 1, 0.5)
        expected[[0, -1]] = 1 / 6
        expected[[N, 2 * N]] = 1 / 3
        np.testing.assert_allclose(near, expected, rtol=0, atol=1e-15)
        far = lat.far_mass_gamma
        expected_far = np.full(3 * N + 1, 0.5)
        expected_far[[0, -1]] = 1 / 3
        expected_far[[N, 2 * N]] = 2 / 3
        np.testing.assert_allclose(far, expected_far, rtol=0, atol=1e-15)
        # hexbem.conventions §4: M_F⁻¹ = 3, 2, …, 1.5 at the corners.
        np.testing.assert_allclose(1 / far[[0, 1, N]], [3, 2, 1.5])


def test_interior_and_surface_masses():
    lat = build_lattice(6)
    free = ~lat.on_gamma
    surface = lat.mn[:, 1] == 0
    np.testing.assert_array_equal(lat.mass[free & ~surface], 1.0)
    np.testing.assert_array_equal(lat.mass[free & surface], 0.5)


def test_bond_fractions():
    lat = build_lattice(5)
    i, j = lat.bonds.T
    along_gamma = lat.on_gamma[i] & lat.on_gamma[j]
    surface = (lat.mn[i, 1] == 0) & (lat.mn[j, 1] == 0)
    np.testing.assert_array_equal(lat.fraction[along_gamma | surface], 0.5)
    np.testing.assert_array_equal(lat.fraction[~(along_gamma | surface)], 1.0)


def _patch(L):
    mn = geo.near_field_particles(L)
    return mn, geo.regular_position(mn), geo.triangles_within(mn)


def test_near_plus_far_is_the_half_plane_on_a_patch():
    # Split the triangles of a big patch into those inside the N near field and the rest (the far field);
    # their separately assembled masses and stiffnesses must add up to the patch's, and the patch's interior
    # rows must be the regular half-plane's Eqs. (9)-(10) at s = 0, ζ = 0.
    L, N = 10, 4
    mn, x, tris = _patch(L)
    inside = geo.in_near_field(mn, N)[tris].all(axis=1)
    K_near = assembly.stiffness_matrix(x, tris[inside], n_particles=len(mn))
    K_far = assembly.stiffness_matrix(x, tris[~inside], n_particles=len(mn))
    K = assembly.stiffness_matrix(x, tris)
    assert abs(K_near + K_far - K).max() < 1e-15
    m_near = assembly.lumped_mass(tris[inside], len(mn))
    m_far = assembly.lumped_mass(tris[~inside], len(mn))
    np.testing.assert_allclose(m_near + m_far, assembly.lumped_mass(tris, len(mn)), atol=1e-15)
    # Eq. (9)-(10) row of an interior particle (m, n) = (0, 4), written out from the paper.
    idx = {tuple(p): k for k, p in enumerate(mn.tolist())}
    m0, n0 = 0, 4
    r3 = np.sqrt(3)
    expect = {  # (neighbour, row comp, col comp): coefficient of Eqs. (9)-(10) with (1+2ζs)/3 → 1/3
        ((m0, n0), 0, 0): 1.0, ((m0, n0), 1, 1): 1.0,
        ((m0 - 2, n0), 0, 0): -1 / 3, ((m0 + 2, n0), 0, 0): -1 / 3,
    }
    for dm, dn in [(-1, 1), (1, 1), (-1, -1), (1, -1)]:
        expect[((m0 + dm, n0 + dn), 0, 0)] = -1 / 12
        expect[((m0 + dm, n0 + dn), 1, 1)] = -1 / 4
    for (dm, dn), sign in [((-1, 1), 1), ((1, 1), -1), ((-1, -1), -1), ((1, -1), 1)]:
        expect[((m0 + dm, n0 + dn), 0, 1)] = sign * r3 / 12
        expect[((m0 + dm, n0 + dn), 1, 0)] = sign * r3 / 12
    row = K.tocsr()
    i = idx[(m0, n0)]
    for a in (0, 1):
        got = row[2 * i + a].toarray().ravel()
        want = np.zeros_like(got)
        for (p, ra, cb), v in expect.items():
            if ra == a:
                want[2 * idx[p] + cb] = v
        np.testing.assert_allclose(got, want, atol=1e-15)


def test_lattice_matrices_match_bond_sum():
    # Triangle-edge assembly equals the sum over bonds of fraction × factor × K_e d dᵀ (two routes, one answer).
    lat = build_lattice(6, sigma=0.1, seed=2, weak_clusters=(WeakCluster(0.2, center=(0.0, 2.6), radius=1.1),))
    M, C, K = assembly.lattice_matrices(lat, zeta=0.2)
    r, c, v = assembly.bond_matrix_data(lat.position, lat.bonds, lat.fraction * lat.factor / 3)
    K2 = sp.coo_matrix((v, (r, c)), shape=K.shape).tocsr()
    assert abs(K - K2).max() < 1e-15
    assert abs(C - 0.4 * K).max() < 1e-15
    np.testing.assert_allclose(M.diagonal()[::2], lat.mass)


def test_perturbation_statistics_and_gamma_fixed():
    lat = build_lattice(24, sigma=0.1, seed=11)
    d = lat.position - geo.regular_position(lat.mn)
    np.testing.assert_array_equal(d[lat.gamma], 0.0)
    np.testing.assert_array_equal(d[lat.mn[:, 1] == 0, 1], 0.0)   # free surface stays flat
    inner = ~lat.on_gamma & (lat.mn[:, 1] > 0)
    # ~1600 Gaussian draws: the sample std is within 3·σ/sqrt(2n) of σ with probability > 99.7 %.
    n = inner.sum() * 2
    assert abs(d[inner].std() - 0.1) < 3 * 0.1 / np.sqrt(2 * n)
    # Rest lengths come from the perturbed positions: the lattice starts unstressed.
    np.testing.assert_allclose(lat.rest_length, np.linalg.norm(lat.rest_vector, axis=1))


def test_matched_perturbation_equal_on_shared_part():
    small = build_lattice(8, sigma=1 / 6, seed=7)
    big = build_lattice(12, sigma=1 / 6, seed=7, match_N=8)
    reg_big = geo.regular_position(big.mn)
    for k, (m, n) in enumerate(small.mn.tolist()):
        np.testing.assert_array_equal(big.position[big.index(m, n)], small.position[k])
    outside = ~geo.in_near_field(big.mn, 8) | np.isin(np.arange(big.n_particles),
                                                        [big.index(*p) for p in geo.interface(8)])
    np.testing.assert_array_equal(big.position[outside], reg_big[outside])
    assert (big.position[~outside] != reg_big[~outside]).any()


def test_weak_cluster_by_region_and_by_list():
    region = WeakCluster(0.2, center=(0.0, 2 * np.sqrt(3) / 2), radius=0.6)
    lat = build_lattice(6, weak_clusters=(region,))
    weak = np.flatnonzero(lat.factor < 1)
    # Midpoints within 0.6 of particle (0, 2): its six bonds (midpoints at distance 0.5).
    assert len(weak) == 6
    assert all(lat.index(0, 2) in lat.bonds[k] for k in weak)
    listed = WeakCluster(0.5, elements=((0, 2, 2, 2), (0, 2, 1, 3)))
    lat2 = build_lattice(6, weak_clusters=(listed,))
    assert sorted(np.flatnonzero(lat2.factor < 1)) == sorted([lat2.bond_index((0, 2), (2, 2)),
                                                               lat2.bond_index((0, 2), (1, 3))])
    np.testing.assert_array_equal(lat2.factor[lat2.factor < 1], 0.5)


def test_weak_cluster_errors():
    with pytest.raises(ValueError, match="touches the interface"):
        build_lattice(4, weak_clusters=(WeakCluster(0.2, center=(0.0, 4 * np.sqrt(3) / 2), radius=1.0),))
    with pytest.raises(ValueError, match="not neighbours"):
        build_lattice(4, weak_clusters=(WeakCluster(0.2, elements=((0, 0, 4, 0),)),))
    with pytest.raises(ValueError, match="either center"):
        WeakCluster(0.2, center=(0, 0), radius=1.0, elements=((0, 0, 2, 0),))


def test_bad_perturbations_are_refused():
    with pytest.raises(ValueError, match="sigma must be >= 0"):
        build_lattice(4, sigma=-0.1)
    with pytest.raises(ValueError, match="inverts a triangle"):
        build_lattice(8, sigma=0.5, seed=0)
    with pytest.raises(ValueError, match="match_N"):
        build_lattice(4, sigma=0.1, match_N=6)
