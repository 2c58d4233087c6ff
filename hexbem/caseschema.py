"""The case file's schema: every key of ``case.toml`` with its type, default, range or choices, units and meaning.

:mod:`hexbem.case` validates a case file against it, :func:`hexbem.case.reference` writes it out as the
annotated reference case, and a sweep (:mod:`hexbem.sweep`) checks its varied keys against it. Units are those
of the file (SI where a key has a unit, dimensionless time and frequency in units of 1/ω0).

>>> SCHEMA["lattice"]["N"].default, SCHEMA["boundary"]["kind"].choices
(8, ('bem', 'fixed'))
"""

from __future__ import annotations

from dataclasses import dataclass

from . import loads as lds

__all__ = ["Key", "NUMBER", "SCHEMA", "LAYER_KEYS", "WEAK_CLUSTER_KEYS"]


@dataclass(frozen=True)
class Key:
    """One case-file key: its type, default, allowed range or choices, and what it means."""

    type: type | tuple[type, ...]
    default: object
    doc: str
    units: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple | None = None
    kind: str = "scalar"  # "scalar", "pair", "pairs", "list"


NUMBER = (int, float)

SCHEMA: dict[str, dict[str, Key]] = {
    "medium": {
        "density": Key(NUMBER, 2000.0, "mass density ρ", "kg/m³", 0, exclusive_minimum=True),
        "youngs_modulus": Key(NUMBER, 20e6, "Young's modulus E (plane strain, ν = 1/4)", "Pa", 0,
                              exclusive_minimum=True),
        "spacing": Key(NUMBER, 0.2, "interparticle distance ℓ", "m", 0, exclusive_minimum=True),
        "thickness": Key(NUMBER, 1.0, "out-of-plane thickness h", "m", 0, exclusive_minimum=True),
        "damping_ratio": Key(NUMBER, 0.2, "damping ratio ζ = C_e/C_crit", "1", 0, 1.0),
        "base": Key(str, "none", "below the last of [[medium.layers]]: 'rigid' fixes the row under it (bedrock), "
                    "'none' lets the last layer extend without end", "", choices=("none", "rigid")),
        "layers": Key(dict, None, "soil layers from the surface down ([[medium.layers]])", kind="tables"),
    },
    "lattice": {
        "N": Key(int, 8, "near-field dimension (half-hexagon with 3N+1 interface particles)", "", 1, 200),
        "perturbation": Key(NUMBER, 0.0, "standard deviation σ of the interior particle perturbation", "ℓ",
                            0, 0.3),
        "seed": Key(int, 0, "random seed of the perturbation", "", 0),
        "match_N": Key(int, 0, "perturb only inside the lattice of this dimension (0 = N)", "", 0, 200),
    },
    "nonlinearity": {
        "enabled": Key(bool, False, "BKV friction and lock on (false = linear Kelvin-Voigt lattice)"),
        "geometry": Key(str, "nonlinear", "bond directions from current positions, or frozen", "",
                        choices=("nonlinear", "linear")),
        "radius": Key(int, 0, "BKV elements and nonlinear geometry only inside the near field of this dimension, "
                      "away from its interface (0 = N); outside it, linear Kelvin-Voigt with frozen geometry, "
                      "as in the far field", "", 0, 200),
        "friction_ratio": Key(NUMBER, 0.4, "critical friction force F_cr / load amplitude F̂", "1", 0,
                              exclusive_minimum=True),
        "lock": Key(str, "rigid", "lock rule: a rigid unilateral length constraint with an inelastic impact, or the "
                    "paper's finite lock spring K_l anchored where each lock begins", "", choices=("rigid", "spring")),
        "impact": Key(str, "projection", "rigid lock's inelastic impact: all locked elements held (the limit of "
                      "their sequence of one-sided impacts), or one-sided impulses that release the locks they open",
                      "", choices=("projection", "complementarity")),
        "lock_distance": Key(NUMBER, 0.9, "lock distance d_min / d0", "1", 0, 1.0, exclusive_minimum=True),
        "lock_stiffness_ratio": Key(NUMBER, 5.0, "lock spring K_l / K_e (lock = 'spring' only)", "1", 0, 1e3, exclusive_minimum=True),
        "bingham_damping_ratio": Key(NUMBER, 1.0, "Bingham dashpot C_f / C_e", "1", 0, 1e3),
        "hysteresis": Key(NUMBER, 1e-6, "relative offset of the stick-to-slip threshold after a switch", "1",
                          0, 1e-2),
        "weak_clusters": Key(list, [], "clusters of weak elements (array of tables)", kind="tables"),
    },
    # The keys of [load] and of each [[loads]] table (hexbem.loads: SHAPE_KEYS says which shape has which).
    "load": {
        "particle": Key(int, [0, 0], "loaded particle (m, n)", "", kind="pair"),
        "direction": Key(NUMBER, [0.0, 1.0], "load direction (x, z), z into the medium; normalised", "",
                         kind="pair"),
        "shape": Key(str, "sine", "time function F(t): single-sine pulse, Ricker wavelet, ramped harmonic, or a "
                     "time series from a file (hexbem.loads)", "", choices=lds.SHAPES),
        "amplitude": Key(NUMBER, 0.1e6, "amplitude A (sine, ricker, harmonic; a table's is its largest absolute "
                         "force). With several loads F̂, the scale of friction_ratio, is the largest amplitude", "N",
                         0, exclusive_minimum=True),
        "frequency": Key(NUMBER, 0.5, "angular frequency: Ω_F (sine), the peak Ω_p = 2π f_p (ricker) or Ω "
                         "(harmonic)", "ω0", 0, exclusive_minimum=True),
        "periods": Key(NUMBER, 1.0, "number of sine periods in the pulse (sine)", "", 0, 100,
                       exclusive_minimum=True),
        "delay": Key(NUMBER, None, "delay t0 of the Ricker peak (default 1.5/f_p = 3π/Ω_p, where F(0) = 1e-8 A; "
                     "at least 1.3252/f_p, F(0) = 1e-6 A: the wavelet is used for t >= 0 only) (ricker)", "1/ω0",
                     0, exclusive_minimum=True),
        "ramp_periods": Key(NUMBER, 2.0, "periods 2π/Ω of the sin² ramp-up, after which the harmonic load "
                            "continues at full amplitude to the end of the run (harmonic)", "", 0, 1e4),
        "file": Key(str, None, "time series of the load, relative to the case directory: CSV with two columns "
                    "time, force (one header line allowed) or netCDF with variables time and force; it starts "
                    "at t >= 0 with F = 0, and F = 0 after its last time, so it ends at F = 0 unless it covers "
                    "the run (table)", ""),
        "units": Key(str, "si", "units of the file: s and N, or dimensionless (1/ω0, M ω0² ℓ) (table)", "",
                     choices=("si", "dimensionless")),
        "interpolation": Key(str, "linear", "interpolation between the samples: linear, cubic spline "
                             "(not-a-knot) or PCHIP (table)", "", choices=lds.INTERPOLATIONS),
    },
    "time": {
        "end": Key(NUMBER, 100.0, "end of the simulation", "1/ω0", 0, 1e5, exclusive_minimum=True),
        "output_interval": Key(NUMBER, 0.1, "output sampling interval", "1/ω0", 0, exclusive_minimum=True),
    },
    "boundary": {
        "kind": Key(str, "bem", "far field through β(s) on Γ, or Γ of a big lattice held fixed", "",
                    choices=("bem", "fixed")),
        "fixed_N": Key(int, 45, "dimension of the big lattice used when kind = 'fixed'", "", 1, 400),
        "far_field": Key(str, "half-plane", "far field behind Γ when kind = 'bem': the half-plane, or the regular "
                         "lattice out to a fixed edge of dimension far_field_N", "", choices=("half-plane", "finite")),
        "far_field_N": Key(int, 24, "outer dimension of a finite far field (far_field = 'finite')", "", 2, 400),
        "ilt": Key(str, "dehoog", "inverse-Laplace method for the kernels", "", choices=("talbot", "dehoog")),
        "kernel": Key(str, "recursive", "far field in time: recursive damped modes (cost per step independent "
                      "of the history), or the sampled kernel with the history convolution", "",
                      choices=("recursive", "direct")),
        "kernel_tolerance": Key(NUMBER, 1e-8, "kernel accuracy relative to max|β̈|", "1", 0, 1e-2,
                                exclusive_minimum=True),
        "kernel_dt": Key(NUMBER, 0.05, "time step of the sampled kernel β̈(t)", "1/ω0", 0, 1.0,
                         exclusive_minimum=True),
        "stabilization": Key(NUMBER, 1.0, "rate α at which drift from the boundary constraint u_Γ + β*g = 0 "
                             "is fed back (0: none)", "ω0", 0, 10.0),
    },
    "solver": {
        "rtol": Key(NUMBER, 1e-8, "IDA relative tolerance (1e-8 closes the energy balance of the shipped cases to "
                    "<= 1e-6 of the input work)", "1", 0, 1e-2, exclusive_minimum=True),
        "atol": Key(NUMBER, 1e-12, "IDA absolute tolerance", "dimensionless", 0, 1e-3, exclusive_minimum=True),
        "max_events": Key(int, 100000, "refuse to continue past this many state events", "", 1),
        "linear_solver": Key(str, "auto", "how IDA's Newton iterations are solved: GMRES preconditioned by the "
                             "LU of the Jacobian reduced to the displacements (hexbem.linsolve), or SUNDIALS' "
                             "SuperLU_MT on the full Jacobian, both to the same tolerances; auto: reduced from 100 "
                             "free particles on (N >= 8), the faster there", "",
                             choices=("auto", "reduced", "superlu")),
        "energy_tolerance": Key(NUMBER, 1e-4, "warn when the energy-balance residual exceeds this fraction of the "
                                "input work", "1", 0, 1.0, exclusive_minimum=True),
    },
    "output": {
        "receivers": Key(int, None, "particles whose histories are written as receiver_displacement and "
                         "receiver_velocity, selectable by name, e.g. receiver = \"(8, 4)\" (default: the loaded "
                         "particle and (8, 4), or the particle (N, N/2) nearest to it in a smaller near field)", "",
                         kind="pairs"),
        "variables": Key(str, ["displacement", "velocity", "state", "energy"], "fields of every near-field "
                         "particle and element to write (the receivers, events and diagnostics are always written)", "",
                         choices=("displacement", "velocity", "state", "energy"), kind="list"),
    },
}

