"""Tests for hexbem.halfplane: the half-plane's displacement history by inverse Laplace transform.

Referees:

* a big lattice with a fixed edge (the half-hexagon of dimension 30 with its Γ_30 held), solved
  exactly by modal superposition (scipy.linalg.eigh; C = 2ζK so the modes decouple). Until waves
  reflected at the fixed edge return it *is* the half-plane (hexbem.conventions §5); from the source
  (0, 0) the edge is 26 rows away, so t ≤ 30 is far from any reflection;
* the continuum limit: the impulse response of the surface displacement under a vertical point
  load grows like the Flamant solution, t·g_zz(t) → 2(1−ν²)/(πE) with ν = 1/4, E = 2.5 μ,
  μ = √3 K_e/4 (K_e = 1/3; hexbem.conventions §1), i.e. 1.65399.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from hexbem import assembly
from hexbem import geometry as geo
from hexbem import halfplane as hp
from hexbem.case import parse_case
from hexbem.loads import Pulse

ZETA = 0.2
PULSE = Pulse(amplitude=1.0)
RECEIVERS = [(0, 0), (8, 4)]
T = np.round(np.arange(1, 301) * 0.1, 12)   # 0.1 .. 30


def modal_reference(L, source, direction, pulse, receivers, t, zeta):
    """Displacements of the fixed-edge lattice of dimension L, exactly (modal superposition)."""
    mn = geo.near_field_particles(L)
    x = geo.regular_position(mn)
    tris = geo.triangles_within(mn)
    fixed = set(geo.interface(L))
    free = [i for i, p in enumerate(map(tuple, mn.tolist())) if p not in fixed]
    dofs = (2 * np.asarray(free)[:, None] + np.arange(2)).ravel()
    K = assembly.stiffness_matrix(x, tris, n_particles=len(mn)).toarray()[np.ix_(dofs, dofs)]
    m = np.repeat(assembly.lumped_mass(tris, len(mn))[free], 2)
    lam, phi = sla.eigh(K, np.diag(m))
    pos = {p: k for k, p in enumerate(map(tuple, mn[free].tolist()))}
    src = pos[tuple(source)]
    force = phi[2 * src] * direction[0] + phi[2 * src + 1] * direction[1]      # φ_q · e
    disc = np.sqrt((zeta * lam) ** 2 - lam + 0j)
    r1, r2 = -zeta * lam + disc, -zeta * lam - disc
    A, W, Tp = pulse.amplitude, pulse.frequency, pulse.duration
    c, s_ = math.cos(W * Tp), math.sin(W * Tp)

    def response(num, tau):
        # L^-1[num(s) / ((s - r1)(s - r2)(s^2 + W^2))] by residues at r1, r2, ±iW
        poles = [r1, r2, 1j * W + 0 * r1, -1j * W + 0 * r1]
        out = np.zeros((tau.size, lam.size), dtype=complex)
        for a, p in enumerate(poles):
            den = np.ones_like(r1)
            for b, q in enumerate(poles):
                if a != b:
                    den = den * (p - q)
            out += (num(p) / den)[None, :] * np.exp(np.outer(tau, p))
        return out.real

    y = response(lambda s: A * W + 0 * s, t)
    late = t > Tp
    y[late] -= response(lambda s: A * (W * c + s * s_), t[late] - Tp)
    out = np.empty((t.size, len(receivers), 2))
    for r, p in enumerate(receivers):
        k = pos[tuple(p)]
        for comp in range(2):
            out[:, r, comp] = y @ (phi[2 * k + comp] * force)
    return out


@pytest.fixture(scope="module")
def reference():
    return modal_reference(30, (0, 0), (0.0, 1.0), PULSE, RECEIVERS, T, ZETA)


@pytest.fixture(scope="module")
def response():
    return hp.time_response((0, 0), (0.0, 1.0), PULSE, RECEIVERS, T, zeta=ZETA, tol=1e-9)


def test_against_big_fixed_lattice(reference, response):
    # Measured: 9e-12 of max|u| on 0.1 <= t <= 30 (both receivers, both components). 1e-9 is 10x
    # under the target 1e-8; the estimate (2e-10 of max|u|) must cover the measured difference
    # entry by entry, up to the referee's own rounding: its residues at the modes and at ±iΩ cancel
    # at small t (each O(1/(λΩ²)) ~ 1e3 for the lowest modes, the sum O(t³)), which leaves ~1e-12
    # absolute, hence the allowance 1e-11 of max|u|.
    u = response.values
    assert u.shape == (T.size, 2, 2)
    peak = np.abs(reference).max()
    diff = np.abs(u - reference)
    assert diff.max() < 1e-9 * peak, diff.max() / peak
    assert np.all(diff <= response.error + 1e-11 * peak)
    assert response.params["estimate"] < 1e-8 and response.params["reached"]


def test_physics_of_the_response(response):
    u = response.values
    # symmetric load on the axis: no horizontal motion at the source
    assert np.abs(u[:, 0, 0]).max() < 1e-12 * np.abs(u).max()
    # the source moves with the push first (z into the medium) ...
    assert u[5, 0, 1] > 0
    # ... and (8, 4), 5.3 spacings away, stays quiet before the P wave (c_P = 0.612) arrives at
    # t ≈ 8.7 (the lattice's precursor ahead of it is tiny)
    early = T < 3.0
    assert np.abs(u[early, 1]).max() < 1e-4 * np.abs(u[:, 1]).max()
    # the work done by the load is never negative (passive medium at rest at t = 0):
    # W(t) = ∫ F u̇_z dt at the source, by the trapezoid rule on the 0.1 grid
    F = PULSE.value(T)
    v = np.gradient(u[:, 0, 1], T)
    W = np.concatenate([[0.0], np.cumsum(0.5 * (F[1:] * v[1:] + F[:-1] * v[:-1]) * 0.1)])
    assert W.min() > -1e-6 * W.max() and W[-1] > 0


class Impulse:
    """A unit impulse load: F̃(s) = 1, so u is the Green's function g(t)."""

    def laplace(self, s):
        return np.ones_like(np.asarray(s, dtype=complex))


