"""Units against hand-computed values for the paper's soil (hexbem.conventions §1)."""

import math

import numpy as np
import pytest

from hexbem.units import Medium


@pytest.fixture
def soil():
    return Medium(density=2000.0, youngs_modulus=20e6, spacing=0.2, thickness=1.0, damping_ratio=0.2)


def test_lattice_parameters_by_hand(soil):
    # By hand: M = 2000·1·(√3/2)·0.04 = 69.282 kg; K_e = 8·20e6/(5√3) = 1.8475e7 N/m;
    # ω0 = sqrt(3·1.8475e7/69.282) = 894.43 rad/s; force unit 3 K_e ℓ = 1.1085e7 N.
    assert soil.particle_mass == pytest.approx(69.2820323, rel=1e-9)
    assert soil.bond_stiffness == pytest.approx(18475208.614, rel=1e-9)
    assert soil.omega0 == pytest.approx(894.427191, rel=1e-9)
    assert soil.scale("force") == pytest.approx(3 * soil.bond_stiffness * 0.2, rel=1e-14)
    assert soil.to_dimensionless(0.1e6, "force") == pytest.approx(0.00902, abs=5e-6)
    assert soil.to_dimensionless(1e6, "force") == pytest.approx(0.0902, abs=5e-5)
    # C_e = ζ (2/3) M ω0 and, dimensionless, C_e/(M ω0) = 2ζ/3 (an interior bond damps (2/3)ζ).
    assert soil.to_dimensionless(soil.bond_damping, "damping") == pytest.approx(2 * 0.2 / 3, rel=1e-14)
    assert soil.to_dimensionless(soil.bond_stiffness, "stiffness") == pytest.approx(1 / 3, rel=1e-14)


def test_elastic_constants(soil):
    # λ = μ = √3 K_e/(4h) gives ν = λ/(2(λ+μ)) = 1/4 and E = μ(3λ+2μ)/(λ+μ) = 2.5 μ.
    mu = math.sqrt(3) * soil.bond_stiffness / 4
    assert mu == pytest.approx(soil.shear_modulus, rel=1e-14)
    lam = mu
    assert lam / (2 * (lam + mu)) == 0.25
    assert mu * (3 * lam + 2 * mu) / (lam + mu) == pytest.approx(20e6, rel=1e-14)
    # Long-wave speeds: c_P² = (λ+2μ)/ρ, c_S² = μ/ρ, in units of ℓω0 they are sqrt(3/8), sqrt(1/8).
    c = soil.wave_speeds()
    assert c["P"] == pytest.approx(math.sqrt(3 * mu / 2000.0), rel=1e-12)
    assert c["S"] == pytest.approx(math.sqrt(mu / 2000.0), rel=1e-12)


@pytest.mark.parametrize("q", ["length", "time", "mass", "force", "velocity", "energy", "stiffness", "damping"])
def test_round_trip(soil, q):
    v = np.array([0.3, 2.0, 17.0])
    np.testing.assert_allclose(soil.to_si(soil.to_dimensionless(v, q), q), v, rtol=1e-15)


def test_bad_medium_and_quantity(soil):
    with pytest.raises(ValueError, match="youngs_modulus"):
        Medium(density=1.0, youngs_modulus=0.0, spacing=0.2)
    with pytest.raises(ValueError, match="spacing"):
        Medium(density=1.0, youngs_modulus=1.0, spacing=-1.0)
    with pytest.raises(ValueError, match="unknown quantity"):
        soil.scale("colour")
