"""Case directories: ``case.toml`` read with :mod:`tomllib` into frozen dataclasses, strictly validated.

A case is a directory holding ``case.toml``. Its sections (every key is
optional and has the default shown in :func:`reference`):

- ``[medium]`` density (kg/m³), youngs_modulus (Pa), spacing ℓ (m), thickness h (m), damping_ratio ζ, base
  ("none" | "rigid"), and ``[[medium.layers]]`` tables from the surface down with rows (an integer ≥ 1; the
  last layer may omit it and extend without end), density, youngs_modulus and damping_ratio (defaults:
  ``[medium]``'s). The top layer defines the units; ``case.layering`` is the dimensionless
  :class:`~hexbem.layers.Layering` (None without layers: the homogeneous half-plane).
- ``[lattice]`` N, perturbation σ/ℓ, seed, match_N (perturb only inside that smaller lattice).
- ``[nonlinearity]`` enabled, geometry ("nonlinear" | "linear"), radius (the dimension of the region
  that holds BKV elements and nonlinear geometry, 0 = N), friction_ratio F_cr/F̂, lock ("rigid" |
  "spring", see :mod:`hexbem.rheology`), impact ("projection" | "complementarity", rigid lock only), lock_distance d_min/d0, lock_stiffness_ratio K_l/K_e (spring only), bingham_damping_ratio C_f/C_e, hysteresis, and
  ``[[nonlinearity.weak_clusters]]`` tables with factor and either center = [x, z] (ℓ) and radius (ℓ)
  or elements = [[m1, n1, m2, n2], …].
- ``[load]`` particle = [m, n], direction = [x, z] (z into the medium), shape ("sine" | "ricker" |
  "harmonic" | "table", :mod:`hexbem.loads`) and that shape's keys: amplitude (N), frequency
  (dimensionless angular: Ω_F, the Ricker's peak Ω_p = 2π f_p, or the harmonic's Ω), periods (sine),
  delay (ricker, 1/ω0), ramp_periods (harmonic), file, units ("si" | "dimensionless") and interpolation
  ("linear" | "cubic" | "pchip") (table). A key of another shape is an error.
- ``[[loads]]`` instead of ``[load]``: several loads, each a table with the keys of ``[load]``; the
  external force is their sum. ``case.load`` is the first; F̂ (``case.load_amplitude``, the scale of
  the friction force F_cr = friction_ratio · F̂) is the largest amplitude.
- ``[time]`` end and output_interval (dimensionless, units of 1/ω0).
- ``[boundary]`` kind ("bem" | "fixed"), fixed_N, far_field ("half-plane" | "finite"), far_field_N,
  ilt ("talbot" | "dehoog"), kernel ("direct" | "recursive"), kernel_tolerance, kernel_dt, stabilization.
- ``[solver]`` rtol, atol, max_events, energy_tolerance (the energy-balance residual that warns),
  linear_solver.
- ``[output]`` receivers = [[m, n], …], variables.

Every error names the file, the key and what is allowed; an unknown key gets the nearest valid
key suggested. The keys, their types, defaults and ranges are :data:`hexbem.caseschema.SCHEMA`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import geometry as geo
from . import loads as lds
from .lattice import WeakCluster
from .layers import Layer, Layering
from .caseschema import LAYER_KEYS, NUMBER, SCHEMA, WEAK_CLUSTER_KEYS, Key
from .units import Medium

CASE_FILE = "case.toml"


class CaseError(ValueError):
    """A case file that cannot be used; the message is one line naming the file and key."""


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
    """One load as the case file gives it (SI where the file is SI), and its dimensionless ``signal``.

    ``amplitude`` is in N for every shape (a table's is its max|F|); the keys another shape has are at
    their defaults. ``file`` is as written in the case (relative to the case directory).
    """

    particle: tuple[int, int]
    direction: tuple[float, float]
    shape: str
    amplitude: float
    frequency: float
    periods: float
    delay: float | None = None
    ramp_periods: float = 2.0
    file: str | None = None
    units: str = "si"
    interpolation: str = "linear"
    signal: lds.Signal | None = field(default=None, repr=False, compare=False)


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
    linear_solver: str = "auto"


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
    load_specs: tuple[LoadSpec, ...] = ()    # every load; ``load`` is the first
    layering: Layering | None = None         # the layered medium (None: the homogeneous half-plane)
    layers_si: tuple = ()                    # its layers as given: dicts of rows, density, youngs_modulus, damping_ratio
    raw: dict = field(repr=False, compare=False, default_factory=dict)
    text: str | None = field(repr=False, compare=False, default=None)

    @property
    def name(self) -> str:
        """The case's name: its directory's name."""
        return self.directory.resolve().name

    @classmethod
    def from_dict(cls, data: dict, directory=None, origin: str | None = None) -> "Case":
        """Validate a dictionary of sections as a case: :func:`hexbem.case.from_dict`."""
        return from_dict(data, directory, origin)

    def replace(self, changes: dict | None = None, /, **sections) -> "Case":
        """A new case with some keys changed, validated as strictly as a case file.

        ``changes`` maps dotted keys to values (``{"load.amplitude": 2.0e6, "time.end": 50.0}``; an array
        of tables is indexed, ``"loads.1.amplitude"``); keyword arguments replace whole sections
        (``time={"end": 50.0}``). The directory stays the same; values are in the case file's units.

        >>> import hexbem
        >>> case = hexbem.load_case(hexbem.shipped_case_path("linear-N8"))
        >>> case.replace({"load.amplitude": 2.0e6}).load.amplitude
        2000000.0
        >>> case.replace({"load.amplitud": 2.0e6})
        Traceback (most recent call last):
        hexbem.case.CaseError: linear-N8 (replaced): [load]: unknown key 'amplitud'; did you mean 'amplitude'?
        """
        from .tomltext import set_dotted

        changes = dict(changes or {})
        changes.update(sections)
        origin = f"{self.name} (replaced)"
        try:
            data = set_dotted(self.raw, changes)
        except KeyError as exc:
            raise CaseError(f"{origin}: {exc.args[0]}") from None
        return _checked(data, self.directory, origin)

    def to_toml(self) -> str:
        """The case as ``case.toml`` text: the file it was read from, or the TOML of its (changed) keys."""
        from .tomltext import dump_toml

        return self.text if self.text is not None else dump_toml(self.raw)

    def write(self, directory) -> Path:
        """Write the case as ``directory/case.toml`` (atomically) and return that path; the directory is
        created. A load table's file is not copied."""
        from .atomic import write_text

        return write_text(Path(directory) / CASE_FILE, self.to_toml())

    @property
    def load_amplitude(self) -> float:
        """F̂ in dimensionless force units: the load's amplitude, or the largest of several loads' (the scale
        of the friction force F_cr = friction_ratio · F̂)."""
        return self.medium.to_dimensionless(max(spec.amplitude for spec in self.load_specs or (self.load,)),
                                            "force")

    def _regular_lattice(self, N: int | None = None):
        from .lattice import build_lattice

        lat = self.lattice
        return build_lattice(N or lat.N, sigma=lat.perturbation, seed=lat.seed,
                             match_N=lat.match_N or lat.N,
                             weak_clusters=self.nonlinearity.weak_clusters if self.nonlinearity.enabled else ())

    def build_lattice(self, N: int | None = None):
        """The near-field :class:`~hexbem.lattice.Lattice` of this case (or of dimension ``N``, same perturbation);
        in a layered medium its triangles weighted by their layers (:func:`~hexbem.lattice.layered_near_field`)."""
        lat = self._regular_lattice(N)
        if self.layering is None:
            return lat
        from .lattice import layered_near_field

        return layered_near_field(lat, self.layering)

    def reference_lattice(self, N: int | None = None):
        """The lattice of dimension ``N`` (default ``boundary.fixed_N``) that ``boundary.kind = "fixed"`` runs:
        :meth:`build_lattice`'s, or in a layered medium :func:`~hexbem.lattice.build_layered_reference`'s."""
        lat = self._regular_lattice(N or self.boundary.fixed_N)
        if self.layering is None:
            return lat
        from .lattice import build_layered_reference

        return build_layered_reference(lat, self.layering)

    def loads(self) -> tuple[lds.Load, ...]:
        """The loads as dimensionless :class:`~hexbem.loads.Load` objects (particle, direction, signal).

        >>> case = from_dict({"lattice": {"N": 4}, "loads": [{"amplitude": 1e6}, {"particle": [2, 0],
        ...                   "shape": "ricker", "amplitude": 2e6}]})
        >>> [(ld.particle, ld.signal.shape) for ld in case.loads()]
        [((0, 0), 'sine'), ((2, 0), 'ricker')]
        >>> round(case.load_amplitude / case.medium.to_dimensionless(2e6, "force"), 12)    # F̂: the largest
        1.0
        """
        return tuple(lds.Load(particle=spec.particle, direction=spec.direction, signal=spec.signal)
                     for spec in self.load_specs or (self.load,))

    def pulse(self) -> lds.Signal:
        """The signal of the case's only load, dimensionless (a :class:`~hexbem.loads.Pulse` for a sine);
        a case with several loads raises :class:`CaseError` (use :meth:`loads`)."""
        loads = self.loads()
        if len(loads) != 1:
            raise CaseError(f"{self.name}: the case has {len(loads)} loads ([[loads]]); case.pulse() is the "
                            f"signal of a single load, use case.loads()")
        return loads[0].signal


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
        if name not in SCHEMA and name != LOADS:
            raise _unknown(origin, name, [*SCHEMA, LOADS], "section")
    v = {name: _section(origin, name, data.get(name, {}), schema) for name, schema in SCHEMA.items()}

    md = dict(v["medium"])
    layering, layers_si = _layering(origin, md.pop("layers"), md.pop("base"), md)
    if layers_si:
        md.update({k: layers_si[0][k] for k in ("density", "youngs_modulus", "damping_ratio")})
    medium = Medium(**{k: float(x) for k, x in md.items()})
    lat = LatticeSpec(**v["lattice"])
    if layering is not None and layering.rigid and lat.N >= layering.depth:
        raise CaseError(f"{origin}: [lattice] N = {lat.N} reaches the rigid base (row {layering.depth}, under "
                        f"{layering.depth} rows of [[medium.layers]]); Γ must lie above it: N <= {layering.depth - 1}")
    if lat.match_N > lat.N:
        raise CaseError(f"{origin}: [lattice] match_N = {lat.match_N} must be <= N = {lat.N} (0 means N)")
    nl = dict(v["nonlinearity"])
    nl["weak_clusters"] = _weak_clusters(origin, nl["weak_clusters"])
    for key in ("friction_ratio", "lock_distance", "lock_stiffness_ratio", "bingham_damping_ratio", "hysteresis"):
        nl[key] = float(nl[key])
    if nl["radius"] > lat.N:
        raise CaseError(f"{origin}: [nonlinearity] radius = {nl['radius']} must be <= N = {lat.N} (0 means N)")
    nonlinearity = NonlinearitySpec(**nl)
    time = TimeSpec(end=float(v["time"]["end"]), output_interval=float(v["time"]["output_interval"]))
    if time.output_interval > time.end:
        raise CaseError(f"{origin}: [time] output_interval = {time.output_interval:g} must not exceed "
                        f"end = {time.end:g}")
    load_specs = _loads(origin, data, v["load"], lat.N, medium, Path(directory), time.end)
    load = load_specs[0]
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
                        energy_tolerance=float(sv["energy_tolerance"]), linear_solver=sv["linear_solver"])
    out = v["output"]
    if out["receivers"] is None:
        out["receivers"] = default_receivers(lat.N, load.particle)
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
                time=time, boundary=boundary, solver=solver, output=output, load_specs=load_specs, raw=data,
                layering=layering, layers_si=layers_si)


