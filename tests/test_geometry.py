"""Particle sets, Γ and its cell configurations, counted independently of the code under test."""

import numpy as np
import pytest

from hexbem import boundary, geometry as geo


@pytest.mark.parametrize("N", [1, 2, 3, 8, 12, 24])
def test_particle_and_gamma_counts(N):
    # Closed forms of hexbem.conventions §2: (N+1)(2N+1) − N(N+1)/2 particles, 3N + 1 on Γ.
    assert len(geo.near_field_particles(N)) == (N + 1) * (2 * N + 1) - N * (N + 1) // 2
    gamma = boundary.interface(N)
    assert len(gamma) == 3 * N + 1 == len(set(gamma))


def test_known_counts_of_the_paper():
    assert len(geo.near_field_particles(8)) == 117
    assert len(geo.near_field_particles(12)) == 247
    assert len(boundary.interface(8)) == 25


@pytest.mark.parametrize("N", [1, 4, 9])
def test_gamma_is_the_outline_in_canonical_order(N):
    gamma = boundary.interface(N)
    assert gamma[0] == (-2 * N, 0) and gamma[-1] == (2 * N, 0)
    assert gamma[N] == (-N, N) and gamma[2 * N] == (N, N)
    # Consecutive Γ particles are neighbours: the walk never jumps.
    for (m1, n1), (m2, n2) in zip(gamma, gamma[1:]):
        assert (m2 - m1, n2 - n1) in geo.NEIGHBOUR_OFFSETS
    # Γ is exactly the set of near-field particles with a half-plane neighbour outside the near field.
    inside = {tuple(p) for p in geo.near_field_particles(N).tolist()}
    outline = {(m, n) for (m, n) in inside
               if any((m + dm, n + dn) not in inside and n + dn >= 0 for dm, dn in geo.NEIGHBOUR_OFFSETS)}
    assert outline == set(gamma)


@pytest.mark.parametrize("N", [1, 2, 8])
def test_cell_configurations(N):
    codes = geo.cell_configuration(N).tolist()
    expected = [1] + [2] * (N - 1) + [3] + [4] * (N - 1) + [5] + [6] * (N - 1) + [7]
    assert codes == expected


def test_triangle_counts_and_orientation():
    # The half-hexagon of dimension N is three equilateral triangles of side N, each holding N² unit
    # triangles, so 3N² in all, each of area √3/4.
    for N in (1, 2, 5, 8):
        mn = geo.near_field_particles(N)
        tris = geo.triangles_within(mn)
        assert len(tris) == 3 * N * N
        x = geo.regular_position(mn)
        a, b, c = x[tris[:, 0]], x[tris[:, 1]], x[tris[:, 2]]
        area = 0.5 * ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
        np.testing.assert_allclose(area, np.sqrt(3) / 4, rtol=1e-14)


@pytest.mark.parametrize("bad", [(1, 0), (0, -2), (0.5, 1)])
def test_check_particle_rejects(bad):
    with pytest.raises(ValueError, match="particle"):
        geo.check_particle(*bad)


@pytest.mark.parametrize("N", [0, -3, 2.5, True])
def test_bad_dimension(N):
    with pytest.raises(ValueError, match="dimension N"):
        boundary.interface(N)
