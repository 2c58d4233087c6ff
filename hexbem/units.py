"""Units: the one place where SI quantities meet hexbem's dimensionless lattice (hexbem.conventions §1).

Inside hexbem, lengths are in the interparticle distance ℓ, time in 1/ω0 with
ω0 = sqrt(3 K_e / M) the particle frequency (Section 3), masses in the
interior particle mass M and forces in M ω0² ℓ = 3 K_e ℓ. An interior bond
then has stiffness 1/3 and damping (2/3)ζ.

A triangular lattice with nearest-neighbour springs K_e, of thickness h,
has Lamé constants λ = μ = √3 K_e / (4h), hence ν = 1/4 in plane strain and
E = 2.5 μ. Each particle represents the area (√3/2) ℓ².

>>> soil = Medium(density=2000.0, youngs_modulus=20e6, spacing=0.2, thickness=1.0, damping_ratio=0.2)
>>> round(soil.particle_mass, 2), round(soil.bond_stiffness / 1e6, 2), round(soil.omega0, 1)
(69.28, 18.48, 894.4)
>>> round(soil.to_dimensionless(0.1e6, "force"), 5)
0.00902
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: SI unit of each quantity that hexbem converts.
SI_UNITS = {
    "length": "m",
    "time": "s",
    "mass": "kg",
    "force": "N",
    "velocity": "m s-1",
    "acceleration": "m s-2",
    "energy": "J",
    "power": "W",
    "frequency": "rad s-1",
    "stiffness": "N m-1",
    "damping": "N s m-1",
}

#: Plane-strain Poisson's ratio of the nearest-neighbour triangular lattice.
POISSON_RATIO = 0.25
#: Dimensionless long-wave P- and S-wave speeds, in ℓ ω0.
WAVE_SPEED_P = math.sqrt(3.0 / 8.0)
WAVE_SPEED_S = math.sqrt(1.0 / 8.0)


@dataclass(frozen=True)
class Medium:
    """A linear viscoelastic medium in SI units and the lattice that represents it.

    Parameters
    ----------
    density : kg/m³
    youngs_modulus : Pa (plane strain, ν = 1/4 is fixed by the lattice)
    spacing : interparticle distance ℓ, m
    thickness : out-of-plane thickness h, m
    damping_ratio : ζ = C_e / C_crit with C_crit = (2/3) M ω0, dimensionless
    """

    density: float
    youngs_modulus: float
    spacing: float
    thickness: float = 1.0
    damping_ratio: float = 0.2

    def __post_init__(self):
        for name in ("density", "youngs_modulus", "spacing", "thickness"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"medium {name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.damping_ratio) and self.damping_ratio >= 0):
            raise ValueError(f"medium damping_ratio must be >= 0, got {self.damping_ratio!r}")

    # --- lattice parameters (SI) ---
    @property
    def particle_mass(self) -> float:
        """M = ρ h (√3/2) ℓ², kg."""
        return self.density * self.thickness * math.sqrt(3.0) / 2.0 * self.spacing**2

    @property
    def bond_stiffness(self) -> float:
        """K_e = 8 E h / (5√3), N/m (from λ = μ = √3 K_e/(4h), E = 2.5 μ)."""
        return 8.0 * self.youngs_modulus * self.thickness / (5.0 * math.sqrt(3.0))

    @property
    def omega0(self) -> float:
        """Particle frequency ω0 = sqrt(3 K_e / M), rad/s."""
        return math.sqrt(3.0 * self.bond_stiffness / self.particle_mass)

    @property
    def critical_damping(self) -> float:
        """C_crit = (2/3) M ω0, N s/m."""
        return 2.0 / 3.0 * self.particle_mass * self.omega0

    @property
    def bond_damping(self) -> float:
        """C_e = ζ C_crit, N s/m."""
        return self.damping_ratio * self.critical_damping

    @property
    def shear_modulus(self) -> float:
        """μ = λ = √3 K_e / (4h) = E / 2.5, Pa."""
        return self.youngs_modulus / 2.5

    # --- scales: one dimensionless unit of each quantity, in SI ---
    def scale(self, quantity: str) -> float:
        """SI value of one dimensionless unit of ``quantity`` (see :data:`SI_UNITS`)."""
        ell, w0, M = self.spacing, self.omega0, self.particle_mass
        force = M * w0**2 * ell
        scales = {
            "length": ell,
            "time": 1.0 / w0,
            "mass": M,
            "force": force,
            "velocity": ell * w0,
            "acceleration": ell * w0**2,
            "energy": force * ell,
            "power": force * ell * w0,
            "frequency": w0,
            "stiffness": force / ell,
            "damping": force / (ell * w0),
        }
        try:
            return scales[quantity]
        except KeyError:
            raise ValueError(f"unknown quantity {quantity!r}; known: {', '.join(SI_UNITS)}") from None

    def to_dimensionless(self, value, quantity: str):
        """Convert an SI value (scalar or array) of ``quantity`` to hexbem's dimensionless units."""
        return value / self.scale(quantity)

    def to_si(self, value, quantity: str):
        """Convert a dimensionless value (scalar or array) of ``quantity`` to SI (unit in :data:`SI_UNITS`)."""
        return value * self.scale(quantity)

    def wave_speeds(self) -> dict[str, float]:
        """Long-wave P and S speeds in m/s."""
        v = self.scale("velocity")
        return {"P": WAVE_SPEED_P * v, "S": WAVE_SPEED_S * v}