def _layering(origin: str, tables, base: str, medium: dict):
    """``([[medium.layers]]`` as a dimensionless :class:`~hexbem.layers.Layering` (None without layers), the
    layers in SI as dicts)``; a layer's missing density, youngs_modulus and damping_ratio are ``medium``'s."""
    if tables is None:
        if base != "none":
            raise CaseError(f"{origin}: [medium] base = {base!r} needs [[medium.layers]] above it (without layers "
                            f"the medium is the homogeneous half-plane)")
        return None, ()
    if not tables:
        raise CaseError(f"{origin}: [medium] layers is empty; give at least one [[medium.layers]] table")
    si = []
    for i, table in enumerate(tables):
        v = _section(origin, f"medium.layers[{i}]", table, LAYER_KEYS)
        si.append({"rows": v["rows"], **{k: float(medium[k] if v[k] is None else v[k])
                                        for k in ("density", "youngs_modulus", "damping_ratio")}})
    for i, layer in enumerate(si[:-1]):
        if layer["rows"] is None:
            raise CaseError(f"{origin}: [medium.layers[{i}]] needs rows: only the last layer may omit it and "
                            f"extend without end")
    last = len(si) - 1
    if base == "rigid" and si[-1]["rows"] is None:
        raise CaseError(f"{origin}: [medium.layers[{last}]] needs rows: base = 'rigid' lies under the last layer")
    if base == "none" and si[-1]["rows"] is not None:
        raise CaseError(f"{origin}: [medium.layers[{last}]] rows = {si[-1]['rows']}: with base = 'none' the last "
                        f"layer extends without end, so omit its rows (or set [medium] base = 'rigid')")
    top = si[0]
    layers = tuple(Layer(rows=x["rows"], density=x["density"] / top["density"],
                         stiffness=x["youngs_modulus"] / top["youngs_modulus"], damping_ratio=x["damping_ratio"])
                   for x in si)
    return Layering(layers, base), tuple(si)


