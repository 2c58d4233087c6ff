"""Laplace-domain response of the linear BKV system with Eq. (44) against the half-plane (Figs. 7–8)."""

import numpy as np
import pytest

from hexbem import laplace as lp
from hexbem.lattice import build_lattice, WeakCluster
from hexbem.loads import Pulse

import bruteforce as bf

ZETA = 0.2
PULSE = Pulse(amplitude=0.00902)            # 0.1 MN in force units (hexbem.conventions §1), Ω_F = 0.5, one period
RECEIVERS = [(0, 0), (8, 4)]
# BKV + boundary against the half-plane at s = iΩ: measured 1.3e-15 of the largest displacement, ×100.
ROUNDING_BKV_HALFPLANE = 1.3e-13


@pytest.fixture(scope="module")
def lattice8():
    return build_lattice(8)


def test_figs_7_8_bkv_equals_halfplane(lattice8):
    # Figs. 7b and 8: s = iΩ exactly (damping keeps w = Ω²/(1 + 2iζΩ) off the spectrum). Near field
    # plus far field is exactly the half-plane, so the two agree to rounding (the report's target is
    # 1e-10 relative to the largest displacement). Measured: at most 1.3e-15 (at Ω = 0.25; 1.2e-16 at 2.2).
    # Tolerance 100× that, 1.3e-13: room for other BLAS builds and pivot orders, while a real error (a
    # wrong φ, a missing far-field mass share) shows at 1e-3 or more.
    s = 1j * np.array([0.25, 0.6, 1.3, 2.2])   # not multiples of 0.5, where the pulse transform vanishes
    u_bkv = lp.bkv_response(s, lattice8, (0, 0), (0.0, 1.0), PULSE.laplace, RECEIVERS, zeta=ZETA)
    u_hp = lp.halfplane_response(s, (0, 0), (0.0, 1.0), PULSE.laplace, RECEIVERS, zeta=ZETA)
    assert u_bkv.shape == (4, 2, 2)
    for k in range(len(s)):
        assert np.abs(u_bkv[k] - u_hp[k]).max() <= ROUNDING_BKV_HALFPLANE * np.abs(u_hp[k]).max()
    # (8, 4) is an order of magnitude below (0, 0) (Section 4.3), and x at (0, 0) vanishes by symmetry.
    assert np.all(np.abs(u_hp[:, 1, 1]) < np.abs(u_hp[:, 0, 1]))
    assert np.abs(u_hp[:, 0, 0]).max() < 1e-14 * np.abs(u_hp[:, 0, 1]).max()


def test_closures_agree(lattice8):
    # Eq. 44 (Γ rows premultiplied by β) and χ on the Γ block have the same solution; both solves are
    # dense LU on well-conditioned systems, so agreement is at rounding level: measured 7.7e-16, tolerance
    # 100× that (as above).
    s = np.array([0.3 + 0.7j, 1.5j])
    a = lp.bkv_response(s, lattice8, (2, 2), (1.0, 0.5), None, RECEIVERS + [(16, 0)], zeta=ZETA)
    b = lp.bkv_response(s, lattice8, (2, 2), (1.0, 0.5), None, RECEIVERS + [(16, 0)], zeta=ZETA, closure="chi")
    assert np.abs(a - b).max() < 7.7e-14 * np.abs(a).max()


@pytest.mark.parametrize("s", [0.45 + 0.6j, 0.8 - 1.5j])
def test_against_bruteforce(lattice8, s):
    # A fixed-edge patch of dimension 30/36 is the half-plane at these Re s (its self-convergence,
    # measured at most 1.9e-14, checked below 1e-12); load on Γ included, to exercise the Eq. 44
    # right-hand side β F_Γ. Measured agreement: at most 2.8e-15 (s = 0.45 + 0.6i, load (−12, 4)); the
    # tolerance is 100× that, 2.8e-13 (room for rounding on other machines, and still above the
    # reference's own self-convergence by a factor 15).
    for load in ((0, 0), (-12, 4)):
        recv = [(0, 0), (8, 4), (-11, 5), (16, 0)]
        ref, selfconv = bf.converged(lambda L: bf.greens(s, ZETA, load, recv, L), 30)
        assert selfconv < 1e-12
        u = lp.bkv_response(s, lattice8, load, (0.3, 1.0), 2.0, recv, zeta=ZETA)
        assert np.abs(u - ref @ np.array([0.3, 1.0]) * 2.0).max() <= 2.8e-13 * np.abs(ref).max()


def test_weak_cluster_changes_response():
    # A weak cluster makes the near field differ from the half-plane, so the responses differ; the
    # response stays reciprocal (symmetric system). Measured: reciprocal exactly (difference 0.0; 1e-12 allows
    # for rounding), and 88 % away from the half-plane, checked above 10 %.
    lat = build_lattice(4, weak_clusters=(WeakCluster(factor=0.2, center=(0.5, 0.9), radius=0.6),))
    s = 0.5 + 0.5j
    u = lp.bkv_response(s, lat, (0, 0), (0, 1), None, [(2, 2)], zeta=ZETA)
    v = lp.bkv_response(s, lat, (2, 2), (0, 1), None, [(0, 0)], zeta=ZETA)
    h = lp.halfplane_response(s, (0, 0), (0, 1), None, [(2, 2)], zeta=ZETA)
    assert abs(u[0, 1] - v[0, 1]) < 1e-12 * abs(u[0, 1])
    assert abs(u[0, 1] - h[0, 1]) > 0.1 * abs(h[0, 1])


def test_load_values():
    s = np.array([0.5, 1.0 + 1.0j])
    assert np.allclose(lp.load_values(s, PULSE.laplace), PULSE.laplace(s))
    assert np.allclose(lp.load_values(s, 3.0), 3.0)
    with pytest.raises(ValueError, match="do not match"):
        lp.load_values(s, [1.0, 2.0, 3.0])


@pytest.mark.parametrize("kwargs, match", [
    (dict(receivers=[(30, 0)]), "not in the near field"),
    (dict(load_particle=(1, 0)), "m \\+ n must be even"),
    (dict(load_direction=(1.0,)), "direction"),
    (dict(closure="beta"), "closure"),
    (dict(s=0.0), "spectral arc"),
    (dict(zeta=-0.2), "zeta"),
])
def test_bad_input(kwargs, match):
    args = dict(s=1.0, lattice=build_lattice(2), load_particle=(0, 0), load_direction=(0.0, 1.0),
                load_transform=None, receivers=[(0, 0)], zeta=ZETA)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        lp.bkv_response(**args)
