"""The layered far field (hexbem.layers): Green's functions and the far field's stiffness on Γ.

Independent references: a brute-force truncated strip assembled layer by layer by the triangle rule
(tests/bruteforce.py; no hexbem.greens), reciprocity, the high-s mass limit, the half-plane as the limit of a
deep layer, and the half-plane itself for a one-layer medium.
"""

import numpy as np
import pytest

import bruteforce as bf
from hexbem import boundary as bd
from hexbem import greens as gr
from hexbem.layers import Layer, Layering

LAYER16 = Layering((Layer(16),), base="rigid")
TWO_LAYERS = Layering((Layer(8), Layer(8, stiffness=4.0)), base="rigid")
SOFT_OVER_STIFF = Layering((Layer(6), Layer(None, density=1.2, stiffness=4.0, damping_ratio=0.1)))
MEDIA = {"16 rows on a rigid base": LAYER16, "8 rows at E over 8 at 4E, rigid base": TWO_LAYERS,
         "soft over stiff unbounded": SOFT_OVER_STIFF}
RECEIVERS = [(0, 0), (3, 1), (8, 4), (-5, 5), (0, 10), (1, 15)]
# Strip sizes: at Re s = 0.25 the echo of the strip's fixed sides (2·80ℓ away and back) and of its fixed bottom
# (the unbounded layer's, 80 rows down) is below 1e-14: measured, half-width 40 leaves 2e-8, 80 → 120 changes
# 3e-15, and 60 rows of depth leave 2e-11. Agreement then measured ≤ 8e-15.
HALF_WIDTH, DEPTH = 80, 80


@pytest.mark.parametrize("name", list(MEDIA))
@pytest.mark.parametrize("s", [0.25, 0.25 + 0.8j, 1.0 + 2.0j])
def test_displacement_matches_the_brute_force_strip(name, s):
    # Observed agreement 1e-15 … 3e-15; the tolerance 1e-10 is the contract (quadrature tol 1e-12).
    lay = MEDIA[name]
    g = gr.displacement(s, (0, 0), RECEIVERS, medium=lay)
    ref = bf.layered_greens(s, lay, (0, 0), RECEIVERS, HALF_WIDTH, DEPTH)
    assert np.abs(g - ref).max() <= 1e-10 * np.abs(ref).max()


@pytest.mark.parametrize("name", list(MEDIA))
def test_far_field_stiffness_matches_the_brute_force_strip(name):
    # χ(s) on Γ of N = 4: the Schur complement of the strip's far-field triangles (of every layer) onto Γ.
    lay, s, N = MEDIA[name], 0.3 + 0.9j, 4
    chi = bd.stiffness(s, N, medium=lay)
    ref = bf.layered_far_field_stiffness(s, lay, N, HALF_WIDTH, DEPTH)
    assert np.abs(chi - ref).max() <= 1e-10 * np.abs(ref).max()


def test_a_near_field_across_a_layer_interface():
    # N = 6 reaches into the second layer (interface at row 4): the near field's Z_N takes each triangle's
    # layer, so near field plus far field is still the layered medium.
    lay = Layering((Layer(4), Layer(10, density=2.0, stiffness=3.0, damping_ratio=0.05)), base="rigid")
    s, N = 0.4 + 0.5j, 6
    chi = bd.stiffness(s, N, medium=lay)
    ref = bf.layered_far_field_stiffness(s, lay, N, HALF_WIDTH, DEPTH)
    assert np.abs(chi - ref).max() <= 1e-10 * np.abs(ref).max()


def test_the_near_field_with_the_boundary_across_a_layer_interface():
    # Figs. 7-8 across an interface: the lattice N = 6 with its triangles weighted by their layers
    # (hexbem.lattice.layered_near_field) and the boundary equation (44) with the layered β(s) must give
    # the layered medium's Green's function at every near-field particle (the "s" path: ζ′ differs).
    from hexbem.laplace import bkv_response
    from hexbem.lattice import build_lattice, layered_near_field

    lay = Layering((Layer(4), Layer(10, density=2.0, stiffness=3.0, damping_ratio=0.05)), base="rigid")
    lat = layered_near_field(build_lattice(6), lay)
    recv = [(0, 0), (3, 1), (0, 4), (2, 4), (1, 5), (6, 6), (-3, 5)]
    for s in (0.3 + 0.2j, 0.5 + 1.1j):
        u = bkv_response(s, lat, (1, 1), (0.3, 1.0), None, recv, medium=lay)
        g = gr.displacement(s, (1, 1), recv, medium=lay) @ np.array([0.3, 1.0])
        # both carry the quadrature tolerance 1e-12; measured 7e-16 (the unweighted lattice: 7e-2)
        assert np.abs(u - g).max() <= 1e-10 * np.abs(g).max()


@pytest.mark.parametrize("name", list(MEDIA))
def test_reciprocity(name):
    # g_ab(x, y) = g_ba(y, x): the layered operator is symmetric (complex, not Hermitian). Tolerance: both
    # sides carry the quadrature tolerance 1e-12.
    lay, s = MEDIA[name], 0.5 + 0.7j
    a, b = (3, 1), (-4, 6)
    g_ab = gr.displacement(s, a, [b], medium=lay)[0]
    g_ba = gr.displacement(s, b, [a], medium=lay)[0]
    assert np.abs(g_ab - g_ba.T).max() <= 1e-11 * np.abs(g_ab).max()