#: The top-level array of tables that replaces ``[load]`` with several loads.
LOADS = "loads"


def _loads(origin: str, data: dict, single: dict, N: int, medium: Medium, directory: Path,
           t_end: float) -> tuple[LoadSpec, ...]:
    """The case's loads: ``[load]`` (``single``, its keys checked with the defaults filled in) or ``[[loads]]``."""
    if LOADS not in data:
        return (_load_spec(origin, "load", data.get("load", {}), single, N, medium, directory, t_end),)
    if "load" in data:
        raise CaseError(f"{origin}: [load] and [[loads]] are mutually exclusive; give one [load] or several "
                        f"[[loads]] tables")
    tables = data[LOADS]
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise CaseError(f"{origin}: [[loads]] must be a non-empty array of tables ([[loads]] in TOML), "
                        f"got {tables!r}")
    specs = []
    for i, table in enumerate(tables):
        name = f"{LOADS}[{i}]"
        specs.append(_load_spec(origin, name, table, _section(origin, name, table, SCHEMA["load"]), N, medium,
                                directory, t_end))
    return tuple(specs)


def _load_spec(origin: str, name: str, given: dict, v: dict, N: int, medium: Medium, directory: Path,
               t_end: float) -> LoadSpec:
    """One load: ``given`` are the keys the file sets, ``v`` the same with the defaults filled in."""
    where = f"{origin}: [{name}]"
    shape = v["shape"]
    own = ("particle", "direction", "shape", *lds.SHAPE_KEYS[shape])
    foreign = [key for key in given if key not in own]
    if foreign:
        raise CaseError(f"{where} {foreign[0]} is not a key of shape = {shape!r}; its keys are "
                        f"{', '.join(own)}")
    m, n = v["particle"]
    try:
        geo.check_particle(m, n, "particle")
    except ValueError as exc:
        raise CaseError(f"{where} {exc}") from None
    if not geo.in_near_field([m, n], N) or (m, n) in set(geo.interface(N)):
        raise CaseError(f"{where} particle = [{m}, {n}] is not a free particle of the N = {N} "
                        f"near field (0 <= n < {N}, |m| < 2N - n, m + n even)")
    dx, dz = map(float, v["direction"])
    norm = math.hypot(dx, dz)
    if norm == 0:
        raise CaseError(f"{where} direction = [0, 0] has no direction; give e.g. [0.0, 1.0]")
    amplitude = medium.to_dimensionless(float(v["amplitude"]), "force")
    frequency = float(v["frequency"])
    if shape == "table" and v["file"] is None:
        raise CaseError(f"{where} file: shape = 'table' needs file = \"...\" (CSV time,force or netCDF), relative "
                        f"to the case directory")
    # The signals' own messages name their key (Ricker: delay); a table's name its samples, so add the file.
    prefix = f" file = {v['file']!r}:" if shape == "table" else ""
    try:
        if shape == "sine":
            signal = lds.Sine(amplitude, frequency, float(v["periods"]))
        elif shape == "ricker":
            signal = lds.Ricker(amplitude, frequency, None if v["delay"] is None else float(v["delay"]))
        elif shape == "harmonic":
            signal = lds.Harmonic(amplitude, frequency, float(v["ramp_periods"]))
        else:
            signal = _table(v, medium, directory, t_end)
    except ValueError as exc:
        raise CaseError(f"{where}{prefix} {exc}") from None
    return LoadSpec(particle=(m, n), direction=(dx / norm, dz / norm), shape=shape,
                    amplitude=medium.to_si(signal.amplitude, "force") if shape == "table" else float(v["amplitude"]),
                    frequency=frequency, periods=float(v["periods"]),
                    delay=getattr(signal, "delay", None), ramp_periods=float(v["ramp_periods"]), file=v["file"],
                    units=v["units"], interpolation=v["interpolation"], signal=signal)


