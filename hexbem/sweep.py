"""Sweep files: ``sweep.toml`` beside a case's ``case.toml``, read into the variants of that case.

A sweep varies case keys over lists or ranges and runs every variant (:mod:`hexbem.engine`)::

    [sweep]
    name = "seeds"                     # results go to CASE/sweeps/seeds/ (default: the file's stem)
    combine = "product"                # or "zip": the i-th values of every key together
    statistics_over = "lattice.seed"   # the key the statistics are taken over (default: lattice.seed)
    t_end = 50.0                       # optional: end every variant here (dimensionless), default time.end

    [vary]
    "load.amplitude" = [1.0e6, 2.0e6]
    "lattice.seed" = {start = 0, stop = 32}          # 0, 1, …, 31; also step = …

Every variant is an ordinary case: the base case with its varied keys replaced, validated as strictly
as a case file before anything runs (:meth:`hexbem.case.Case.replace`), with its own TOML text, so it
can be written out (:meth:`Variant.write`) and rerun with ``hexbem run`` to the same result. Errors
name the file and the key in one line.

>>> import tomllib
>>> spec = parse_sweep(tomllib.loads('[vary]\\n"lattice.seed" = {start = 0, stop = 3}\\n"load.amplitude" = [1e6, 2e6]'),
...                    "sweep.toml")
>>> spec.size, spec.keys
(6, ('lattice.seed', 'load.amplitude'))
>>> spec.combinations()[:2]
[{'lattice.seed': 0, 'load.amplitude': 1000000.0}, {'lattice.seed': 0, 'load.amplitude': 2000000.0}]
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .case import CASE_FILE, Case, CaseError, load_case
from .caseschema import SCHEMA

__all__ = ["SWEEP_FILE", "SweepSpec", "Variant", "parse_sweep", "load_sweep", "variants"]

SWEEP_FILE = "sweep.toml"

#: The keys of ``[sweep]``, with their types and defaults.
SWEEP_KEYS = {
    "name": (str, None),
    "combine": (str, "product"),
    "statistics_over": (str, "lattice.seed"),
    "t_end": ((int, float), None),
}
COMBINE = ("product", "zip")
RANGE_KEYS = ("start", "stop", "step")


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file: which case keys take which values, and how they combine."""

    name: str
    values: dict            # dotted case key -> tuple of values
    combine: str = "product"
    statistics_over: str = "lattice.seed"
    t_end: float | None = None
    origin: str = SWEEP_FILE

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.values)

    @property
    def size(self) -> int:
        """The number of variants."""
        lengths = [len(v) for v in self.values.values()]
        return math.prod(lengths) if self.combine == "product" else (lengths[0] if lengths else 1)

    def combinations(self) -> list[dict]:
        """The varied values of each variant, in order (the last key varies fastest in a product)."""
        keys, columns = self.keys, list(self.values.values())
        rows = itertools.product(*columns) if self.combine == "product" else zip(*columns)
        return [dict(zip(keys, row)) for row in rows]


def _where(origin, key=None) -> str:
    return f"{origin}: [vary] {key!r}" if key else f"{origin}: [sweep]"