#: The keys of one ``[[medium.layers]]`` table; density, youngs_modulus and damping_ratio default to
#: ``[medium]``'s, and the top layer's define the units (hexbem.conventions §1).
LAYER_KEYS = {
    "rows": Key(int, None, "thickness of the layer in rows of the lattice (the last layer may omit it and then "
                "extends downwards without end)", "rows", 1),
    "density": Key(NUMBER, None, "mass density ρ of the layer (default: [medium] density)", "kg/m³", 0,
                   exclusive_minimum=True),
    "youngs_modulus": Key(NUMBER, None, "Young's modulus E of the layer (default: [medium] youngs_modulus)", "Pa", 0,
                          exclusive_minimum=True),
    "damping_ratio": Key(NUMBER, None, "damping ratio ζ of the layer, C_e over its own C_crit (default: [medium] "
                         "damping_ratio)", "1", 0, 1.0),
}

WEAK_CLUSTER_KEYS = {
    "factor": Key(NUMBER, 0.2, "scale of stiffness, damping and friction", "1", 0, 1.0, exclusive_minimum=True),
    "center": Key(NUMBER, None, "centre (x, z) of the cluster region", "ℓ", kind="pair"),
    "radius": Key(NUMBER, None, "radius of the cluster region", "ℓ", 0, exclusive_minimum=True),
    "elements": Key(int, None, "explicit elements [[m1, n1, m2, n2], …]", "", kind="quads"),
}
