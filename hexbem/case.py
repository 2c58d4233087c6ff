"""Case directories: ``case.toml`` read with :mod:`tomllib` into frozen dataclasses, strictly validated.

A case is a directory holding ``case.toml``. Its sections (every key is
optional and has the default shown in :func:`reference`):

- ``[medium]`` density (kg/m³), youngs_modulus (Pa), spacing ℓ (m), thickness h (m), damping_ratio ζ.
- ``[lattice]`` N, perturbation σ/ℓ, seed, match_N (perturb only inside that smaller lattice).
- ``[nonlinearity]`` enabled, geometry ("nonlinear" | "linear"), radius (the dimension of the region
  that holds BKV elements and nonlinear geometry, 0 = N), friction_ratio F_cr/F̂, lock ("rigid" |
  "spring", see :mod:`hexbem.rheology`), impact ("projection" | "complementarity", rigid lock only), lock_distance d_min/d0, lock_stiffness_ratio K_l/K_e (spring only), bingham_damping_ratio C_f/C_e, hysteresis, and
  ``[[nonlinearity.weak_clusters]]`` tables with factor and either center = [x, z] (ℓ) and radius (ℓ)
  or elements = [[m1, n1, m2, n2], …].
- ``[load]`` particle = [m, n], direction = [x, z] (z into the medium), shape, amplitude (N),
  frequency Ω_F (dimensionless), periods.
- ``[time]`` end and output_interval (dimensionless, units of 1/ω0).
- ``[boundary]`` kind ("bem" | "fixed"), fixed_N, far_field ("half-plane" | "finite"), far_field_N,
  ilt ("talbot" | "dehoog"), kernel ("direct" | "recursive"), kernel_tolerance, kernel_dt, stabilization.
- ``[solver]`` rtol, atol, max_events, energy_tolerance (the energy-balance residual that warns).
- ``[output]`` receivers = [[m, n], …], variables.

Every error names the file, the key and what is allowed; an unknown key gets the nearest valid
key suggested.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import geometry as geo
from .lattice import WeakCluster
from .units import Medium

CASE_FILE = "case.toml"


class CaseError(ValueError):
    """A case file that cannot be used; the message is one line naming the file and key."""


# --- the schema ------------------------------------------------------------------------------------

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
    "load": {
        "particle": Key(int, [0, 0], "loaded particle (m, n)", "", kind="pair"),
        "direction": Key(NUMBER, [0.0, 1.0], "load direction (x, z), z into the medium; normalised", "",
                         kind="pair"),
        "shape": Key(str, "sine", "pulse shape", "", choices=("sine",)),
        "amplitude": Key(NUMBER, 0.1e6, "pulse amplitude F̂", "N", 0, exclusive_minimum=True),
        "frequency": Key(NUMBER, 0.5, "pulse angular frequency Ω_F", "ω0", 0, exclusive_minimum=True),
        "periods": Key(NUMBER, 1.0, "number of sine periods in the pulse", "", 0, 100,
                       exclusive_minimum=True),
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
        "energy_tolerance": Key(NUMBER, 1e-4, "warn when the energy-balance residual exceeds this fraction of the "
                                "input work", "1", 0, 1.0, exclusive_minimum=True),
    },
    "output": {
        "receivers": Key(int, [[0, 0], [8, 4]], "particles whose histories are highlighted", "", kind="pairs"),
        "variables": Key(str, ["displacement", "velocity", "state", "energy"], "variables to write", "",
                         choices=("displacement", "velocity", "state", "energy"), kind="list"),
    },
}

WEAK_CLUSTER_KEYS = {
    "factor": Key(NUMBER, 0.2, "scale of stiffness, damping and friction", "1", 0, 1.0, exclusive_minimum=True),
    "center": Key(NUMBER, None, "centre (x, z) of the cluster region", "ℓ", kind="pair"),
    "radius": Key(NUMBER, None, "radius of the cluster region", "ℓ", 0, exclusive_minimum=True),
    "elements": Key(int, None, "explicit elements [[m1, n1, m2, n2], …]", "", kind="quads"),
}


# --- the typed case -------------------------------------------------------------------------------

@dataclass(frozen=True)
class LatticeSpec:
    N: int
    perturbation: float
    seed: int
    match_N: int


@dataclass(frozen=True)
class NonlinearitySpec:
    enabled: bool
    geometry: str
    radius: int
    lock: str
    impact: str
    friction_ratio: float
    lock_distance: float
    lock_stiffness_ratio: float
    bingham_damping_ratio: float
    hysteresis: float
    weak_clusters: tuple[WeakCluster, ...]


@dataclass(frozen=True)
class LoadSpec:
    particle: tuple[int, int]
    direction: tuple[float, float]
    shape: str
    amplitude: float
    frequency: float
    periods: float


@dataclass(frozen=True)
class TimeSpec:
    end: float
    output_interval: float


@dataclass(frozen=True)
class BoundarySpec:
    kind: str
    fixed_N: int
    far_field: str
    far_field_N: int
    ilt: str
    kernel: str
    kernel_tolerance: float
    kernel_dt: float
    stabilization: float = 1.0


@dataclass(frozen=True)
class SolverSpec:
    rtol: float
    atol: float
    max_events: int
    energy_tolerance: float = 1e-4


@dataclass(frozen=True)
class OutputSpec:
    receivers: tuple[tuple[int, int], ...]
    variables: tuple[str, ...]


@dataclass(frozen=True)
class Case:
    """A validated case. ``directory`` is where results and kernels are written."""

    directory: Path
    medium: Medium
    lattice: LatticeSpec
    nonlinearity: NonlinearitySpec
    load: LoadSpec
    time: TimeSpec
    boundary: BoundarySpec
    solver: SolverSpec
    output: OutputSpec
    raw: dict = field(repr=False, compare=False, default_factory=dict)

    @property
    def name(self) -> str:
        return self.directory.resolve().name

    @property
    def load_amplitude(self) -> float:
        """F̂ in dimensionless force units."""
        return self.medium.to_dimensionless(self.load.amplitude, "force")

    def build_lattice(self, N: int | None = None):
        """The near-field :class:`~hexbem.lattice.Lattice` of this case (or of dimension ``N``, same perturbation)."""
        from .lattice import build_lattice

        lat = self.lattice
        return build_lattice(N or lat.N, sigma=lat.perturbation, seed=lat.seed,
                             match_N=lat.match_N or lat.N,
                             weak_clusters=self.nonlinearity.weak_clusters if self.nonlinearity.enabled else ())

    def pulse(self):
        """The load as a dimensionless :class:`~hexbem.loads.Pulse`."""
        from .loads import Pulse

        return Pulse(amplitude=self.load_amplitude, frequency=self.load.frequency,
                     periods=self.load.periods, shape=self.load.shape)


# --- validation -----------------------------------------------------------------------------------

def _typename(t) -> str:
    if t == NUMBER:
        return "a number"
    return {int: "an integer", str: "a string", bool: "true or false", list: "an array of tables"}[t]


def _is(value, t) -> bool:
    if isinstance(value, bool) and t is not bool:
        return False
    return isinstance(value, t)


def _unknown(where: str, key: str, valid, what: str = "key") -> CaseError:
    near = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.5)
    hint = f"; did you mean '{near[0]}'?" if near else f"; valid {what}s: {', '.join(valid)}"
    return CaseError(f"{where}: unknown {what} '{key}'{hint}")


def _check_scalar(where: str, value, spec: Key):
    if not _is(value, spec.type):
        raise CaseError(f"{where} must be {_typename(spec.type)}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise CaseError(f"{where} must be finite, got {value!r}")
    if spec.choices is not None and value not in spec.choices:
        raise CaseError(f"{where} = {value!r} is not allowed; choose one of {', '.join(map(repr, spec.choices))}")
    low = spec.minimum is not None and (value <= spec.minimum if spec.exclusive_minimum else value < spec.minimum)
    high = spec.maximum is not None and value > spec.maximum
    if low or high:
        allowed = []
        if spec.minimum is not None:
            allowed.append(f"{'>' if spec.exclusive_minimum else '>='} {spec.minimum:g}")
        if spec.maximum is not None:
            allowed.append(f"<= {spec.maximum:g}")
        raise CaseError(f"{where} = {value!r} is out of range; it must be {' and '.join(allowed)}")
    return value


def _check_value(where: str, value, spec: Key):
    if spec.kind == "scalar":
        return _check_scalar(where, value, spec)
    if spec.kind in ("pair", "quad"):
        size = 2 if spec.kind == "pair" else 4
        if not isinstance(value, list) or len(value) != size:
            raise CaseError(f"{where} must be an array of {size} {'integers' if spec.type is int else 'numbers'}, "
                            f"got {value!r}")
        inner = Key(spec.type, None, spec.doc)
        return tuple(_check_scalar(f"{where}[{i}]", v, inner) for i, v in enumerate(value))
    if spec.kind in ("pairs", "quads"):
        if not isinstance(value, list):
            raise CaseError(f"{where} must be an array of arrays, got {value!r}")
        inner = Key(spec.type, None, spec.doc, kind="pair" if spec.kind == "pairs" else "quad")
        return tuple(_check_value(f"{where}[{i}]", v, inner) for i, v in enumerate(value))
    if spec.kind == "list":
        if not isinstance(value, list):
            raise CaseError(f"{where} must be an array, got {value!r}")
        inner = Key(spec.type, None, spec.doc, choices=spec.choices)
        return tuple(_check_scalar(f"{where}[{i}]", v, inner) for i, v in enumerate(value))
    if spec.kind == "tables":
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise CaseError(f"{where} must be an array of tables ([[...]] in TOML), got {value!r}")
        return value
    raise AssertionError(spec.kind)


def _section(origin: str, name: str, table, schema: dict[str, Key]) -> dict:
    where = f"{origin}: [{name}]"
    if not isinstance(table, dict):
        raise CaseError(f"{where} must be a table, got {table!r}")
    for key in table:
        if key not in schema:
            raise _unknown(where, key, schema)
    out = {}
    for key, spec in schema.items():
        if key in table:
            out[key] = _check_value(f"{where} {key}", table[key], spec)
        else:
            out[key] = spec.default if spec.kind == "scalar" or spec.default is None else \
                _check_value(f"{where} {key}", spec.default, spec)
    return out


def _weak_clusters(origin: str, tables) -> tuple[WeakCluster, ...]:
    clusters = []
    for i, table in enumerate(tables):
        name = f"nonlinearity.weak_clusters[{i}]"
        v = _section(origin, name, table, WEAK_CLUSTER_KEYS)
        try:
            clusters.append(WeakCluster(factor=float(v["factor"]),
                                        center=None if v["center"] is None else tuple(map(float, v["center"])),
                                        radius=None if v["radius"] is None else float(v["radius"]),
                                        elements=v["elements"]))
        except ValueError as exc:
            raise CaseError(f"{origin}: [{name}] {exc}") from None
    return tuple(clusters)


def parse_case(data: dict, directory: Path, origin: str | None = None) -> Case:
    """Validate a parsed TOML document ``data`` into a :class:`Case` (raising :class:`CaseError`)."""
    origin = origin or str(Path(directory) / CASE_FILE)
    for name in data:
        if name not in SCHEMA:
            raise _unknown(origin, name, SCHEMA, "section")
    v = {name: _section(origin, name, data.get(name, {}), schema) for name, schema in SCHEMA.items()}

    medium = Medium(**{k: float(x) for k, x in v["medium"].items()})
    lat = LatticeSpec(**v["lattice"])
    if lat.match_N > lat.N:
        raise CaseError(f"{origin}: [lattice] match_N = {lat.match_N} must be <= N = {lat.N} (0 means N)")
    nl = dict(v["nonlinearity"])
    nl["weak_clusters"] = _weak_clusters(origin, nl["weak_clusters"])
    for key in ("friction_ratio", "lock_distance", "lock_stiffness_ratio", "bingham_damping_ratio", "hysteresis"):
        nl[key] = float(nl[key])
    if nl["radius"] > lat.N:
        raise CaseError(f"{origin}: [nonlinearity] radius = {nl['radius']} must be <= N = {lat.N} (0 means N)")
    nonlinearity = NonlinearitySpec(**nl)
    ld = v["load"]
    m, n = ld["particle"]
    try:
        geo.check_particle(m, n, "particle")
    except ValueError as exc:
        raise CaseError(f"{origin}: [load] {exc}") from None
    if not geo.in_near_field([m, n], lat.N) or (m, n) in set(geo.interface(lat.N)):
        raise CaseError(f"{origin}: [load] particle = [{m}, {n}] is not a free particle of the N = {lat.N} "
                        f"near field (0 <= n < {lat.N}, |m| < 2N - n, m + n even)")
    dx, dz = map(float, ld["direction"])
    norm = math.hypot(dx, dz)
    if norm == 0:
        raise CaseError(f"{origin}: [load] direction = [0, 0] has no direction; give e.g. [0.0, 1.0]")
    load = LoadSpec(particle=(m, n), direction=(dx / norm, dz / norm), shape=ld["shape"],
                    amplitude=float(ld["amplitude"]), frequency=float(ld["frequency"]),
                    periods=float(ld["periods"]))
    time = TimeSpec(end=float(v["time"]["end"]), output_interval=float(v["time"]["output_interval"]))
    if time.output_interval > time.end:
        raise CaseError(f"{origin}: [time] output_interval = {time.output_interval:g} must not exceed "
                        f"end = {time.end:g}")
    bd = v["boundary"]
    boundary = BoundarySpec(kind=bd["kind"], fixed_N=bd["fixed_N"], far_field=bd["far_field"],
                            far_field_N=bd["far_field_N"], ilt=bd["ilt"], kernel=bd["kernel"],
                            kernel_tolerance=float(bd["kernel_tolerance"]), kernel_dt=float(bd["kernel_dt"]),
                            stabilization=float(bd["stabilization"]))
    if boundary.kind == "fixed" and boundary.fixed_N < lat.N:
        raise CaseError(f"{origin}: [boundary] fixed_N = {boundary.fixed_N} must be >= the near field's "
                        f"N = {lat.N}")
    if boundary.kind == "bem" and boundary.far_field == "finite" and boundary.far_field_N <= lat.N:
        raise CaseError(f"{origin}: [boundary] far_field_N = {boundary.far_field_N} must be > the near field's "
                        f"N = {lat.N}")
    sv = v["solver"]
    solver = SolverSpec(rtol=float(sv["rtol"]), atol=float(sv["atol"]), max_events=sv["max_events"],
                        energy_tolerance=float(sv["energy_tolerance"]))
    out = v["output"]
    for i, (m, n) in enumerate(out["receivers"]):
        try:
            geo.check_particle(m, n, "receiver")
        except ValueError as exc:
            raise CaseError(f"{origin}: [output] receivers[{i}]: {exc}") from None
        if not geo.in_near_field([m, n], lat.N):
            raise CaseError(f"{origin}: [output] receivers[{i}] = [{m}, {n}] is outside the N = {lat.N} "
                            f"near field (0 <= n <= N, |m| <= 2N - n)")
    output = OutputSpec(receivers=out["receivers"], variables=out["variables"])
    return Case(directory=Path(directory), medium=medium, lattice=lat, nonlinearity=nonlinearity, load=load,
                time=time, boundary=boundary, solver=solver, output=output, raw=data)


def load_case(path) -> Case:
    """Read and validate a case: ``path`` is a case directory or its ``case.toml``."""
    path = Path(path)
    file = path / CASE_FILE if path.is_dir() else path
    if not file.exists():
        what = "no case.toml in directory" if path.is_dir() else "no such case file or directory"
        raise CaseError(f"{path}: {what}")
    try:
        with open(file, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{file}: not valid TOML: {exc}") from None
    case = parse_case(data, file.parent, str(file))
    # Errors that need the built lattice (weak clusters at Γ, perturbations that invert a triangle).
    try:
        case.build_lattice()
    except (ValueError, KeyError) as exc:
        raise CaseError(f"{file}: [lattice]/[nonlinearity] {exc}") from None
    return case


def reference() -> str:
    """A Markdown table of every case-file key with its default, units and meaning (for the README)."""
    lines = ["| key | default | units | meaning |", "| --- | --- | --- | --- |"]
    for section, schema in list(SCHEMA.items()) + [("nonlinearity.weak_clusters", WEAK_CLUSTER_KEYS)]:
        for key, spec in schema.items():
            if spec.kind == "tables":
                continue
            allowed = f" One of {', '.join(map(repr, spec.choices))}." if spec.choices else ""
            default = "—" if spec.default is None else repr(spec.default).replace("'", '"').replace("|", "\\|")
            lines.append(f"| `{section}.{key}` | `{default}` | {spec.units} | {spec.doc}.{allowed} |")
    return "\n".join(lines)

