"""Half-plane Green's displacements (hexbem.greens) against independent checks (hexbem.conventions §5)."""

import cmath
import math

import numpy as np
import pytest

from hexbem import assembly as asm
from hexbem import geometry as geo
from hexbem import greens as gr

import bruteforce as bf

ZETA = 0.2


# --- against the brute-force lattice -------------------------------------------------------------

RECEIVERS = [(0, 0), (2, 0), (-3, 1), (1, 3), (4, 6), (-6, 2), (0, 8), (5, 1)]


@pytest.mark.parametrize("s", [0.5, 0.8 + 0.7j, 0.4 + 2.0j])
@pytest.mark.parametrize("source", [(0, 0), (1, 3), (-2, 6)])
def test_displacement_matches_bruteforce(s, source):
    # The patch (L = 30 vs 36) must first be converged itself; at Re s >= 0.4 the fixed edge's echo
    # is ~exp(-0.4 * 2 * 20 / 0.61) < 1e-11. Tolerance 1e-10: the brute force's convergence plus
    # the trapezoid rule's tol = 1e-12 and rounding (observed ~1e-15).
    ref, selfconv = bf.converged(lambda L: bf.greens(s, ZETA, source, RECEIVERS, L), 30)
    assert selfconv < 1e-11
    g = gr.displacement(s, source, RECEIVERS, zeta=ZETA, tol=1e-12)
    assert np.abs(g - ref).max() <= 1e-10 * np.abs(ref).max()


def test_equilibrium_free_surface_and_load():
    # The half-plane equations assembled by the triangle rule, applied to g_u, give the unit load at
    # the source and zero everywhere else, surface rows included: both surface reactions R_x and R_z
    # vanish (Eq. 31, with its erratum). Tolerance: rounding in sums of O(1) terms times g (~1e-14).
    s, src = 0.3 + 0.9j, (1, 1)
    rows = [(m, n) for n in range(5) for m in range(-9 - n % 2, 10, 2) if (m + n) % 2 == 0]
    big = [(m, n) for n in range(6) for m in range(-12 - n % 2, 13, 2) if (m + n) % 2 == 0]
    mn = np.asarray(big)
    tri = geo.triangles_within(mn)
    Z = ((1 + 2 * ZETA * s) * asm.stiffness_matrix(geo.regular_position(mn), tri)
         + s * s * asm.mass_matrix(tri, len(mn))).toarray()
    g = gr.displacement(s, src, big, zeta=ZETA)                     # (P, 2, 2)
    res = Z @ g.transpose(0, 1, 2).reshape(2 * len(big), 2)
    lookup = {p: i for i, p in enumerate(big)}
    for p in rows:                                                  # only rows whose full cell is in `big`
        i = lookup[p]
        expect = np.eye(2) if p == src else np.zeros((2, 2))
        assert np.abs(res[2 * i:2 * i + 2] - expect).max() < 1e-12, p


# --- structure -----------------------------------------------------------------------------------

def test_reciprocity():
    # g_u(i -> j) = g_u(j -> i)^T: the trapezoid sums are built symmetric only up to the quadrature
    # error, so the tolerance is tol = 1e-12 relative plus rounding.
    s = 0.35 + 1.3j
    pts = [(0, 0), (3, 1), (-4, 4), (7, 5), (-1, 9)]
    G = np.stack([gr.displacement(s, p, pts, zeta=ZETA) for p in pts])   # [source, receiver, a, b]
    scale = np.abs(G).max()
    for i in range(len(pts)):
        for j in range(len(pts)):
            assert np.abs(G[i, j] - G[j, i].T).max() < 1e-12 * scale


def test_mirror_symmetry():
    # Mirror x -> -x: g_xx, g_zz even, g_xz odd. Exact up to quadrature (1e-12) and rounding.
    s = 0.6 + 0.6j
    g = gr.displacement(s, (0, 2), [(3, 1), (-3, 1)], zeta=ZETA)
    Mir = np.diag([-1.0, 1.0])
    assert np.abs(Mir @ g[0] @ Mir - g[1]).max() < 1e-12 * np.abs(g).max()


def test_correspondence_principle():
    # g(s, zeta) (1 + 2 zeta s) = g(s', 0) with s'^2 = -w: both are the same G0(w), evaluated by two
    # independent quadratures; tolerance = twice tol.
    pts = [(0, 0), (5, 3)]
    for s in (0.3 + 0.8j, 1.2 - 0.4j):
        w = -s * s / (1 + 2 * ZETA * s)
        s0 = cmath.sqrt(-w)
        a = gr.displacement(s, (1, 1), pts, zeta=ZETA) * (1 + 2 * ZETA * s)
        b = gr.displacement(s0, (1, 1), pts, zeta=0.0)
        assert np.abs(a - b).max() < 2e-12 * np.abs(b).max()


def test_vectorised_s_matches_scalar():
    s = np.array([[0.5, 0.2 + 1j], [2.0 - 1j, 0.05 + 0.3j]])
    g = gr.displacement(s, (0, 0), [(2, 2)], zeta=ZETA)
    assert g.shape == (2, 2, 1, 2, 2)
    assert np.array_equal(g[1, 0], gr.displacement(s[1, 0], (0, 0), [(2, 2)], zeta=ZETA))


# --- the chain's modes against the paper's dispersion relation ---------------------------------