def _values(origin: str, key: str, value) -> tuple:
    """The values of one varied key: a non-empty array, or a table {start, stop[, step]} of integers or numbers."""
    where = _where(origin, key)
    if isinstance(value, list):
        if not value:
            raise CaseError(f"{where} is an empty list; give at least one value")
        return tuple(value)
    if isinstance(value, dict):
        for k in value:
            if k not in RANGE_KEYS:
                raise CaseError(f"{where}: unknown range key '{k}'; a range is {{start = …, stop = …, step = …}}")
        if "stop" not in value:
            raise CaseError(f"{where}: a range needs stop (and optionally start = 0, step = 1)")
        start, stop, step = value.get("start", 0), value["stop"], value.get("step", 1)
        for name, v in (("start", start), ("stop", stop), ("step", step)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CaseError(f"{where}: range {name} must be a number, got {v!r}")
        if step <= 0:
            raise CaseError(f"{where}: range step must be > 0, got {step!r}")
        if all(isinstance(v, int) for v in (start, stop, step)):
            out = tuple(range(start, stop, step))
        else:
            n = math.ceil((stop - start) / step - 1e-9)
            out = tuple(float(start + k * step) for k in range(max(n, 0)))
        if not out:
            raise CaseError(f"{where}: the range start = {start}, stop = {stop} is empty (stop is excluded)")
        return out
    raise CaseError(f"{where} must be a list of values or a range {{start = …, stop = …}}, got {value!r}")


def _check_key(origin: str, key: str) -> None:
    """A varied key must be a case key ``section.key`` of the schema (or an indexed ``loads.<i>.<key>``)."""
    parts = key.split(".")
    if len(parts) == 3 and parts[0] == "loads" and parts[1].isdigit():
        parts = ["load", parts[2]]
    if len(parts) != 2 or parts[0] not in SCHEMA:
        sections = ", ".join(SCHEMA)
        raise CaseError(f"{_where(origin, key)} is not a case key 'section.key' (sections: {sections})")
    section, name = parts
    if name not in SCHEMA[section]:
        near = difflib.get_close_matches(name, list(SCHEMA[section]), n=1, cutoff=0.5)
        hint = f"; did you mean '{section}.{near[0]}'?" if near else f"; keys of [{section}]: {', '.join(SCHEMA[section])}"
        raise CaseError(f"{_where(origin, key)}: the case has no key '{name}' in [{section}]{hint}")


def parse_sweep(data: dict, origin: str = SWEEP_FILE, default_name: str = "sweep") -> SweepSpec:
    """Validate a parsed sweep file (raising :class:`~hexbem.case.CaseError` with one line)."""
    for section in data:
        if section not in ("sweep", "vary"):
            near = difflib.get_close_matches(section, ["sweep", "vary"], n=1, cutoff=0.5)
            raise CaseError(f"{origin}: unknown section '{section}'"
                            + (f"; did you mean '{near[0]}'?" if near else "; sections: sweep, vary"))
    head = data.get("sweep", {})
    if not isinstance(head, dict):
        raise CaseError(f"{origin}: [sweep] must be a table")
    for key, value in head.items():
        if key not in SWEEP_KEYS:
            near = difflib.get_close_matches(key, list(SWEEP_KEYS), n=1, cutoff=0.5)
            raise CaseError(f"{_where(origin)}: unknown key '{key}'"
                            + (f"; did you mean '{near[0]}'?" if near else f"; keys: {', '.join(SWEEP_KEYS)}"))
        kind = SWEEP_KEYS[key][0]
        if isinstance(value, bool) or not isinstance(value, kind):
            raise CaseError(f"{_where(origin)} {key} must be {'a string' if kind is str else 'a number'}, "
                            f"got {value!r}")
    opts = {k: head.get(k, default) for k, (_, default) in SWEEP_KEYS.items()}
    if opts["combine"] not in COMBINE:
        raise CaseError(f"{_where(origin)} combine = {opts['combine']!r} is not allowed; choose 'product' or 'zip'")
    if opts["t_end"] is not None and not opts["t_end"] > 0:
        raise CaseError(f"{_where(origin)} t_end must be > 0, got {opts['t_end']!r}")
    name = opts["name"] or default_name
    if not name or any(c in name for c in "/\\") or name.startswith("."):
        raise CaseError(f"{_where(origin)} name = {name!r} must be a plain directory name")
    vary = data.get("vary")
    if not isinstance(vary, dict) or not vary:
        raise CaseError(f"{origin}: [vary] is missing or empty; give at least one key, e.g. \"lattice.seed\" = "
                        "{start = 0, stop = 8}")
    values = {}
    for key, value in vary.items():
        _check_key(origin, key)
        values[key] = _values(origin, key, value)
    if opts["combine"] == "zip" and len({len(v) for v in values.values()}) > 1:
        lengths = ", ".join(f"{k}: {len(v)}" for k, v in values.items())
        raise CaseError(f"{_where(origin)} combine = 'zip' needs lists of equal length ({lengths})")
    _check_key(origin, opts["statistics_over"])
    return SweepSpec(name=name, values=values, combine=opts["combine"], statistics_over=opts["statistics_over"],
                     t_end=None if opts["t_end"] is None else float(opts["t_end"]), origin=origin)


def load_sweep(case_dir, file: str | None = None) -> tuple[Case, SweepSpec]:
    """The case of ``case_dir`` and its sweep file (default ``case_dir/sweep.toml``; ``file`` may name another)."""
    case = load_case(case_dir)
    path = Path(file) if file else case.directory / SWEEP_FILE
    if not path.is_file():
        raise CaseError(f"{path}: no such sweep file (a sweep is a {SWEEP_FILE} beside {CASE_FILE})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: not valid TOML: {exc}") from None
    return case, parse_sweep(data, str(path), default_name=path.stem)


def _label(values: dict) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in values.items())


@dataclass(frozen=True)
class Variant:
    """One run of a sweep: an ordinary case, the values that made it, and ``error``: why it cannot run (its
    realisation is refused, e.g. a perturbation that inverts a triangle), or None."""

    case: Case
    values: dict = field(default_factory=dict)
    t_end: float | None = None
    error: str | None = None

    @property
    def text(self) -> str:
        """The variant's ``case.toml`` text (what it is hashed by and what ``hexbem run`` would read)."""
        return self.case.to_toml()

    @property
    def end(self) -> float:
        return self.case.time.end if self.t_end is None else self.t_end

    @property
    def label(self) -> str:
        return _label(self.values) or "base case"

    def write(self, directory) -> Path:
        """Write the variant as ``directory/case.toml``; ``hexbem run directory`` reruns it (a load table's
        file is not copied: give an absolute ``load.file`` in the base case to move variants elsewhere)."""
        return self.case.write(directory)


def variants(case: Case, spec: SweepSpec) -> list[Variant]:
    """Every variant of ``case`` under ``spec``. A variant whose keys the schema refuses stops the sweep before
    anything runs (a one-line :class:`~hexbem.case.CaseError` naming the sweep file and the values); one whose
    realisation cannot be built (a seed whose perturbation inverts a triangle) is kept with its ``error``, to
    be recorded as failed while the others run."""
    from .case import lattice_error, parse_case
    from .tomltext import set_dotted

    out = []
    for values in spec.combinations():
        label = _label(values)
        try:
            changed = parse_case(set_dotted(case.raw, values), case.directory, origin=f"{spec.origin} ({label})")
        except (CaseError, KeyError) as exc:
            message = str(exc.args[0]) if isinstance(exc, KeyError) else str(exc)
            raise CaseError(f"{spec.origin}: the variant {label} is not a valid case: "
                            f"{message.split(': ', 1)[-1]}") from None
        out.append(Variant(changed, values, spec.t_end, lattice_error(changed)))
    return out


def variant_name(variant: Variant, code: str | None = None) -> str:
    """The file name of a variant's results: a hash of its case text, its end time and the code version."""
    from .codeversion import run_hash

    return run_hash(variant.text, variant.end, code)[:16]


def text_hash(text: str) -> str:
    """SHA-256 of a text (the sweep's own identity in its summary)."""
    return hashlib.sha256(text.encode()).hexdigest()