def _table(v: dict, medium: Medium, directory: Path, t_end: float) -> lds.Table:
    """The ``table`` signal of a load's keys ``v``, read from its file and checked against the run [0, t_end]."""
    path = directory / v["file"]
    try:
        t, f = lds.read_table(path)
    except ValueError as exc:
        raise ValueError(f"{exc} ({path})") from None
    t, f = lds.check_samples(t, f, v["interpolation"])      # before scaling: messages in the file's units
    if v["units"] == "si":
        t, f = medium.to_dimensionless(t, "time"), medium.to_dimensionless(f, "force")
    table = lds.Table(t, f, interpolation=v["interpolation"], source=str(v["file"]))
    table.check_run(t_end)
    return table


def default_receivers(N: int, load_particle=(0, 0)) -> tuple[tuple[int, int], ...]:
    """The receivers of a case that names none: the loaded particle and the paper's (8, 4) (Figs. 9–12), or,
    in a near field too small to hold (8, 4), the particle (N, N/2) (m + n even) at the same bearing.

    >>> default_receivers(12)
    ((0, 0), (8, 4))
    >>> default_receivers(3)
    ((0, 0), (3, 1))
    """
    far = (8, 4)
    if not geo.in_near_field([far], N)[0]:
        n = N // 2
        far = (N - (N + n) % 2, n)
    load = tuple(int(x) for x in load_particle)
    return (load,) if far == load else (load, far)