@pytest.mark.parametrize("row", [0, 8, 9])
def test_high_s_mass_limit(row):
    # s² g(x, x) → M(x)⁻¹: at the surface the mass is 1/2, on the interface row 8 of TWO_LAYERS the two
    # layer's halves, (r_above + r_below)/2, and at row 9 inside the second layer r = 3. The error is
    # dominated by the damping, 2ζ′ K_xx/(M s) = O(1/s): it must fall tenfold from s = 400 to 4000.
    lay = Layering((Layer(8), Layer(8, density=3.0, stiffness=4.0)), base="rigid")
    mass = {0: 0.5, 8: (1.0 + 3.0) / 2, 9: 3.0}[row]
    err = []
    for s in (400.0, 4000.0):
        g = gr.displacement(s, (row % 2, row), [(row % 2, row)], medium=lay)[0]
        err.append(np.abs(s * s * g * mass - np.eye(2)).max())
    assert err[1] < 2e-4 and 8 < err[0] / err[1] < 12, err


def test_a_deep_layer_approaches_the_half_plane():
    # A layer of d rows on a rigid base against the half-plane: the base's echo decays geometrically with the
    # round trip 2d (measured at s = 0.5 + 0.5i: 1.2e-5 at d = 8, 1.7e-10 at 16, rounding from 30 on).
    s = 0.5 + 0.5j
    half = gr.displacement(s, (0, 0), RECEIVERS[:3])
    err = [np.abs(gr.displacement(s, (0, 0), RECEIVERS[:3], medium=Layering((Layer(d),), base="rigid")) - half).max()
           / np.abs(half).max() for d in (8, 16, 40)]
    assert err[0] > 1e-7 and err[1] < 1e-3 * err[0] and err[2] <= 1e-14, err


def test_one_unbounded_layer_is_the_half_plane():
    # The layered code path with one unbounded layer (and the "w" path) against the half-plane's own code.
    s = np.array([0.3 + 0.2j, 1.5 - 1.0j])
    one = Layering((Layer(None, damping_ratio=0.1),))
    assert one.proportional and one.homogeneous
    np.testing.assert_allclose(gr.displacement(s, (0, 0), RECEIVERS[:4], medium=one),
                               gr.displacement(s, (0, 0), RECEIVERS[:4], zeta=0.1), rtol=0, atol=1e-14)
    np.testing.assert_allclose(bd.compliance(0.7 + 0.3j, 3, medium=one), bd.compliance(0.7 + 0.3j, 3, zeta=0.1),
                               rtol=0, atol=1e-13)


def test_the_two_paths_agree():
    # Equal C_e/K_e in both layers (ζ√(r/e) = 0.2): the "w" path (correspondence). A tiny change of the
    # second layer's damping ratio forces the "s" path; the results differ only by that change (≤ 1e-9 rel).
    prop = Layering((Layer(5), Layer(None, density=1.0, stiffness=4.0, damping_ratio=0.4)))
    near = Layering((Layer(5), Layer(None, density=1.0, stiffness=4.0, damping_ratio=0.4 * (1 + 1e-10))))
    s = 0.6 + 1.1j
    assert prop.coefficients(s).path == "w" and near.coefficients(s).path == "s"
    a = gr.displacement(s, (0, 0), RECEIVERS, medium=prop)
    b = gr.displacement(s, (0, 0), RECEIVERS, medium=near)
    assert np.abs(a - b).max() <= 1e-9 * np.abs(a).max()


@pytest.mark.parametrize("make, match", [
    (lambda: Layering(()), "at least one layer"),
    (lambda: Layering((Layer(4),), base="bedrock"), "base must be one of 'rigid', 'none'"),
    (lambda: Layering((Layer(None),), base="rigid"), "needs a finite last layer"),
    (lambda: Layering((Layer(4),), base="none"), "takes no rows"),
    (lambda: Layering((Layer(None), Layer(4)), base="rigid"), "only the last layer may extend"),
    (lambda: Layering((Layer(4, stiffness=2.0),), base="rigid"), "top layer defines the units"),
    (lambda: Layer(0), "rows must be an integer >= 1"),
    (lambda: Layer(2.5), "rows must be an integer >= 1"),
    (lambda: Layer(3, stiffness=-1.0), "stiffness ratio must be a positive number"),
    (lambda: Layer(3, density=0.0), "density ratio must be a positive number"),
    (lambda: Layer(3, damping_ratio=-0.1), "damping_ratio must be a finite number >= 0"),
    (lambda: gr.displacement(-0.1 + 1j, (0, 0), [(0, 0)], medium=LAYER16), "positive real part"),
    (lambda: gr.displacement(0.5, (0, 16), [(0, 0)], medium=LAYER16), "not above the rigid base"),
    (lambda: gr.displacement(0.5, (0, 0), [(0, 0)], zeta=0.3, medium=LAYER16), "conflicts with the medium"),
    (lambda: bd.stiffness(0.5, 16, medium=LAYER16), "Γ.*not above the rigid base"),
])
def test_bad_input(make, match):
    with pytest.raises(ValueError, match=match):
        make()