def test_flamant_limit():
    # t g_zz(t) at the loaded surface particle approaches the continuum coefficient like 1/t:
    # measured 1.66080, 1.65734, 1.65565 at t = 100, 200, 400; Richardson on 200 and 400 gives
    # 1.65396 against 2(1-nu^2)/(pi E) = 1.65399 (2e-5). 2e-4 allows the O(1/t^2) remainder.
    t = np.array([200.0, 400.0])
    r = hp.time_response((0, 0), (0.0, 1.0), Impulse(), [(0, 0)], t, zeta=ZETA, tol=1e-9)
    tg = t * r.values[:, 0, 1]
    flamant = 2 * (1 - 1 / 16) / (math.pi * 2.5 * math.sqrt(3) / 12)
    assert abs((2 * tg[1] - tg[0]) - flamant) < 2e-4 * flamant
    # the inverse transform itself is far more accurate than this check needs
    assert np.all(t * r.error[:, 0, 1] < 1e-6 * flamant)


def test_split_pulse_agrees_with_direct_transform():
    # Before the pulse ends (t < 4π) the direct inversion of g_u F̃ is smooth too; both routes
    # must agree to the target (measured 1e-12 of max|u|).
    t = np.linspace(0.5, 12.0, 24)

    class Plain:
        laplace = staticmethod(PULSE.laplace)

    a = hp.time_response((0, 0), (0.0, 1.0), PULSE, [(2, 0)], t, tol=1e-9)
    b = hp.time_response((0, 0), (0.0, 1.0), Plain(), [(2, 0)], t, tol=1e-9)
    assert "u2" not in a.params["parts"] and "u" in b.params["parts"]
    assert np.abs(a.values - b.values).max() < 1e-9 * np.abs(a.values).max()


def test_time_response_for_case(tmp_path):
    case = parse_case({"lattice": {"N": 2}, "time": {"end": 4.0, "output_interval": 0.5},
                       "output": {"receivers": [[0, 0], [2, 0]]}}, tmp_path)
    r = hp.time_response_for_case(case)
    np.testing.assert_allclose(r.t, 0.5 * np.arange(1, 9))
    assert r.values.shape == (8, 2, 2)
    direct = hp.time_response((0, 0), case.load.direction, case.pulse(), [(0, 0), (2, 0)], r.t,
                              zeta=case.medium.damping_ratio)
    np.testing.assert_array_equal(r.values, direct.values)


def test_bad_inputs():
    with pytest.raises(ValueError, match="dehoog"):
        hp.time_response((0, 0), (0, 1), PULSE, [(0, 0)], [1.0], method="talbot")
    with pytest.raises(ValueError, match="positive"):
        hp.time_response((0, 0), (0, 1), PULSE, [(0, 0)], [0.0, 1.0])
    with pytest.raises(ValueError, match="laplace"):
        hp.time_response((0, 0), (0, 1), object(), [(0, 0)], [1.0])
    with pytest.raises(ValueError, match="unknown option"):
        hp.time_response((0, 0), (0, 1), PULSE, [(0, 0)], [1.0], Mx=2)