@pytest.mark.parametrize("theta", [0.3, 1.7, -2.5])
@pytest.mark.parametrize("s", [0.4 + 0.9j, 1.5, 0.05 + 2.0j])
def test_decaying_modes_match_eqs_15_16_20(theta, s):
    # lambda = e^{i sqrt3 kz/2} e^{-i kx/2} with kx = -theta. The two eigenvalues of T give
    # cos(sqrt3 kz/2) equal to Eq. (16)'s two roots, and T's eigenvectors have B/A = D of Eq. (20).
    # Tolerance 1e-10: Eq. (16) loses digits through its square root near coalescence.
    w = -s * s / (1 + 2 * ZETA * s)
    T = gr.transfer_matrix(np.array([theta]), w)[0]
    lam, vec = np.linalg.eig(T)
    assert np.all(np.abs(lam) < 1)
    kx = -theta
    mu = lam * np.exp(-0.5j * theta)
    cz = (mu + 1 / mu) / 2
    sz = (mu - 1 / mu) / 2j
    K = 1 + 2 * ZETA * s
    c = math.cos(kx)
    root = np.sqrt(complex(s**4 * (2 * c - 1) - 2 * s * s * K * (c - 1) ** 2 + 0.5 * K * K * (c - 1) ** 3))
    eq16 = np.array([(2 * (1 + s * s / K) - c) * math.cos(kx / 2) + sg * root / K for sg in (1, -1)])
    assert min(np.abs(cz[0] - eq16)) < 1e-10 and min(np.abs(cz[1] - eq16)) < 1e-10
    assert abs(cz[0] - cz[1]) > 1e-6                      # the two roots, not one twice
    D = vec[1] / vec[0]
    eq20 = (math.sqrt(3) / 3 * math.sin(kx / 2) * sz) / (1 + s * s / K - math.cos(kx / 2) * cz)
    assert np.abs(D - eq20).max() < 1e-10 * max(1.0, np.abs(D).max())


def test_band_maximum_and_surface_modes():
    # The bulk band of w is [0, 2] (M points of the Brillouin zone). Above it the half-plane chain is
    # regular for every theta (no surface mode above the band): det of the closed surface chain keeps
    # away from zero on w in (2, 3.5].
    assert abs(gr._band_maximum(361) - gr.W_MAX) < 1e-12
    theta = np.linspace(-np.pi, np.pi, 721)
    # Measured: max_θ |G| = 20.65 at w = 2.02, falling with w (1.16 at 3.46); times √(w − 2) it is 2.92 at
    # w = 2.02, falling to 1.40 at 3.46 (and 3.00 at w = 2.0001): the growth towards the band edge is the
    # square-root branch point of the band edge, not a pole (a surface mode above the band would make
    # |G| grow like 1/(w − w_s) and the scaled value blow up). Bounds: the measured 2.92 and 20.65 plus 10 %.
    scaled = []
    for w in np.linspace(2.02, 3.5, 38):
        G = gr.chain_greens(theta, w, 0)[0, 0]
        assert np.isfinite(G).all()
        scaled.append(np.abs(G).max() * np.sqrt(w - 2))
    assert max(scaled) <= 1.1 * 2.92 and scaled[0] / np.sqrt(0.02) <= 1.1 * 20.65
    assert np.all(np.diff(scaled) < 0)      # no bump: nothing resonates above the band


def test_analytic_left_of_the_parabola():
    # Points with Re s < 0 off the arcs are evaluated on the principal branch, which is analytic there
    # (C minus the arcs is connected): Cauchy's mean value over a circle left of Re s = -zeta (Im s)^2,
    # reaching around the arc's end (-0.4 + 1.356i at distance 0.71 > r), reproduces the centre.
    # 96 nodes: trapezoid error (0.5/0.71)^96 ~ 1e-15.
    c, r = -0.7 + 2.0j, 0.5
    ss = c + r * np.exp(2j * np.pi * np.arange(96) / 96)
    assert np.all(np.abs(ss[:, None] - gr.spectral_arc(ZETA, 400)[None]).min(axis=1) > 0.1)
    g = gr.displacement(ss, (0, 0), [(2, 2)], zeta=ZETA)
    mean = g.mean(axis=0)
    centre = gr.displacement(c, (0, 0), [(2, 2)], zeta=ZETA)
    assert np.abs(mean - centre).max() < 1e-11 * np.abs(centre).max()


def test_jump_across_the_arc():
    # Across the spectral arc the principal-branch value jumps: the arc is a genuine cut.
    w = 1.0
    s_arc = -ZETA * w + 1j * math.sqrt(w - ZETA**2 * w**2)
    normal = 1.0 - 0.4j                                   # roughly normal to the arc at w = 1
    d = 1e-3 * normal / abs(normal)
    a = gr.displacement(s_arc + d, (0, 0), [(0, 0)], zeta=ZETA, tol=1e-8)
    b = gr.displacement(s_arc - d, (0, 0), [(0, 0)], zeta=ZETA, tol=1e-8)
    assert np.abs(a - b).max() > 0.1 * np.abs(a).max()


# --- bad input -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    (dict(s=0.0), "spectral arc"),
    (dict(s=-0.2 + 1j * math.sqrt(1 - 0.04)), "spectral arc"),
    (dict(s=-2.5), "stiffness"),
    (dict(s=1.0, zeta=-0.1), "zeta"),
    (dict(s=1.0, source=(1, 0)), "m \\+ n must be even"),
    (dict(s=1.0, receivers=[(0, -2)]), "n must be >= 0"),
    (dict(s=np.inf), "finite"),
])
def test_bad_input(kwargs, match):
    args = dict(s=1.0, source=(0, 0), receivers=[(0, 0)], zeta=ZETA)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        gr.displacement(**args)


def test_bad_frequency_squared():
    with pytest.raises(ValueError, match="spectrum"):
        gr.displacement0(1.3, (0, 0), [(0, 0)])