def lattice_error(case: Case) -> str | None:
    """Why the case's lattice cannot be built (a weak cluster at Γ, a perturbation that inverts a triangle or
    shortens a bond too much), as one line, or None when it can."""
    try:
        case.build_lattice()
    except (ValueError, KeyError) as exc:
        return f"[lattice]/[nonlinearity] {exc.args[0] if isinstance(exc, KeyError) else exc}"
    return None


def _checked(data: dict, directory: Path, origin: str, text: str | None = None) -> Case:
    case = parse_case(data, directory, origin)
    error = lattice_error(case)   # errors that need the built lattice
    if error:
        raise CaseError(f"{origin}: {error}")
    return dataclasses.replace(case, text=text)


def from_dict(data: dict, directory=None, origin: str | None = None) -> Case:
    """Validate a case given as a dictionary of sections (as :func:`tomllib.load` gives), exactly as a case file.

    ``directory`` (default: the working directory) is where its results go and where a load table's
    file is looked for; ``origin`` names the case in error messages (default ``"<dict>"``).

    >>> case = from_dict({"lattice": {"N": 4}, "load": {"amplitude": 1.0e6}})
    >>> case.lattice.N, case.load.amplitude, case.output.receivers
    (4, 1000000.0, ((0, 0), (4, 2)))
    >>> from_dict({"lattice": {"seeds": 4}})
    Traceback (most recent call last):
    hexbem.case.CaseError: <dict>: [lattice]: unknown key 'seeds'; did you mean 'seed'?
    """
    if not isinstance(data, dict):
        raise CaseError(f"{origin or '<dict>'}: a case is a dict of sections, got {type(data).__name__}")
    directory = Path.cwd() if directory is None else Path(directory)
    return _checked(data, directory, origin or "<dict>")


def load_case(path) -> Case:
    """Read and validate a case: ``path`` is a case directory or its ``case.toml``.

    >>> import hexbem
    >>> case = load_case(hexbem.shipped_case_path("linear-N8"))
    >>> case.name, case.lattice.N, case.boundary.kind
    ('linear-N8', 8, 'bem')
    """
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
    return _checked(data, file.parent, str(file), text=file.read_text())


def reference() -> str:
    """A Markdown table of every case-file key with its default, units and meaning (for the README)."""
    lines = ["| key | default | units | meaning |", "| --- | --- | --- | --- |"]
    for section, schema in list(SCHEMA.items()) + [("medium.layers", LAYER_KEYS),
                                                   ("nonlinearity.weak_clusters", WEAK_CLUSTER_KEYS)]:
        for key, spec in schema.items():
            if spec.kind == "tables":
                continue
            allowed = f" One of {', '.join(map(repr, spec.choices))}." if spec.choices else ""
            default = "—" if spec.default is None else repr(spec.default).replace("'", '"').replace("|", "\\|")
            doc = spec.doc.replace("|", "\\|")   # a bar inside a cell would end it
            lines.append(f"| `{section}.{key}` | `{default}` | {spec.units} | {doc}.{allowed} |")
    lines.append(f"| `{LOADS}` | `—` |  | several loads instead of [load]: an array of tables [[{LOADS}]], each with "
                 f"the keys load.*; the external force is their sum. |")
    return "\n".join(lines)

