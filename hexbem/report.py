"""``hexbem validate``: the validation report — the paper's evidence (Figs. 7–9, 11–14), reproduced and measured.

:func:`validate` runs the shipped cases and their variants (or reuses their up-to-date results),
computes every table number, draws every figure (:mod:`hexbem.figures`) and writes
``<out>/README.md`` with the PNGs beside it, all atomically.

Runs and reuse
--------------
A run is a shipped case (``cases/…``) or a *variant* of one: the shipped TOML with some keys
overridden, written to ``<out>/runs/<name>/case.toml`` so that ``hexbem run`` reproduces it.
Results go to ``<out>/runs/<name>.nc`` with the attribute ``validate_hash``, the SHA-256 of the case
file text, the hexbem version and :func:`code_version` (a hash of the package sources that
determine results). A later call reuses a results file whose hash matches and that was not
interrupted; anything else is recomputed. Laplace-domain and inverse-Laplace references are cached
the same way (``.npz``). The far fields of the ``bem`` runs (sampled kernels, modal fits) come from the
far-field store (:mod:`hexbem.cache`), shared by every case directory, so variants with the same far field
compute it once. The shipped cases are found wherever hexbem is installed (:mod:`hexbem.shipped`).

Modes
-----
- ``quick=True``: N = 4 against N = 6 (matched lattices, perturbed inside N = 4, a smaller weak
  cluster that fits), a fixed lattice N = 16 as the big-lattice reference, t ≤ 30, 40 frequencies.
  A few minutes on 2 cores.
- ``quick=False``: the shipped cases (``linear-N8``, ``nonlinear-N8-{1,2}MN``,
  ``nonlinear-N12-{1,2}MN``, t_end = 100) and fixed-lattice variants (fixed_N = 45 linear, 40
  nonlinear), 200 frequencies, and both pairs again with the N = 12 model's nonlinearity confined to
  the N = 8 region (``nonlinearity.radius = 8``). About 20 minutes on 2 cores.

The ``bem`` runs use the sampled kernel (``kernel = "direct"``), whose time step and accuracy the
convergence study sweeps; the linear case and the confined pairs are run again with the
recursive (modal) far field and compared with the direct runs (``Plan.recursive``).

When the half-plane kernel (:mod:`hexbem.kernel`) cannot be used, the ``bem`` runs use the finite far
field (``far_field = "finite"``) of the same dimension as the big fixed lattice, and the report says
so; when :mod:`hexbem.halfplane` is missing, the inverse-Laplace half-plane reference is left out and
the report says so.

Command line (also ``python -m hexbem.report``)::

    hexbem validate [--out validation/report] [--quick]
    python -m hexbem.report compare A.nc B.nc [--receivers 0,0 8,4] [--t-max T]   # B may be "ilt"
    python -m hexbem.report summary A.nc          # events by transition, energy-balance residual
    python -m hexbem.report laplace CASE [--N 8] [--receivers 0,0 8,4] [--omega 0.02 2 200]

The table builders are plain functions, for example

>>> c = event_counts(event_from=[0, 1, 0, 2], event_to=[1, 0, 2, 0], event_element=[3, 3, 5, 5])
>>> c["elements"], c["events"], c["stick_slip"], c["slip_stick"], c["into_lock"], c["lock_stick"]
(2, 4, 1, 1, 1, 1)
>>> round(relative_l2(np.array([1.0, 2.0]), np.array([1.0, 2.2])), 4)
0.0828
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

# SuperLU_MT's OpenMP workers spin-wait under contention (PRACTICE.md); set before any solver loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# One BLAS thread: the dense blocks are small and threads contend badly on a busy 2-core machine (effective only
# when this module is imported before numpy, as with ``python -m hexbem.report``; the CLI sets it too).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from . import __version__  # noqa: E402
from . import geometry as geo  # noqa: E402
from . import simulation as sim  # noqa: E402
from .case import CASE_FILE, CaseError, load_case  # noqa: E402
from .results import read_dataset, write_dataset  # noqa: E402
from .shipped import cases_root, shipped_case_path, shipped_cases  # noqa: E402,F401 (re-exported)
from .units import WAVE_SPEED_P  # noqa: E402
from .tomltext import dump_toml, merge  # noqa: E402
from .atomic import atomic_path, write_text  # noqa: E402

PACKAGE = Path(__file__).resolve().parent
ROOT = PACKAGE.parent

#: The paper's event counts for its own lattice (hexbem.conventions §6).
PAPER_EVENTS = {"elements": 18, "events": 50, "stick_slip": 6, "slip_stick": 6, "into_lock": 19, "lock_stick": 19}
PAPER_EVENTS_NOTE = ("The paper's lattice realisation (its random perturbation) and the position of its weak "
                     "cluster are unknown, and it leaves K_l and C_f open (hexbem.conventions §6), so these counts are "
                     "comparable in kind (which transitions occur, where, roughly how many), not equal in number.")
#: Signal speed (ℓ ω0) used for the windows "before the first edge reflection". The damped (Kelvin–Voigt,
#: ζ = 0.2) lattice is not strictly hyperbolic: an edge reflection arrives as a precursor well before the
#: mirror-image path at c_P = 0.612 predicts. Measured (N = 4 regular lattice in a fixed N = 16 lattice against
#: the half-plane by inverse Laplace, tight IDA tolerances): the difference at (4, 2) exceeds 1e-8, 1e-6 and 1e-4
#: of the receiver's maximum at path/t = 1.14, 0.99 and 0.84 ℓω0 (1.9, 1.6 and 1.4 c_P). 1.2 keeps the
#: contamination below about 1e-8 of the response.
REFLECTION_SPEED = 1.2
#: Targets of issue 6.
TARGETS = {"laplace": 1e-10, "linear": 1e-4, "nonlinear": 1e-3, "t_large": 100.0, "recursive": 1e-5}
#: Package files that never change results (excluded from :func:`code_version`).
NOT_RESULT_CODE = frozenset({"report.py", "figures.py", "plots.py", "cli.py", "__main__.py"})
#: Transition names used by :func:`event_counts`.
TRANSITIONS = (("stick_slip", "stick→slip"), ("slip_stick", "slip→stick"), ("into_lock", "→lock"),
               ("lock_stick", "lock→stick"), ("other", "other"))


# =====================================================================================================
# Table builders (pure)
# =====================================================================================================

def event_counts(event_from, event_to, event_element) -> dict:
    """Counts of an event log by transition: elements with events, all events, stick→slip (0→1),
    slip→stick (1→0), into lock (→2 from stick or slip), lock→stick (2→0) and any other (e.g. lock→slip).

    >>> event_counts([], [], [])["events"]
    0
    """
    f = np.asarray(event_from, dtype=int).reshape(-1)
    t = np.asarray(event_to, dtype=int).reshape(-1)
    e = np.asarray(event_element, dtype=int).reshape(-1)
    out = {
        "elements": int(len(np.unique(e))),
        "events": int(len(e)),
        "stick_slip": int(((f == 0) & (t == 1)).sum()),
        "slip_stick": int(((f == 1) & (t == 0)).sum()),
        "into_lock": int(((t == 2) & (f != 2)).sum()),
        "lock_stick": int(((f == 2) & (t == 0)).sum()),
    }
    out["other"] = out["events"] - sum(out[k] for k, _ in TRANSITIONS[:4])
    return out


def event_kinds(n_elements: int, event_element, event_to) -> np.ndarray:
    """Per element: 0 no events, 1 slip events only (it entered slip), 2 lock events only, 3 both.

    An element counts as "slip" if it ever switched into slip, "lock" if it ever switched into lock.

    >>> event_kinds(4, [1, 2, 2, 3], [1, 2, 1, 0]).tolist()
    [0, 1, 3, 0]
    """
    kinds = np.zeros(int(n_elements), dtype=np.int8)
    e = np.asarray(event_element, dtype=int).reshape(-1)
    t = np.asarray(event_to, dtype=int).reshape(-1)
    for code, state in ((1, 1), (2, 2)):
        hit = np.unique(e[t == state])
        kinds[hit] |= code
    return kinds


def events_beyond(ds, N_small: int) -> tuple[int, int]:
    """(events, elements) of a run on elements that touch or lie beyond Γ of a near field of dimension
    ``N_small``: where the smaller model is linear by construction (elements at Γ are Kelvin–Voigt).

    >>> from hexbem.results import make_dataset
    >>> ds = make_dataset(time=np.array([0.0]), time_scale=1.0, mn=np.array([[0, 0], [2, 0], [4, 0]]),
    ...                   bonds=np.array([[0, 1], [1, 2]]), displacement=np.zeros((1, 3, 2)),
    ...                   events={"time": [1.0, 2.0], "element": [0, 1], "from": [0, 0], "to": [2, 2]})
    >>> events_beyond(ds, 2)        # (4, 0) is on Γ of N = 2, so element 1 touches it
    (1, 1)
    """
    mn = np.stack([ds.m.values, ds.n.values], axis=1)
    gamma = {tuple(p) for p in geo.interface(N_small)}
    outside = ~geo.in_near_field(mn, N_small) | np.array([tuple(p) in gamma for p in mn.tolist()])
    el = np.stack([ds.element_i.values, ds.element_j.values], axis=1)
    bad = outside[el].any(axis=1)
    ev = np.asarray(ds.event_element.values, dtype=int)
    hit = bad[ev] if len(ev) else np.zeros(0, bool)
    return int(hit.sum()), int(len(np.unique(ev[hit])))


def validity_table(runs) -> list[str]:
    """Markdown lines of the table "what each run did physically": one row per ``(name, ds)`` of ``runs`` with
    the energy-balance residual (against the run's ``energy_tolerance``), the smallest signed-area ratio of a
    triangle and the smallest length ratio d/d0 of an element over the output times (where and when), the
    number of inverted triangles and the warnings the results file carries (:mod:`hexbem.diagnostics`).
    A file written before these attributes existed shows "—".

    >>> from hexbem.results import make_dataset
    >>> ds = make_dataset(time=np.array([0.0]), time_scale=1.0, mn=np.array([[0, 0]]), bonds=np.zeros((0, 2), int),
    ...                   displacement=np.zeros((1, 1, 2)), attrs={"energy_balance_residual": 1e-7})
    >>> validity_table([("old", ds)])[-1]
    '| old | 1.00e-07 | — | — | — | — | — |'
    """
    from . import diagnostics as diag

    lines = ["| run | energy-balance residual | tolerance | min area ratio (triangle, t) | "
             "min length ratio (element, t) | inverted triangles | warnings |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, ds in runs:
        a = ds.attrs
        residual = _fmt(float(a.get("energy_balance_residual", float("nan"))))
        tol = f"{float(a['energy_tolerance']):g}" if "energy_tolerance" in a else "—"
        area = length = "—"
        if "min_area_ratio" in a and "triangle_vertices" in ds:
            area = (f"{float(a['min_area_ratio']):.4g} ({diag.triangle_label(ds, int(a['min_area_triangle']))}; "
                    f"t = {float(a['min_area_time']):g})")
        if "min_length_ratio" in a:
            length = (f"{float(a['min_length_ratio']):.4g} ({diag.element_label(ds, int(a['min_length_element']))}; "
                      f"t = {float(a['min_length_time']):g})")
        inverted = str(int(a["inverted_triangles"])) if "inverted_triangles" in a else "—"
        warns = [label for key, label in (("energy_warning", "energy balance"),
                                          ("interpenetration_warning", "**interpenetration**")) if key in a]
        if "min_area_ratio" not in a:
            warn = "—"
        else:
            warn = ", ".join(warns) or "none"
        lines.append(f"| {name} | {residual} | {tol} | {area} | {length} | {inverted} | {warn} |")
    return lines


#: The paper's statement on the loaded particle's permanent displacement (Section 4.4).
PAPER_PERMANENT = "upwards, negative u_z in Fig. 11b"


def permanent_displacement_table(runs, spacing_m) -> list[str]:
    """Markdown lines of the table "permanent displacement of the loaded particle": one row per
    ``(name, N, amplitude_MN, ds, load_particle)`` of ``runs`` with the loaded particle's final u_x and u_z (in ℓ
    and in mm, with ``spacing_m`` = ℓ in m), the mean of u_z over the last 10 % of the run (a permanent offset
    keeps its sign there, an oscillation does not), its direction (z points into the medium: u_z < 0 is up)
    and whether it agrees with the paper (:data:`PAPER_PERMANENT`): "yes" when the final u_z and its last-10 %
    mean are both negative, "no" when both are non-negative, "unclear" when they differ in sign.

    >>> from hexbem.results import make_dataset
    >>> t = np.linspace(0.0, 10.0, 11)
    >>> u = np.stack([0.01 * t, -0.02 * t], axis=1)[:, None, :]
    >>> ds = make_dataset(time=t, time_scale=1.0, mn=np.array([[0, 0]]), bonds=np.zeros((0, 2), int), displacement=u)
    >>> permanent_displacement_table([("run", 8, 1.0, ds, (0, 0))], 0.2)[-1]
    '| run | 8 | 1 | +0.1 | +20 | -0.2 | -40 | -0.19 | -38 | up | upwards, negative u_z in Fig. 11b | yes |'
    """
    from .figures import tail_mean

    mm = float(spacing_m) * 1e3
    lines = ["| run | N | F̂ (MN) | final u_x (ℓ) | final u_x (mm) | final u_z (ℓ) | final u_z (mm) | "
             "mean u_z, last 10 % (ℓ) | mean u_z, last 10 % (mm) | direction | the paper | agrees |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, N, amp, ds, load in runs:
        u = receiver_series(ds, load)
        ux, uz = float(u[-1, 0]), float(u[-1, 1])
        mean = float(tail_mean(ds.time.values, u[:, 1]))
        way = "up" if uz < 0 else "down" if uz > 0 else "none"
        agrees = "yes" if uz < 0 and mean < 0 else "no" if uz >= 0 and mean >= 0 else \
            "unclear (final value and last-10 % mean differ in sign)"
        lines.append(f"| {name} | {N} | {amp:g} | {ux:+.3g} | {ux * mm:+.3g} | {uz:+.3g} | {uz * mm:+.3g} | "
                     f"{mean:+.3g} | {mean * mm:+.3g} | {way} | {PAPER_PERMANENT} | {agrees} |")
    return lines


def relative_l2(a, b) -> float:
    """‖a − b‖₂ / ‖b‖₂ over all entries (rows with a NaN in either are left out)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    keep = np.isfinite(a) & np.isfinite(b)
    den = np.linalg.norm(b[keep])
    return float(np.linalg.norm((a - b)[keep]) / den) if den > 0 else float("nan")


def max_relative_difference(a, b) -> float:
    """max|a − b| / max|b| (complex allowed), the Laplace-domain agreement measure.

    >>> round(max_relative_difference(np.array([1 + 1j, 2.001]), np.array([1 + 1j, 2.0])), 6)
    0.0005
    """
    a, b = np.asarray(a), np.asarray(b)
    den = float(np.abs(b).max())
    return float(np.abs(a - b).max() / den) if den > 0 else float("nan")


def reflection_time(source, receiver, fixed_N: int, margin: float = 0.05, speed: float = WAVE_SPEED_P) -> float:
    """Earliest arrival at ``receiver`` of a wave from ``source`` reflected once at the fixed edge Γ of a big
    lattice of dimension ``fixed_N``: the mirror-image path at ``speed`` (default the long-wave P speed
    c_P = sqrt(3/8), the undamped lattice's largest group velocity), less a ``margin`` — the logic of
    ``validation/nonreflection.py``. The report uses :data:`REFLECTION_SPEED` instead (see there).

    >>> round(reflection_time((0, 0), (0, 0), 16), 1)    # 2 · 16 · (√3/2) / (c_P · 1.05)
    43.1
    """
    xs, xr = geo.regular_position(np.array([source, receiver], dtype=float))
    corners = geo.regular_position(np.array([[-2 * fixed_N, 0], [-fixed_N, fixed_N], [fixed_N, fixed_N],
                                             [2 * fixed_N, 0]], dtype=float))
    best = np.inf
    for a, b in zip(corners[:-1], corners[1:]):
        d = (b - a) / np.linalg.norm(b - a)
        rel = xr - a
        mirror = a + 2 * (rel @ d) * d - rel
        best = min(best, float(np.linalg.norm(mirror - xs)))
    return best / (speed * (1 + margin))


def receiver_series(ds, receiver) -> np.ndarray:
    """Displacement history (len(time), 2) of particle ``receiver`` = (m, n) in a results Dataset."""
    m, n = receiver
    hit = np.flatnonzero((ds.m.values == m) & (ds.n.values == n))
    if len(hit) != 1:
        raise KeyError(f"particle {tuple(receiver)} is not in the results")
    return np.asarray(ds.displacement.values[:, hit[0], :], dtype=float)


def common_window(t_a, t_b, t_max=None):
    """Times common to two output grids (to 1e-9), optionally only t < ``t_max``; returns (t, ia, ib)."""
    ra, rb = np.round(np.asarray(t_a, float), 9), np.round(np.asarray(t_b, float), 9)
    t, ia, ib = np.intersect1d(ra, rb, return_indices=True)
    if t_max is not None:
        keep = t < t_max
        t, ia, ib = t[keep], ia[keep], ib[keep]
    return t, ia, ib


def compare_series(t_a, u_a, t_b, u_b, t_max=None) -> tuple[float, float]:
    """Relative L2 of history ``u_a`` against ``u_b`` (x and z together) on the common times (< t_max);
    returns (rel. L2, last common time)."""
    t, ia, ib = common_window(t_a, t_b, t_max)
    if len(t) == 0:
        return float("nan"), float("nan")
    return relative_l2(np.asarray(u_a)[ia], np.asarray(u_b)[ib]), float(t[-1])


def compare_runs(ds_a, ds_b, receivers, t_max=None) -> dict:
    """Relative L2 of run ``ds_a`` against ``ds_b`` per receiver (and ``"all"`` receivers together)."""
    out, A, B = {}, [], []
    for r in receivers:
        t, ia, ib = common_window(ds_a.time.values, ds_b.time.values,
                                  t_max[tuple(r)] if isinstance(t_max, dict) else t_max)
        a, b = receiver_series(ds_a, r)[ia], receiver_series(ds_b, r)[ib]
        out[tuple(r)] = (relative_l2(a, b), float(t[-1]) if len(t) else float("nan"))
        A.append(a)
        B.append(b)
    out["all"] = relative_l2(np.concatenate(A), np.concatenate(B)) if A else float("nan")
    return out


# =====================================================================================================
# Code version, hashes, TOML variants
# =====================================================================================================

def _imports(module: str) -> set[str]:
    """Names of the hexbem modules that ``hexbem/<module>.py`` imports (anywhere in the file)."""
    import ast

    path = PACKAGE / f"{module}.py"
    if not path.exists():
        return set()
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level == 1 or base == "hexbem" or base.startswith("hexbem."):
                base = base.removeprefix("hexbem").lstrip(".") if node.level == 0 else base
                if base:
                    out.add(base.split(".")[0])
                else:
                    out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("hexbem."))
    return {m for m in out if (PACKAGE / f"{m}.py").exists()}


#: The modules whose sources (with their hexbem imports) determine each kind of result.
RUN_CODE = ("simulation", "case")
LAPLACE_CODE = ("laplace", "case", "loads")
ILT_CODE = ("halfplane", "case", "loads")


def code_version(roots=RUN_CODE) -> str:
    """A hash of the package sources that determine a result: the modules ``roots`` and everything they
    import from hexbem, transitively (plus ``__init__``), except the report, figure and CLI modules; e.g.
    ``src-0123456789abcdef``. Time-domain runs use :data:`RUN_CODE` (the simulation and the case
    loader), so an edit to, say, the inverse-Laplace half-plane reference does not invalidate them.

    >>> "greens" in _closure(("laplace",)) and "solver" not in _closure(("laplace",))
    True
    """
    h = hashlib.sha256()
    for name in sorted(_closure(roots) | {"__init__"}):
        path = PACKAGE / f"{name}.py"
        if path.name in NOT_RESULT_CODE or not path.exists():
            continue
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return f"src-{h.hexdigest()[:16]}"


def _closure(roots) -> set[str]:
    seen, todo = set(), list(roots)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(_imports(m) - seen)
    return seen


def run_hash(case_text: str, t_end: float, code: str | None = None) -> str:
    """SHA-256 of a run: the case file text, the end time, the hexbem version and the code version."""
    payload = json.dumps({"case": case_text, "t_end": float(t_end), "hexbem": __version__,
                          "code": code or code_version()}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty", "--abbrev=12"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# =====================================================================================================
# The plan: which runs, sizes and sweeps
# =====================================================================================================

@dataclass
class Plan:
    """Sizes of a report. :func:`quick_plan` and :func:`full_plan` are the two shipped ones; tests build
    smaller ones."""

    mode: str
    t_end: float
    N_small: int
    N_large: int
    fixed_N: int                       # big fixed lattice of the linear comparison
    fixed_N_nonlinear: int             # big fixed lattice of the nonlinear comparison
    receivers: tuple
    n_omega: int
    omega: tuple = (0.02, 2.0)
    linear_case: str = "linear-N8"
    nonlinear_cases: dict = field(default_factory=lambda: {
        ("small", "1 MN"): "nonlinear-N8-1MN", ("small", "2 MN"): "nonlinear-N8-2MN",
        ("large", "1 MN"): "nonlinear-N12-1MN", ("large", "2 MN"): "nonlinear-N12-2MN"})
    #: overrides applied to every nonlinear run (e.g. a weak cluster that fits a small lattice)
    nonlinear_overrides: dict = field(default_factory=dict)
    #: overrides applied to every run (e.g. a coarser output interval in tests)
    common_overrides: dict = field(default_factory=dict)
    tolerances: tuple = ((1e-5, 1e-9), (1e-6, 1e-10), (1e-7, 1e-11), (1e-8, 1e-12), (1e-9, 1e-13))
    kernel_dts: tuple = (0.2, 0.1, 0.05, 0.025)
    #: boundary.stabilization values (0 = off: a table row, not on the log-scale figure)
    stabilizations: tuple = (0.0, 0.25, 1.0, 4.0)
    kernel_tolerances: tuple = (1e-5, 1e-8)
    ilt_tolerances: tuple = (1e-4, 1e-6, 1e-8, 1e-10)
    reference_tolerance: tuple = (1e-10, 1e-14)
    #: amplitudes at which N small vs N large is also run with the large model's BKV elements and nonlinear
    #: geometry confined to the small model's near field (nonlinearity.radius = N_small): the two are then the
    #: same system, and their difference is the boundary's alone. Without it the ring between the two Γ is
    #: nonlinear in the large model and linear (far field) in the small one.
    confined: tuple = ()
    convergence: bool = True
    far_field: str = "auto"            # "auto" (half-plane if usable, else finite), "half-plane", "finite"
    #: also run the linear case and the confined pairs with kernel = "recursive" (the modal far field)
    recursive: bool = True


def quick_plan() -> Plan:
    """N = 4 vs 6, fixed lattice 16, t = 30, 40 frequencies; a weak cluster that fits inside N = 4."""
    return Plan(mode="quick", t_end=30.0, N_small=4, N_large=6, fixed_N=16, fixed_N_nonlinear=16,
                receivers=((0, 0), (4, 2)), n_omega=40, confined=("1 MN",),
                nonlinear_overrides={"lattice": {"match_N": 4}, "nonlinearity": {"weak_clusters": [
                    {"center": [-1.0, 1.7], "radius": 0.9, "factor": 0.2}]}})


def full_plan() -> Plan:
    """The shipped cases: N = 8 vs 12, t = 100, fixed lattices 45 (linear) and 40 (nonlinear), 200 frequencies,
    and both pairs again with the N = 12 nonlinearity confined to N = 8 (direct and recursive far field)."""
    return Plan(mode="full", t_end=100.0, N_small=8, N_large=12, fixed_N=45, fixed_N_nonlinear=40,
                receivers=((0, 0), (8, 4)), n_omega=200, confined=("1 MN", "2 MN"))


@dataclass
class RunSpec:
    """One time-domain run: a shipped case (``source``) with ``overrides``; ``note`` says what it is for."""

    name: str
    source: str
    overrides: dict
    note: str = ""


# =====================================================================================================
# Running and reusing
# =====================================================================================================

@dataclass
class RunResult:
    name: str
    ds: object
    case: object
    case_dir: Path
    path: Path
    reused: bool
    wall: float
    spec: RunSpec
    same_as: str = ""

    @property
    def complete(self) -> bool:
        return bool(int(self.ds.attrs.get("complete", 0)))


def _bar(progress, **kw):
    from tqdm import tqdm

    return tqdm(disable=not progress, dynamic_ncols=True, **kw)


def _atomic_savez(path: Path, **arrays) -> Path:
    with atomic_path(path, ".npz") as tmp:
        np.savez(tmp, **arrays)
    return path


class Runner:
    """Runs or reuses :class:`RunSpec` runs in ``runs_dir``; counts what it simulated (``simulated``)."""

    def __init__(self, runs_dir: Path, cases_dir: Path, progress: bool = True, outer=None):
        self.runs_dir = Path(runs_dir)
        self.cases_dir = Path(cases_dir)
        self.progress = progress
        self.outer = outer
        self.code = code_version(RUN_CODE)
        self.commit = _git_commit()         # read when the runs start: the code they ran with
        self.simulated: list[str] = []
        self.by_hash: dict[str, RunResult] = {}
        self.results: dict[str, RunResult] = {}

    def say(self, text: str):
        if self.progress:
            from tqdm import tqdm

            tqdm.write(text)

    def source_data(self, source: str) -> tuple[dict, str, Path]:
        path = self.cases_dir / source / CASE_FILE
        if not path.exists():
            raise CaseError(f"{path}: shipped case not found (cases directory {self.cases_dir})")
        text = path.read_text()
        return tomllib.loads(text), text, path.parent

    def prepare(self, spec: RunSpec):
        """(case, case_dir, case_text, t_end) of a spec; variants are written to runs/<name>/case.toml."""
        data, text, directory = self.source_data(spec.source)
        merged = merge(data, spec.overrides)
        if merged != data:
            header = (f"Variant of cases/{spec.source}, written by hexbem validate.\n"
                      f"Overrides: {json.dumps(spec.overrides, ensure_ascii=False)}")
            text = dump_toml(merged, header)
            directory = self.runs_dir / spec.name
            target = directory / CASE_FILE
            if not target.exists() or target.read_text() != text:
                write_text(target, text)
        case = load_case(directory)
        return case, directory, text, case.time.end

    def run(self, spec: RunSpec) -> RunResult:
        case, directory, text, t_end = self.prepare(spec)
        key = run_hash(text, t_end, self.code)
        path = self.runs_dir / f"{spec.name}.nc"
        if key in self.by_hash:
            res = self.by_hash[key]
            out = RunResult(spec.name, res.ds, case, directory, res.path, True, res.wall, spec, same_as=res.name)
            self.results[spec.name] = out
            return out
        if path.exists():
            try:
                ds = read_dataset(path)
            except (OSError, ValueError):
                ds = None
            if ds is not None and ds.attrs.get("validate_hash") == key \
                    and not str(ds.attrs.get("status", "")).startswith("interrupted"):
                self.say(f"reused {path} (up to date)")
                res = RunResult(spec.name, ds, case, directory, path, True, float(ds.attrs.get("validate_wall_s", 0)),
                                spec)
                self.by_hash[key] = self.results[spec.name] = res
                return res
        bar = _bar(self.progress, total=t_end, desc=spec.name, unit="t", leave=False, position=1,
                   bar_format="{l_bar}{bar}| t = {n:.1f}/{total:g} [{elapsed}<{remaining}{postfix}]")

        def progress(t, n_events):
            bar.update(t - bar.n)
            bar.set_postfix_str(f"{n_events} events", refresh=False)

        start = time.perf_counter()
        # The far field (kernel or modal fit) comes from the far-field store (hexbem.cache), which every case
        # directory shares: the variants of a case with the same far field compute it once.
        try:
            ds, hist = sim.simulate(case, t_end=t_end, progress=progress)
        finally:
            bar.close()
        wall = time.perf_counter() - start
        self.simulated.append(spec.name)
        ds.attrs.update({"validate_hash": key, "validate_code_version": self.code, "validate_wall_s": wall,
                         "validate_run": spec.name})
        write_dataset(ds, path)
        if str(ds.attrs.get("status", "")).startswith("interrupted"):
            raise KeyboardInterrupt
        self.say(f"ran {spec.name}: {hist.message}, {hist.stats.get('events', 0)} events, {wall:.1f} s")
        res = RunResult(spec.name, ds, case, directory, path, False, wall, spec)
        self.by_hash[key] = self.results[spec.name] = res
        return res

    def cached(self, name: str, key_data: dict, compute, roots=RUN_CODE):
        """Arrays from ``runs/<name>.npz`` if its key matches ``key_data`` and the code version of the modules
        ``roots`` (and their imports), else ``compute()``."""
        key = hashlib.sha256(json.dumps({**key_data, "code": code_version(roots), "hexbem": __version__},
                                        sort_keys=True, default=str).encode()).hexdigest()
        path = self.runs_dir / f"{name}.npz"
        if path.exists():
            try:
                with np.load(path, allow_pickle=False) as z:
                    if str(z["_key"]) == key:
                        self.say(f"reused {path} (up to date)")
                        return {k: z[k] for k in z.files if k != "_key"}
            except (OSError, ValueError, KeyError):
                pass
        arrays = compute()
        _atomic_savez(path, _key=np.array(key), **arrays)
        return arrays


# =====================================================================================================
# References: Laplace domain and inverse Laplace
# =====================================================================================================

def laplace_comparison(case, N: int, receivers, omega, progress=None) -> dict:
    """F̃(iΩ), and ũ(iΩ) at ``receivers`` of the half-plane and of the linear BKV near field of dimension
    ``N`` with the boundary equation (44): arrays ``pulse`` (n,), ``half`` and ``bkv`` (n, R, 2)."""
    from . import laplace
    from .lattice import build_lattice

    s = 1j * np.asarray(omega, float)
    pulse = case.pulse()
    zeta = case.medium.damping_ratio
    lat = build_lattice(N)
    half = np.empty((len(s), len(receivers), 2), complex)
    bkv = np.empty_like(half)
    chunk = max(1, len(s) // 10)
    for k in range(0, len(s), chunk):
        sl = slice(k, k + chunk)
        half[sl] = laplace.halfplane_response(s[sl], case.load.particle, case.load.direction, pulse.laplace,
                                              receivers, zeta=zeta)
        bkv[sl] = laplace.bkv_response(s[sl], lat, case.load.particle, case.load.direction, pulse.laplace,
                                       receivers, zeta=zeta)
        if progress:
            progress(min(k + chunk, len(s)), len(s))
    return {"omega": np.asarray(omega, float), "pulse": pulse.laplace(s), "half": half, "bkv": bkv}


def laplace_errors(bkv, half, receivers, negligible: float = 1e-10) -> dict:
    """Per receiver, [x, z] :func:`max_relative_difference` of the BKV against the half-plane response (arrays
    (n, R, 2)); None for a component that is negligible (below ``negligible`` of the largest) in the reference,
    such as u_x under a vertical load on the symmetry axis, where the ratio would only compare rounding.

    >>> h = np.zeros((3, 1, 2), complex); h[:, 0, 1] = [1, 2, 3]
    >>> laplace_errors(h * (1 + 1e-13), h, [(0, 0)])[(0, 0)][0] is None
    True
    """
    bkv, half = np.asarray(bkv), np.asarray(half)
    top = float(np.abs(half).max()) or 1.0
    out = {}
    for i, r in enumerate(receivers):
        out[tuple(r)] = [None if float(np.abs(half[:, i, c]).max()) < negligible * top else
                         max_relative_difference(bkv[:, i, c], half[:, i, c]) for c in range(2)]
    return out


class Unavailable(RuntimeError):
    """A reference that this installation cannot compute; the message says why."""


def halfplane_reference(case, t, receivers, tol: float = 1e-10, progress=None) -> dict:
    """The half-plane's displacement at ``receivers`` for the case's load by inverse Laplace transform
    (:func:`hexbem.halfplane.time_response`, de Hoog), on the times ``t`` (t = 0 is set to rest): ``values``
    (len(t), R, 2) and ``error`` (its own estimate, max error / max|u|). Raises :class:`Unavailable`
    without the module."""
    try:
        from . import halfplane
    except ImportError as exc:
        raise Unavailable(f"hexbem.halfplane is not available ({exc})") from None
    fn = getattr(halfplane, "time_response", None)
    if fn is None:
        raise Unavailable("hexbem.halfplane has no time_response")
    t = np.asarray(t, float)
    pos = t > 0
    values = np.zeros((len(t), len(receivers), 2))
    kwargs = {"progress": progress} if progress else {}
    try:
        res = fn(case.load.particle, case.load.direction, case.pulse(), [tuple(r) for r in receivers], t[pos],
                 zeta=case.medium.damping_ratio, tol=tol, method="dehoog", **kwargs)
    except (TypeError, NotImplementedError) as exc:
        raise Unavailable(f"hexbem.halfplane.time_response could not be used: {exc}") from None
    values[pos] = np.asarray(res.values, float)
    params = getattr(res, "params", {}) or {}
    est = params.get("estimate")
    if est is None:
        err = np.asarray(getattr(res, "error", np.nan), float)
        scale = float(np.abs(values).max()) or 1.0
        est = float(np.max(err)) / scale if err.size else float("nan")
    return {"values": values, "error": np.asarray(float(est)),
            "reached": np.asarray(bool(params.get("reached", True)))}


def probe_half_plane(cases_dir: Path) -> tuple[bool, str]:
    """Whether a ``bem`` half-plane run works in this installation (a tiny N = 1 run to t = 0.3)."""
    data = tomllib.loads((Path(cases_dir) / "linear-N8" / CASE_FILE).read_text())
    data = merge(data, {"lattice": {"N": 1}, "time": {"end": 0.3, "output_interval": 0.1},
                        "output": {"receivers": [[0, 0]]}, "boundary": {"kind": "bem", "far_field": "half-plane"}})
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / CASE_FILE).write_text(dump_toml(data))
        try:
            case = load_case(tmp)
            sim.simulate(case)
        except sim.UnsupportedCase as exc:
            return False, str(exc)
        except Exception as exc:  # noqa: BLE001 - any failure means: do not rely on it
            return False, f"{type(exc).__name__}: {exc}"
    return True, ""


def kernel_error(result: RunResult) -> tuple[float | None, str]:
    """The far-field kernel's error estimate of a ``bem`` run (relative to max|β̈|) and how it was found."""
    case = result.case
    b = case.boundary
    if b.kind != "bem":
        return None, "no kernel (fixed lattice)"
    for key in ("kernel_error", "kernel_error_estimate"):
        if key in result.ds.attrs:
            return float(result.ds.attrs[key]), f"results attribute {key}"
    if b.far_field == "finite":
        return 0.0, f"exact modal kernel of the finite far field (N_F = {b.far_field_N}); rounding only"
    try:
        from .kernel import kernel_for_case

        kr = kernel_for_case(case, t_end=float(result.ds.time.values[-1]))
        return float(kr.error), "hexbem.kernel.kernel_for_case(case).error"
    except Exception as exc:  # noqa: BLE001
        return None, f"not available ({type(exc).__name__}: {exc})"


# =====================================================================================================
# The report
# =====================================================================================================

def _fmt(x, digits=2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.{digits}e}"


def _ok(x, target) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return "yes" if x <= target else "**no**"


def _rel(path: Path) -> str:
    try:
        return os.path.relpath(path)
    except ValueError:
        return str(path)


def _rec(r) -> str:
    return f"({r[0]},{r[1]})"


class Report:
    """Collects sections, figures, numbers and notes while :func:`validate` runs, then writes Markdown."""

    def __init__(self, out: Path, plan: Plan):
        self.out = out
        self.plan = plan
        self.sections: list[str] = []
        self.missing: list[str] = []
        self.headline: list[tuple] = []   # (quantity, value, target, command[, why a miss is expected])
        self.figures: list[str] = []

    def figure(self, plot, name: str) -> str:
        from .plots import save_figure

        save_figure(plot.figure, self.out / name)
        self.figures.append(name)
        return f"![{name}]({name})\n\n{plot.caption}\n"

    def add(self, text: str):
        self.sections.append(text.rstrip() + "\n")


def _spec(name, source, overrides, note) -> RunSpec:
    return RunSpec(name=name, source=source, overrides=overrides, note=note)


def _deep(*dicts) -> dict:
    out: dict = {}
    for d in dicts:
        for section, keys in (d or {}).items():
            out.setdefault(section, {}).update(keys)
    return out


def _boundary_overrides(far_field: str, far_field_N: int) -> dict:
    # The report's bem runs use the sampled kernel (kernel = "direct"): its convergence study sweeps the
    # kernel's time step and inverse-Laplace accuracy, which only that representation has.
    if far_field == "finite":
        return {"boundary": {"kind": "bem", "far_field": "finite", "far_field_N": far_field_N, "kernel": "direct"}}
    return {"boundary": {"kind": "bem", "far_field": "half-plane", "kernel": "direct"}}


def _size_overrides(plan: Plan, source_data: dict, N: int, t_end: float) -> dict:
    o = {"output": {"receivers": [list(r) for r in plan.receivers]}, "time": {"end": float(t_end)}}
    if source_data.get("lattice", {}).get("N", 8) != N:
        o["lattice"] = {"N": N}
    return _deep(plan.common_overrides, o)


def _minimal(overrides: dict, data: dict) -> dict:
    """Drop overrides that equal the source's values, so that an unchanged shipped case is used as is."""
    from .case import SCHEMA

    out = {}
    for section, keys in overrides.items():
        base = data.get(section, {})
        schema = SCHEMA.get(section, {})

        def current(k):
            if k in base:
                return base[k]
            return schema[k].default if k in schema else object()

        kept = {k: v for k, v in keys.items() if current(k) != v}
        if kept:
            out[section] = kept
    return out


def _defaults():
    from .case import SCHEMA

    return {"rtol": SCHEMA["solver"]["rtol"].default, "atol": SCHEMA["solver"]["atol"].default,
            "kernel_dt": SCHEMA["boundary"]["kernel_dt"].default,
            "kernel_tolerance": SCHEMA["boundary"]["kernel_tolerance"].default,
            "stabilization": SCHEMA["boundary"]["stabilization"].default}


def _recommend(values, errors, threshold, loosest="max"):
    """The loosest value whose error, and that of every tighter value, is ≤ threshold (None if none)."""
    pairs = sorted(zip(values, errors), key=lambda p: p[0], reverse=(loosest == "min"))
    best = None
    for v, e in pairs:          # from tightest to loosest
        if e is not None and math.isfinite(e) and e <= threshold:
            best = v
        else:
            break
    return best


def validate(out="validation/report", quick: bool = False, progress: bool = True, *, plan: Plan | None = None,
             cases_dir=None, runs_dir=None) -> Path:
    """Run (or reuse) everything, write ``<out>/README.md`` and its figures; returns the README path.

    ``plan`` overrides the sizes (:func:`quick_plan` / :func:`full_plan` by default), ``cases_dir`` the
    shipped cases (default :func:`hexbem.shipped.cases_root`: the installed package data, or the checkout's
    ``cases/``; so it runs from any directory), ``runs_dir`` the results cache (default ``<out>/runs``).
    """
    from . import figures as F

    wall0 = time.perf_counter()
    plan = plan or (quick_plan() if quick else full_plan())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases_dir = Path(cases_dir) if cases_dir else cases_root()
    runs_dir = Path(runs_dir) if runs_dir else out / "runs"
    rep = Report(out, plan)
    outer = _bar(progress, total=7, desc="hexbem validate", unit="stage", position=0)
    runner = Runner(runs_dir, cases_dir, progress=progress, outer=outer)
    quick_flag = " --quick" if plan.mode == "quick" else ""
    cmd_validate = f"hexbem validate --out {_rel(out)}{quick_flag}"

    def stage(name):
        outer.set_description_str(f"hexbem validate: {name}")
        outer.update(1)

    try:
        # ---- far field --------------------------------------------------------------------------
        stage("far field")
        if plan.far_field == "auto":
            ok, why = probe_half_plane(cases_dir)
            far_field = "half-plane" if ok else "finite"
            if not ok:
                rep.missing.append(f"The half-plane far-field kernel is not usable here ({why}). Every `bem` run "
                                   f"uses the finite far field instead (`far_field = \"finite\"`: the regular "
                                   f"lattice out to a fixed edge, exact modal kernel) of the same dimension as the "
                                   f"big fixed lattice it is compared with, so the bem-against-fixed comparisons "
                                   f"compare identical systems over the whole run and test the time-domain "
                                   f"boundary coupling (Eqs. 44–46), not the half-plane kernel. Rerun "
                                   f"`{cmd_validate}` once `hexbem.kernel` lands.")
        else:
            far_field = plan.far_field
        lin_data, _, _ = runner.source_data(plan.linear_case)
        defaults = _defaults()

        # ---- Laplace domain (Figs. 7-8) ----------------------------------------------------------
        stage("Laplace domain")
        lin_case = load_case(cases_dir / plan.linear_case)
        omega = np.linspace(plan.omega[0], plan.omega[1], plan.n_omega)
        lrec = [tuple(r) for r in plan.receivers]
        bar = _bar(progress, total=plan.n_omega, desc="Laplace domain", unit="Ω", leave=False, position=1)

        def lprog(done, total):
            bar.update(done - bar.n)

        try:
            lap = runner.cached(f"laplace-N{plan.N_small}", {"N": plan.N_small, "receivers": lrec,
                                                             "omega": omega.tolist(), "case": lin_case.raw},
                                lambda: laplace_comparison(lin_case, plan.N_small, lrec, omega, lprog),
                                roots=LAPLACE_CODE)
        finally:
            bar.close()
        med = lin_case.medium
        lap_err = laplace_errors(lap["bkv"], lap["half"], lrec)
        lap_cmd = (f"python -m hexbem.report laplace {_rel(cases_dir / plan.linear_case)} --N {plan.N_small} "
                   f"--receivers {' '.join(f'{m},{n}' for m, n in lrec)} --omega {plan.omega[0]:g} "
                   f"{plan.omega[1]:g} {plan.n_omega}")
        fig7 = rep.figure(F.fig7_laplace(omega, lap["pulse"], lap["half"][:, 0, 1], lap["bkv"][:, 0, 1],
                                         receiver=lrec[0], medium=med, N=plan.N_small), "fig07-laplace-origin.png")
        fig8 = rep.figure(F.fig8_laplace(omega, lap["half"][:, 1], lap["bkv"][:, 1], receiver=lrec[1], medium=med,
                                         N=plan.N_small), "fig08-laplace-receiver.png")
        lap_worst = max(e for v in lap_err.values() for e in v if e is not None)
        rep.headline.append(("Laplace domain: max relative difference BKV vs half-plane", lap_worst,
                             TARGETS["laplace"], lap_cmd))

        # ---- linear time domain (Fig. 9) --------------------------------------------------------
        stage("linear time domain")
        t_end = plan.t_end
        lin_base = _size_overrides(plan, lin_data, plan.N_small, t_end)
        bem_lin = _minimal(_deep(lin_base, _boundary_overrides(far_field, plan.fixed_N)), lin_data)
        same_system = far_field == "finite"
        t_refl = {r: reflection_time(lin_case.load.particle, r, plan.fixed_N, 0.0, REFLECTION_SPEED) for r in lrec}
        # Against the half-plane the big lattice is only compared up to its first reflection; a few time units
        # past it show the reflection's arrival in Fig. 9 without paying for the rest of the window.
        t_fixed = t_end if same_system else min(t_end, math.ceil(max(t_refl.values())) + 5.0)
        fixed_lin = _minimal(_deep(_size_overrides(plan, lin_data, plan.N_small, t_fixed),
                                   {"boundary": {"kind": "fixed", "fixed_N": plan.fixed_N}}), lin_data)
        r_bem = runner.run(_spec("linear-bem", plan.linear_case, bem_lin, "linear BKV lattice with the boundary"))
        r_fix = runner.run(_spec(f"linear-fixed{plan.fixed_N}", plan.linear_case, fixed_lin,
                                 f"big fixed lattice N = {plan.fixed_N}"))
        ilt = None
        ilt_tol = min(plan.ilt_tolerances) if plan.ilt_tolerances else 1e-10
        ibar = _bar(progress, desc="half-plane by inverse Laplace", unit="node", leave=False, position=1)

        def iprog(done, total):
            ibar.total = total
            ibar.update(done - ibar.n)

        try:
            ilt = runner.cached(f"ilt-linear-N{plan.N_small}",
                                {"t": r_bem.ds.time.values.tolist(), "receivers": lrec, "tol": ilt_tol,
                                 "case": r_bem.case.raw},
                                lambda: halfplane_reference(r_bem.case, r_bem.ds.time.values, lrec, tol=ilt_tol,
                                                            progress=iprog), roots=ILT_CODE)
        except Unavailable as exc:
            rep.missing.append(f"Fig. 9 and the errors table have no inverse-Laplace half-plane reference: {exc}. "
                               f"The linear time-domain check is then BKV against the big fixed lattice only.")
        except Exception as exc:  # noqa: BLE001
            rep.missing.append(f"The inverse-Laplace half-plane reference failed ({type(exc).__name__}: {exc}).")
        finally:
            ibar.close()
        lin_rows = []
        cmp_cmd = "python -m hexbem.report compare"
        win = None if same_system else t_refl
        c_fix = compare_runs(r_bem.ds, r_fix.ds, lrec, win)
        for r in lrec:
            e, tl = c_fix[r]
            lin_rows.append((f"BKV (bem{', finite far field' if same_system else ''}) vs fixed N = {plan.fixed_N}",
                             _rec(r), e, TARGETS["linear"], f"[0, {tl:.1f}]" +
                             (" (identical systems)" if same_system else " (before the first edge reflection)"),
                             f"`{cmp_cmd} {_rel(r_bem.path)} {_rel(r_fix.path)} --receivers {r[0]},{r[1]}"
                             + ("" if same_system else f" --t-max {t_refl[r]:.2f}") + "`"))
        curves = {}
        lin_l2_ilt = None
        if ilt is not None:
            curves["half-plane (inverse Laplace)"] = (r_bem.ds.time.values, ilt["values"][:, 1])
            A = [receiver_series(r_bem.ds, r) for r in lrec]
            errs = []
            half = far_field == "half-plane"
            for i, r in enumerate(lrec):
                e, tl = compare_series(r_bem.ds.time.values, A[i], r_bem.ds.time.values, ilt["values"][:, i],
                                       None if half else t_refl[r])
                errs.append(e)
                lin_rows.append((f"BKV (bem{'' if half else ', finite far field'}) vs half-plane (inverse Laplace)",
                                 _rec(r), e, TARGETS["linear"],
                                 f"[0, {tl:.1f}]" + ("" if half else " (before the far field's edge reflection)"),
                                 f"`{cmp_cmd} {_rel(r_bem.path)} ilt --receivers {r[0]},{r[1]}"
                                 + ("" if half else f" --t-max {t_refl[r]:.2f}") + "`"))
                ef, tl = compare_series(r_fix.ds.time.values, receiver_series(r_fix.ds, r), r_bem.ds.time.values,
                                        ilt["values"][:, i], t_refl[r])
                lin_rows.append((f"fixed N = {plan.fixed_N} vs half-plane (inverse Laplace), check of the references",
                                 _rec(r), ef, TARGETS["linear"], f"[0, {tl:.1f}] (before the first edge reflection)",
                                 f"`{cmp_cmd} {_rel(r_fix.path)} ilt --receivers {r[0]},{r[1]} "
                                 f"--t-max {t_refl[r]:.2f}`"))
            lin_l2_ilt = max(errs)
            lin_rows.append(("half-plane by inverse Laplace: its own error estimate (max error / max|u|)"
                             + ("" if bool(ilt.get("reached", True)) else ", tolerance **not reached**"),
                             "all", float(ilt["error"]), TARGETS["linear"], f"[0, {r_bem.ds.time.values[-1]:.1f}]",
                             f"`{cmp_cmd} {_rel(r_bem.path)} ilt` (tol {ilt_tol:g})"))
        rec_worst = []
        if plan.recursive:
            # The recursive (modal) far field against the direct one, and against the half-plane.
            o = _minimal(_deep(lin_base, _boundary_overrides(far_field, plan.fixed_N),
                               {"boundary": {"kernel": "recursive"}}), lin_data)
            r_rec = runner.run(_spec("linear-bem-recursive", plan.linear_case, o,
                                     "linear BKV lattice, recursive (modal) far field"))
            c_rd = compare_runs(r_rec.ds, r_bem.ds, lrec)
            for i, r in enumerate(lrec):
                lin_rows.append(("BKV recursive (modal far field) vs BKV direct", _rec(r), c_rd[r][0],
                                 TARGETS["recursive"], f"[0, {c_rd[r][1]:.1f}]",
                                 f"`{cmp_cmd} {_rel(r_rec.path)} {_rel(r_bem.path)} --receivers {r[0]},{r[1]}`"))
                rec_worst.append(c_rd[r][0])
                if ilt is not None and far_field == "half-plane":
                    e, tl = compare_series(r_rec.ds.time.values, receiver_series(r_rec.ds, r), r_bem.ds.time.values,
                                           ilt["values"][:, i], None)
                    lin_rows.append(("BKV recursive vs half-plane (inverse Laplace)", _rec(r), e, TARGETS["linear"],
                                     f"[0, {tl:.1f}]", f"`{cmp_cmd} {_rel(r_rec.path)} ilt --receivers {r[0]},{r[1]}`"))
            rep.headline.append(("Recursive vs direct far field: rel. L2, linear case", max(rec_worst),
                                 TARGETS["recursive"], f"{cmp_cmd} {_rel(r_rec.path)} {_rel(r_bem.path)}"))
        curves[f"BKV lattice on IDA (bem, N = {plan.N_small})"] = (r_bem.ds.time.values,
                                                                    receiver_series(r_bem.ds, lrec[1]))
        curves[f"fixed lattice N = {plan.fixed_N}"] = (r_fix.ds.time.values, receiver_series(r_fix.ds, lrec[1]))
        ref_label = next(iter(curves))
        fixed_label, bem_label = list(curves)[-1], list(curves)[-2]
        if ilt is not None:   # against the half-plane: the fixed lattice (and a finite far field) until reflection
            fig9_windows = {fixed_label: t_refl[lrec[1]], bem_label: None if far_field == "half-plane"
                            else t_refl[lrec[1]]}
        else:                 # against the bem run: the fixed lattice is the same system with a finite far field
            fig9_windows = {fixed_label: None if same_system else t_refl[lrec[1]]}
        fig9 = rep.figure(F.fig9_time(r_bem.ds.time.values, curves, reference=ref_label, receiver=lrec[1],
                                      medium=med, t_reflect=t_refl[lrec[1]], windows=fig9_windows),
                          "fig09-time-linear.png")
        lin_fix_worst = max(c_fix[r][0] for r in lrec)
        if lin_l2_ilt is not None:
            rep.headline.append(("Linear time domain: rel. L2, BKV vs half-plane (inverse Laplace)"
                                 + ("" if far_field == "half-plane" else
                                    ", finite far field, before its edge reflection"), lin_l2_ilt,
                                 TARGETS["linear"], f"{cmp_cmd} {_rel(r_bem.path)} ilt"))
        rep.headline.append((f"Linear time domain: rel. L2, BKV vs fixed N = {plan.fixed_N}"
                             + (" (identical systems)" if same_system else " (before reflection)"), lin_fix_worst,
                             TARGETS["linear"], f"{cmp_cmd} {_rel(r_bem.path)} {_rel(r_fix.path)}"))

        # ---- nonlinear runs (Figs. 11-14) ------------------------------------------------------
        stage("nonlinear runs")
        amps = sorted({a for (_, a) in plan.nonlinear_cases})
        nl = {}
        for (size, amp), source in plan.nonlinear_cases.items():
            data, _, _ = runner.source_data(source)
            N = plan.N_small if size == "small" else plan.N_large
            o = _deep(_size_overrides(plan, data, N, t_end), plan.nonlinear_overrides,
                      _boundary_overrides(far_field, plan.fixed_N_nonlinear))
            nl[(size, amp)] = runner.run(_spec(f"nonlinear-N{N}-{amp.replace(' ', '')}-bem", source,
                                               _minimal(o, data), f"nonlinear N = {N}, {amp}"))
        fixed_nl = {}
        t_refl_nl = {r: reflection_time(lin_case.load.particle, r, plan.fixed_N_nonlinear, 0.0, REFLECTION_SPEED)
                     for r in lrec}
        t_fixed_nl = min(t_end, math.ceil(max(t_refl_nl.values())))
        for amp in amps:
            source = plan.nonlinear_cases[("small", amp)]
            data, _, _ = runner.source_data(source)
            o = _deep(_size_overrides(plan, data, plan.N_small, t_end if same_system else t_fixed_nl),
                      plan.nonlinear_overrides, {"boundary": {"kind": "fixed", "fixed_N": plan.fixed_N_nonlinear}})
            fixed_nl[amp] = runner.run(_spec(f"nonlinear-N{plan.N_small}-{amp.replace(' ', '')}-fixed"
                                             f"{plan.fixed_N_nonlinear}", source, _minimal(o, data),
                                             f"nonlinear N = {plan.N_small}, {amp}, in a big fixed lattice"))

        stage("nonlinear figures")
        nl_rows = []
        nl_worst = []
        for amp in amps:
            a, b = nl[("small", amp)], nl[("large", amp)]
            c = compare_runs(a.ds, b.ds, lrec)
            for r in lrec:
                nl_rows.append((f"N = {plan.N_small} vs N = {plan.N_large}, {amp}", _rec(r), c[r][0],
                                TARGETS["nonlinear"], f"[0, {c[r][1]:.1f}] (common window)",
                                f"`{cmp_cmd} {_rel(a.path)} {_rel(b.path)} --receivers {r[0]},{r[1]}`"))
                nl_worst.append(c[r][0])
            f = fixed_nl[amp]
            cf = compare_runs(a.ds, f.ds, lrec, None if same_system else t_refl_nl)
            for r in lrec:
                nl_rows.append((f"N = {plan.N_small} bem vs fixed N = {plan.fixed_N_nonlinear}, {amp}", _rec(r),
                                cf[r][0], TARGETS["nonlinear"], f"[0, {cf[r][1]:.1f}]"
                                + (" (identical systems)" if same_system else " (before the first edge reflection)"),
                                f"`{cmp_cmd} {_rel(a.path)} {_rel(f.path)} --receivers {r[0]},{r[1]}"
                                + ("" if same_system else f" --t-max {t_refl_nl[r]:.2f}") + "`"))
        rep.headline.append((f"Nonlinear: rel. L2, N = {plan.N_small} vs N = {plan.N_large}, each nonlinear out to its "
                             f"own Γ (worst of receivers and amplitudes)", max(nl_worst) if nl_worst else None,
                             TARGETS["nonlinear"], f"{cmp_cmd} A.nc B.nc (rows below)",
                             # why a miss here is not the boundary's: the two models are different systems
                             "not expected in quick mode: the nonlinear zone reaches Γ of the small near field, "
                             "see below" if plan.mode == "quick" else
                             f"the models differ in the ring between the two Γ, nonlinear in N = {plan.N_large} and "
                             f"linear far field in N = {plan.N_small}; see below"
                             + ("; the same-system row is the boundary's test" if plan.confined else "")))
        nl_notes = []
        for amp in amps:
            n_ev, n_el = events_beyond(nl[("large", amp)].ds, plan.N_small)
            if n_ev:
                nl_notes.append(f"In the N = {plan.N_large} run at {amp}, {n_ev} events occurred on {n_el} elements "
                                f"that touch or lie beyond Γ of N = {plan.N_small}, where the N = {plan.N_small} "
                                f"model is linear by construction: the nonlinear zone reaches the smaller boundary, "
                                f"so the two models differ physically there (the paper's condition is a Γ far enough "
                                f"from the load that no nonlinearity occurs at it), and their difference is not a "
                                f"boundary error.")
        geo_kind = {res.case.nonlinearity.geometry for res in nl.values()}
        if "nonlinear" in geo_kind:
            nl_notes.append(f"The nonlinear cases use `nonlinearity.geometry = \"nonlinear\"` (bond directions from "
                            f"the current positions). In the ring between Γ of N = {plan.N_small} and Γ of "
                            f"N = {plan.N_large} the larger model has this geometric nonlinearity and the smaller "
                            f"model's far field, being linear, has not; that difference grows with the amplitude and "
                            f"is physics, not reflection."
                            + (f" The confined rows give the larger model `nonlinearity.radius = {plan.N_small}` "
                               f"(BKV elements and nonlinear geometry only inside the N = {plan.N_small} near field, "
                               f"away from its Γ; linear and frozen outside, as the smaller model's far field is): "
                               f"then the two models are the same system and their difference is the boundary's."
                               if plan.confined else ""))
        confined_worst = []
        for amp in plan.confined:
            for kernel in ("direct", "recursive") if plan.recursive else ("direct",):
                pair = {}
                tag = "" if kernel == "direct" else "-recursive"
                for size in ("small", "large"):
                    source = plan.nonlinear_cases[(size, amp)]
                    data, _, _ = runner.source_data(source)
                    N = plan.N_small if size == "small" else plan.N_large
                    # The small model needs nothing more (radius = N is the default): its direct run is the
                    # main nonlinear run above, reused through the run hash.
                    o = _deep(_size_overrides(plan, data, N, t_end), plan.nonlinear_overrides,
                              {"nonlinearity": {"radius": plan.N_small}} if size == "large" else {},
                              _boundary_overrides(far_field, plan.fixed_N_nonlinear), {"boundary": {"kernel": kernel}})
                    name = f"nonlinear-N{N}-{amp.replace(' ', '')}{'-confined' if size == 'large' else ''}{tag}-bem"
                    pair[size] = runner.run(_spec(name, source, _minimal(o, data),
                                                  f"nonlinear N = {N}, {amp}"
                                                  + (f", nonlinearity confined to N = {plan.N_small}"
                                                     if size == "large" else "") + f", {kernel} far field"))
                c = compare_runs(pair["small"].ds, pair["large"].ds, lrec)
                for r in lrec:
                    nl_rows.append((f"N = {plan.N_small} vs N = {plan.N_large} confined to N = {plan.N_small}, {amp}"
                                    + ("" if kernel == "direct" else ", recursive far field"), _rec(r), c[r][0],
                                    TARGETS["nonlinear"], f"[0, {c[r][1]:.1f}] (common window)",
                                    f"`{cmp_cmd} {_rel(pair['small'].path)} {_rel(pair['large'].path)} "
                                    f"--receivers {r[0]},{r[1]}`"))
                    confined_worst.append(c[r][0])
        if confined_worst:
            rep.headline.append((f"Nonlinear, same system: rel. L2, N = {plan.N_small} vs N = {plan.N_large} with "
                                 f"its nonlinearity confined to N = {plan.N_small} ({', '.join(plan.confined)}, "
                                 f"both far fields)", max(confined_worst), TARGETS["nonlinear"],
                                 f"{cmp_cmd} A.nc B.nc (rows below)"))
        figs_nl = []
        for number, r in ((11, lrec[0]), (12, lrec[1])):
            small, large = ({amp: (nl[(size, amp)].ds.time.values, receiver_series(nl[(size, amp)].ds, r))
                             for amp in amps} for size in ("small", "large"))
            load = tuple(nl[("small", amps[0])].case.load.particle)
            plot = F.fig_nonlinear_receiver(small, large, r, plan.N_small, plan.N_large, medium=med, number=number,
                                            paper_sign=-1 if tuple(r) == load == (0, 0) else None)
            figs_nl.append(rep.figure(plot, f"fig{number}-nonlinear-{r[0]}-{r[1]}.png"))
        figs13 = []
        for amp in amps:
            panels = []
            for size in ("small", "large"):
                res = nl[(size, amp)]
                ds = res.ds
                lat = res.case.build_lattice()
                idx = [lat.index(int(m), int(n)) for m, n in zip(ds.m.values, ds.n.values)]
                panels.append({"label": f"N = {res.case.lattice.N}, {amp}, t = {ds.time.values[-1]:.1f}",
                               "position": lat.position[idx], "displacement": ds.displacement.values[-1],
                               "mn": np.stack([ds.m.values, ds.n.values], axis=1),
                               "load": tuple(res.case.load.particle), "N": res.case.lattice.N,
                               "bonds": np.stack([ds.element_i.values, ds.element_j.values], axis=1),
                               "event_kind": event_kinds(ds.sizes["element"], ds.event_element.values,
                                                         ds.event_to.values)})
            figs13.append(rep.figure(F.fig13_deformed(panels, spacing=med.spacing),
                                     f"fig13-deformed-{amp.replace(' ', '')}.png"))
        groups = {amp: [(f"N = {nl[(s, amp)].case.lattice.N}", nl[(s, amp)].ds) for s in ("small", "large")]
                  for amp in amps}
        fig14 = rep.figure(F.fig14_energy(groups, medium=med), "fig14-energy.png")
        large_t = min(float(nl[("large", a)].ds.time.values[-1]) for a in amps)

        # ---- convergence -------------------------------------------------------------------------
        stage("convergence")
        conv_text = ""
        if plan.convergence:
            conv_text = _convergence(plan, runner, rep, lin_data, lin_base, far_field, defaults, r_bem, r_fix,
                                     same_system, t_refl, ilt, lrec, F)

        # ---- tables and README ------------------------------------------------------------------
        stage("report")
        ev_rows = []
        all_runs = [r for r in runner.results.values() if r.case.nonlinearity.enabled]
        for res in all_runs:
            ds = res.ds
            c = event_counts(ds.event_from.values, ds.event_to.values, ds.event_element.values)
            c["beyond"] = (f"{events_beyond(ds, plan.N_small)[0]}" if res.case.lattice.N > plan.N_small
                           or res.case.boundary.kind == "fixed" else "—")
            ev_rows.append((res.name, res.case.lattice.N, res.case.load.amplitude / 1e6, c,
                            f"`python -m hexbem.report summary {_rel(res.path)}`"))
        perm_rows = [(res.name, res.case.lattice.N, res.case.load.amplitude / 1e6, res.ds,
                      tuple(res.case.load.particle))
                     for amp in amps for res in (nl[("small", amp)], nl[("large", amp)])]
        perm_spacing = nl[("small", amps[0])].case.medium.spacing
        kern_rows = []
        seen = set()
        for res in [r_bem] + [nl[(s, a)] for s in ("small", "large") for a in amps]:
            key = (res.case.lattice.N, res.case.boundary.far_field, res.case.boundary.far_field_N)
            if key in seen:
                continue
            seen.add(key)
            err, how = kernel_error(res)
            kern_rows.append((res.name, res.case.lattice.N, res.case.boundary.far_field, err, how))

        text = _render(rep, plan, far_field, cmd_validate, lap_err, lap_cmd, lrec, fig7, fig8, fig9, lin_rows,
                       nl_rows, figs_nl, figs13, fig14, ev_rows, kern_rows, conv_text, runner, large_t,
                       time.perf_counter() - wall0, same_system, nl_notes, perm_rows, perm_spacing)
        readme = write_text(out / "README.md", text)
    finally:
        outer.close()
    return readme


def _convergence(plan, runner, rep, lin_data, lin_base, far_field, defaults, r_bem, r_fix, same_system, t_refl,
                 ilt, lrec, F) -> str:
    """The convergence study: runs, table, figure and recommendation (Markdown)."""
    src = plan.linear_case
    bnd = _boundary_overrides(far_field, plan.fixed_N)
    # The reference: the inverse-Laplace half-plane where available, else the big fixed lattice at tight
    # tolerances (exactly the same system as the finite far field; for the half-plane kernel only up to
    # its first reflection).
    if ilt is not None and far_field == "half-plane":
        ref_t = r_bem.ds.time.values
        ref_u = {r: ilt["values"][:, i] for i, r in enumerate(lrec)}
        ref_name = "half-plane by inverse Laplace"
        window = None
    else:
        rt, at = plan.reference_tolerance
        o = _minimal(_deep(lin_base, {"boundary": {"kind": "fixed", "fixed_N": plan.fixed_N},
                                      "solver": {"rtol": rt, "atol": at}}), lin_data)
        ref = runner.run(_spec(f"conv-reference-fixed{plan.fixed_N}", src, o,
                               f"reference: fixed N = {plan.fixed_N} at rtol {rt:g}"))
        ref_t = ref.ds.time.values
        ref_u = {r: receiver_series(ref.ds, r) for r in lrec}
        ref_name = f"fixed lattice N = {plan.fixed_N} at rtol = {rt:g}, atol = {at:g}"
        window = None if same_system else t_refl

    def err(res):
        A, B = [], []
        for r in lrec:
            t, ia, ib = common_window(res.ds.time.values, ref_t, None if window is None else window[r])
            A.append(receiver_series(res.ds, r)[ia])
            B.append(ref_u[r][ib])
        return relative_l2(np.concatenate(A), np.concatenate(B))

    rows, sweeps = [], []
    tight = min(plan.tolerances) if plan.tolerances else plan.reference_tolerance
    def sweep(title, axis, row_name, values, override, label, default, tight_solver=True, plotted=None):
        """One parameter sweep of the linear case; ``plotted`` picks the values on the (log) figure."""
        vals, errs, walls = [], [], []
        for v in values:
            extra = {"solver": {"rtol": tight[0], "atol": tight[1]}} if tight_solver else {}
            o = _minimal(_deep(lin_base, bnd, override(v), extra), lin_data)
            tag = f"{v[0]:g}" if isinstance(v, tuple) else f"{v:g}"
            res = runner.run(_spec(f"conv-{label}{tag}", src, o, f"convergence: {row_name} {tag}"))
            e = err(res)
            rows.append((row_name, f"{v:g}" if not isinstance(v, tuple) else " / ".join(f"{x:g}" for x in v), e,
                         res.wall, int(res.ds.attrs.get("solver_steps", 0)), res))
            if plotted is None or plotted(v):
                vals.append(v[0] if isinstance(v, tuple) else v)
                errs.append(e)
                walls.append(res.wall)
        sweeps.append({"name": axis, "values": vals, "errors": errs, "wall": walls, "default": default,
                       "title": title})

    if plan.tolerances:
        sweep("solver tolerances", "IDA rtol (atol = 1e-4 rtol)", "rtol (atol = 1e-4 rtol)", plan.tolerances,
              lambda v: {"solver": {"rtol": v[0], "atol": v[1]}}, "rtol", defaults["rtol"], tight_solver=False)
    # Each of the others at the tightest tolerances, so that it alone shows.
    if plan.kernel_dts:
        sweep("kernel time step", "kernel_dt (1/ω0)", f"kernel_dt (rtol {tight[0]:g})", plan.kernel_dts,
              lambda v: {"boundary": {"kernel_dt": v}}, "kdt", defaults["kernel_dt"])
    if plan.stabilizations:
        sweep("boundary drift feedback", "stabilization α (ω0)", f"stabilization α (rtol {tight[0]:g})",
              plan.stabilizations, lambda v: {"boundary": {"stabilization": v}}, "stab", defaults["stabilization"],
              plotted=lambda v: v > 0)
    if far_field == "half-plane" and plan.kernel_tolerances:
        sweep("kernel inverse-Laplace accuracy", "kernel_tolerance", f"kernel_tolerance (rtol {tight[0]:g})",
              plan.kernel_tolerances, lambda v: {"boundary": {"kernel_tolerance": v}}, "ktol",
              defaults["kernel_tolerance"])
    elif far_field != "half-plane":
        rep.missing.append("The convergence study has no kernel inverse-Laplace accuracy sweep "
                           "(boundary.kernel_tolerance): the finite far field's kernel is exact.")
    # (d) the inverse-Laplace reference's own accuracy
    ilt_rows = []
    if ilt is not None and len(plan.ilt_tolerances) > 1:
        best = min(plan.ilt_tolerances)
        for tol in sorted(plan.ilt_tolerances, reverse=True):
            if tol == best:
                continue
            try:
                z = runner.cached(f"ilt-linear-N{plan.N_small}-tol{tol:g}",
                                  {"t": ref_t.tolist(), "receivers": lrec, "tol": tol, "case": r_bem.case.raw},
                                  lambda tol=tol: halfplane_reference(r_bem.case, ref_t, lrec, tol=tol),
                                  roots=ILT_CODE)
                ilt_rows.append((tol, relative_l2(z["values"], ilt["values"]), float(z["error"])))
            except Exception as exc:  # noqa: BLE001
                rep.missing.append(f"inverse-Laplace accuracy sweep at tol {tol:g} failed: {exc}")
                break
        if ilt_rows:
            sweeps.append({"name": "inverse-Laplace tol (reference)", "values": [r[0] for r in ilt_rows],
                           "errors": [r[1] for r in ilt_rows], "estimates": [r[2] for r in ilt_rows],
                           "label": f"difference from tol {best:g}", "title": "inverse-Laplace accuracy"})
    elif ilt is None:
        rep.missing.append("The convergence study has no inverse-Laplace accuracy sweep: hexbem.halfplane is "
                           "not available.")
    fig = rep.figure(F.fig_convergence(sweeps, target=TARGETS["linear"]), "fig-convergence.png")
    margin = TARGETS["linear"] / 10
    lines = [f"Case: `{src}` at N = {plan.N_small}, t ≤ {plan.t_end:g}, boundary "
             f"{'half-plane kernel' if far_field == 'half-plane' else f'finite far field N_F = {plan.fixed_N}'}; "
             f"reference: {ref_name}"
             + ("" if window is None else " (up to its first edge reflection)")
             + ". Error: relative L2 over both receivers, x and z together.", "",
             "| parameter | value | rel. L2 error | wall (s) | IDA steps | reproduce |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, value, e, wall, steps, res in rows:
        lines.append(f"| {name} | {value} | {_fmt(e)} | {wall:.1f} | {steps} | `hexbem run {_rel(res.case_dir)} "
                     f"--out {res.name}.nc` |")
    for tol, e, est in ilt_rows:
        lines.append(f"| inverse-Laplace tol (the reference itself, against tol {min(plan.ilt_tolerances):g}) | "
                     f"{tol:g} | {_fmt(e) if e > 0 else '0 (identical: the first resolution met every tolerance)'}"
                     f"; own estimate {_fmt(est)} | — | — | — |")
    lines += ["", fig]
    rec = []
    for sw in sweeps:
        if sw["title"] == "solver tolerances":
            v = _recommend(sw["values"], sw["errors"], margin, loosest="max")
            rec.append(f"solver rtol = {v:g} (atol = {v * 1e-4:g})" if v else
                       f"solver tolerances: no value reached {margin:g}")
        elif sw["title"] == "kernel time step":
            v = _recommend(sw["values"], sw["errors"], margin, loosest="max")
            rec.append(f"kernel_dt = {v:g}" if v else f"kernel_dt: no value reached {margin:g}")
        elif sw["title"] == "kernel inverse-Laplace accuracy":
            v = _recommend(sw["values"], sw["errors"], margin, loosest="max")
            rec.append(f"kernel_tolerance = {v:g}" if v else f"kernel_tolerance: no value reached {margin:g}")
        elif sw["title"] == "boundary drift feedback" and sw["values"]:
            k = int(np.argmin(sw["errors"]))
            rec.append(f"stabilization: smallest error at α = {sw['values'][k]:g} ({_fmt(sw['errors'][k])}); "
                       "α = 0 (no feedback) drifts, see the table")
    d = defaults
    lines += ["", f"**Recommendation** (loosest setting whose error, and that of every tighter one, is ≤ {margin:g}, "
                  f"a factor 10 under the 1e-4 target): " + "; ".join(rec) + ". Current defaults: rtol = "
                  f"{d['rtol']:g}, atol = {d['atol']:g}, kernel_dt = {d['kernel_dt']:g}, kernel_tolerance = "
                  f"{d['kernel_tolerance']:g}, stabilization = {d['stabilization']:g}."
              + (" These numbers come from the reduced quick case; the full report measures them on the shipped "
                 "linear case." if plan.mode == "quick" else "")]
    return "\n".join(lines)


def _render(rep, plan, far_field, cmd_validate, lap_err, lap_cmd, lrec, fig7, fig8, fig9, lin_rows, nl_rows, figs_nl,
            figs13, fig14, ev_rows, kern_rows, conv_text, runner, large_t, wall, same_system, nl_notes=(),
            perm_rows=(), perm_spacing=None) -> str:
    now = datetime.now(timezone.utc).isoformat(timespec="seconds")
    L = [f"# hexbem validation report ({plan.mode})", "",
         f"Generated by `{cmd_validate}` on {now} with hexbem {__version__}, code version "
         f"`{runner.code}` (git `{runner.commit}` when the runs started), Python {platform.python_version()} on {platform.machine()} "
         f"with {os.cpu_count()} cores, in {wall / 60:.1f} min ({len(runner.simulated)} runs simulated, "
         f"{len(runner.results) - len(runner.simulated)} reused).", ""]
    if plan.mode == "quick":
        L += [f"**Quick mode**: reduced sizes — near fields N = {plan.N_small} and N = {plan.N_large} instead of "
              f"8 and 12, big fixed lattice N = {plan.fixed_N}, t ≤ {plan.t_end:g}, receivers "
              f"{', '.join(map(_rec, lrec))} (the second stands in for the paper's (8,4), which lies outside "
              f"N = 4), {plan.n_omega} frequencies; the nonlinear cases are perturbed inside N = {plan.N_small} "
              f"with a smaller weak cluster that fits there. Run `hexbem validate` for the paper's sizes.", ""]
    L += [f"Far field of the `bem` runs: **{far_field}**"
          + (f" (finite: regular lattice out to a fixed edge of dimension {plan.fixed_N} / "
             f"{plan.fixed_N_nonlinear}, exact modal kernel)" if far_field == "finite" else " (hexbem.kernel)") + ".",
          ""]
    L += ["## Headline numbers", "", "| quantity | value | target | met | reproduce |",
                                     "| --- | --- | --- | --- | --- |"]
    for q, v, tgt, cmd, *why in rep.headline:
        met = _ok(v, tgt)
        if why and met == "**no**":
            met = f"no ({why[0]})"
        L.append(f"| {q} | {_fmt(v)} | ≤ {tgt:g} | {met} | `{cmd}` |")
    reached = "yes" if large_t >= TARGETS["t_large"] - 1e-9 else \
        "**no**" + (" (quick mode)" if plan.mode == "quick" else "")
    L.append(f"| N = {plan.N_large} runs reach | t = {large_t:g} | ≥ {TARGETS['t_large']:g} | {reached} | "
             f"`{cmd_validate}` |")
    L += ["", "Relative L2: ‖a − b‖₂/‖b‖₂ over the compared time samples, x and z together. Laplace-domain "
          "difference: max over Ω of |a − b| / max over Ω of |b|, per component.", ""]
    if rep.missing:
        L += ["## What this report could not produce", ""] + [f"- {m}" for m in rep.missing] + [""]
    L += ["## Laplace domain (Figs. 7–8)", "",
          f"Regular linear N = {plan.N_small} near field with the boundary equation (44) against the half-plane's "
          f"Green's displacements, s = iΩ, Ω ∈ [{plan.omega[0]:g}, {plan.omega[1]:g}] ({plan.n_omega} points).", "",
          "| receiver | component | max relative difference | target | met | reproduce |",
          "| --- | --- | --- | --- | --- | --- |"]
    for i, r in enumerate(lrec):
        for c, comp in enumerate("xz"):
            v = lap_err[r][c]
            if v is None:
                L.append(f"| {_rec(r)} | {comp} | zero in both (symmetry) | — | — | `{lap_cmd}` |")
                continue
            L.append(f"| {_rec(r)} | {comp} | {_fmt(v)} | ≤ 1e-10 | {_ok(v, TARGETS['laplace'])} | `{lap_cmd}` |")
    L += ["", fig7, fig8]
    L += ["## Linear time domain (Fig. 9)", "", "| comparison | receiver | rel. L2 | target | met | window | reproduce |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, r, e, tgt, window, cmd in lin_rows:
        L.append(f"| {name} | {r} | {_fmt(e)} | ≤ {tgt:g} | {_ok(e, tgt)} | {window} | {cmd} |")
    L += ["", f"Windows \"before the first edge reflection\" end where the mirror-image path from the load via "
          f"the fixed edge to the receiver, at {REFLECTION_SPEED:g} ℓω0, arrives. That is about twice the long-wave "
          f"P speed (c_P = 0.612): the damped lattice carries a precursor of the reflection ahead of the c_P front "
          f"(measured: 1e-6 of the response at about 1.6 c_P, 1e-4 at 1.4 c_P), so a window at c_P would let the "
          f"reflection into the reference.", "", fig9]
    L += ["## Nonlinear response (Figs. 11–14)", "", "| comparison | receiver | rel. L2 | target | met | window | reproduce |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, r, e, tgt, window, cmd in nl_rows:
        L.append(f"| {name} | {r} | {_fmt(e)} | ≤ {tgt:g} | {_ok(e, tgt)} | {window} | {cmd} |")
    for note in nl_notes:
        L += ["", note]
    if same_system:
        L += ["", "With the finite far field, the bem run and the fixed lattice of the same dimension are the same "
              "system, so they agree over the whole run (edge reflections included); the N-small against N-large "
              "comparison still tests that Γ itself reflects nothing, since both sit in the same finite far field."]
    L += [""] + figs_nl
    L += ["### Events", "", PAPER_EVENTS_NOTE, "",
          f"| run | N | F̂ (MN) | elements with events | events | stick→slip | slip→stick | →lock | lock→stick | other | "
          f"events at or beyond Γ of N = {plan.N_small} | reproduce |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    p = PAPER_EVENTS
    L.append(f"| the paper (its own lattice) | 8 / 12 | 1 or 2 | {p['elements']} | {p['events']} | {p['stick_slip']} | "
             f"{p['slip_stick']} | {p['into_lock']} | {p['lock_stick']} | 0 | — | Section 4.4 |")
    for name, N, amp, c, cmd in ev_rows:
        L.append(f"| {name} | {N} | {amp:g} | {c['elements']} | {c['events']} | {c['stick_slip']} | {c['slip_stick']} | "
                 f"{c['into_lock']} | {c['lock_stick']} | {c['other']} | {c['beyond']} | {cmd} |")
    if perm_rows:
        L += ["", "### Permanent displacement of the loaded particle", "",
              "The paper (Section 4.4): \"the permanent deformation of particle 0,0 is directed upwards in Fig. 13, "
              "and has a negative value in Fig. 11b\" — the lock state occurs only in compression and impedes the "
              "motion in +z (into the medium) but not in −z. z points into the medium, so u_z < 0 is upwards. The "
              "final displacement of the loaded particle is the last output time's; its mean over the last 10 % "
              "of the run shows whether it is a permanent offset (same sign) or a phase of an oscillation. "
              "Lengths in ℓ and in mm (ℓ = " + f"{perm_spacing * 1e3:g} mm).", ""]
        L += permanent_displacement_table(perm_rows, perm_spacing)
    L += [""] + figs13 + [fig14]
    L += ["## Energy balance and kernels", "",
          "Energy-balance residual max|W − (E_kin + E_stored + dissipated + radiated)| / max|W| of every run "
          "(the attribute `energy_balance_residual`; `python -m hexbem.report summary RUN.nc` prints it).", "",
          "| run | boundary | N | t_end | complete | IDA steps | events | energy-balance residual | wall (s) | reproduce |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, res in runner.results.items():
        ds, case = res.ds, res.case
        b = case.boundary
        bd = (f"fixed N = {b.fixed_N}" if b.kind == "fixed" else
              f"bem, {b.far_field}" + (f" N_F = {b.far_field_N}" if b.far_field == "finite" else ""))
        L.append(f"| {name} | {bd} | {case.lattice.N} | {float(ds.time.values[-1]):g} | "
                 f"{'yes' if res.complete else 'no: ' + str(ds.attrs.get('status', ''))} | "
                 f"{ds.attrs.get('solver_steps', '—')} | {ds.attrs.get('solver_events', '—')} | "
                 f"{_fmt(float(ds.attrs.get('energy_balance_residual', float('nan'))))} | "
                 + (f"same run as {res.same_as}" if res.same_as else f"{res.wall:.1f}{' (reused)' if res.reused else ''}")
                 + f" | `hexbem run {_rel(res.case_dir)} --out {_rel(res.path)}` |")
    L += ["", "What every run did physically (`python -m hexbem.report summary RUN.nc` prints it): the energy-balance "
          "residual against the run's `[solver] energy_tolerance`, the smallest signed-area ratio of a near-field "
          "triangle (deformed / at rest; negative = inverted, particles have passed through each other and the "
          "model is outside its validity) and the smallest length ratio d/d0 of an element, each over the output "
          "times, with where and when.", ""]
    L += validity_table((name, res.ds) for name, res in runner.results.items())
    L += ["", "| kernel of | N | far field | error estimate (of max abs β̈) | source |",
              "| --- | --- | --- | --- | --- |"]
    for name, N, ff, err, how in kern_rows:
        L.append(f"| {name} | {N} | {ff} | {_fmt(err) if err else ('0 (exact)' if err == 0.0 else '—')} | {how} |")
    if conv_text:
        L += ["", "## Convergence study", "", conv_text]
    L += ["", "## Reproducing", "",
          f"`{cmd_validate}` regenerates this page. Results are cached in `{_rel(runner.runs_dir)}/` (one netCDF per "
          f"run, with the variant case files); a run is reused when the hash of its case file, the hexbem version and "
          f"the code version match (`validate_hash` attribute), otherwise it is recomputed. Each run can be "
          f"reproduced alone with the `hexbem run` command in the table above, and each number with the "
          f"`python -m hexbem.report` command beside it.", ""]
    return "\n".join(L)


# =====================================================================================================
# Command line
# =====================================================================================================

def add_validate_parser(subparsers):
    """Add ``validate`` to an argparse subparsers object (``hexbem validate``)."""
    p = subparsers.add_parser("validate", help="run (or reuse) the validation cases and write the report")
    p.add_argument("--out", default="validation/report", help="report directory (default validation/report)")
    p.add_argument("--quick", action="store_true", help="reduced sizes (N = 4 vs 6, t <= 30): a few minutes")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run_validate)
    return p


def run_validate(args) -> int:
    """Entry point of ``hexbem validate``: writes the report, prints its path and headline numbers (nothing with
    ``--quiet``); exit status 1 when a headline target is missed."""
    start = time.perf_counter()
    try:
        readme = validate(out=args.out, quick=args.quick, progress=not args.quiet)
    except KeyboardInterrupt:
        print("hexbem: validate interrupted; finished runs are cached and will be reused", file=sys.stderr)
        return 130
    text = readme.read_text()
    head = text.split("## Headline numbers", 1)[-1].split("\n## ", 1)[0]
    if not args.quiet:
        print(f"wrote {readme} in {(time.perf_counter() - start) / 60:.1f} min")
        print(head.strip())
    missed = [line for line in head.splitlines() if "**no**" in line and "(quick mode)" not in line]
    return 1 if missed else 0


def _parse_receivers(items):
    return [tuple(int(v) for v in item.split(",")) for item in items]


def _cmd_compare(args) -> int:
    a = read_dataset(args.a)
    receivers = _parse_receivers(args.receivers) if args.receivers else [(0, 0), (8, 4)]
    receivers = [r for r in receivers if ((a.m.values == r[0]) & (a.n.values == r[1])).any()]
    if args.b == "ilt":
        from .case import parse_case

        case = parse_case(tomllib.loads(a.attrs["case_toml"]), Path(args.a).parent)
        ref = halfplane_reference(case, a.time.values, receivers, tol=args.tol)
        for i, r in enumerate(receivers):
            e, tl = compare_series(a.time.values, receiver_series(a, r), a.time.values, ref["values"][:, i],
                                   args.t_max)
            print(f"{_rec(r)}: rel. L2 = {e:.3e} over [0, {tl:.2f}]")
        return 0
    b = read_dataset(args.b)
    c = compare_runs(a, b, receivers, args.t_max)
    for r in receivers:
        print(f"{_rec(r)}: rel. L2 = {c[r][0]:.3e} over [0, {c[r][1]:.2f}]")
    print(f"all: rel. L2 = {c['all']:.3e}")
    return 0


def _cmd_summary(args) -> int:
    ds = read_dataset(args.file)
    c = event_counts(ds.event_from.values, ds.event_to.values, ds.event_element.values)
    print(f"{args.file}: case {ds.attrs.get('case')}, {ds.attrs.get('boundary_kind')}, complete = "
          f"{ds.attrs.get('complete')} ({ds.attrs.get('status')}), t = 0..{float(ds.time.values[-1]):g}")
    print(f"energy-balance residual {float(ds.attrs.get('energy_balance_residual', float('nan'))):.3e}")
    if "min_area_ratio" in ds.attrs:
        print(f"min area ratio {float(ds.attrs['min_area_ratio']):.4g} (t = {float(ds.attrs['min_area_time']):g}), "
              f"min length ratio {float(ds.attrs.get('min_length_ratio', float('nan'))):.4g}, "
              f"{int(ds.attrs['inverted_triangles'])} inverted triangles")
    for key in ("energy_warning", "interpenetration_warning"):
        if key in ds.attrs:
            print(f"warning: {ds.attrs[key]}")
    print("events: " + ", ".join(f"{label} {c[k]}" for k, label in
                                 (("elements", "elements with events"), ("events", "events")) + TRANSITIONS))
    return 0


def _cmd_laplace(args) -> int:
    case = load_case(args.case)
    omega = np.linspace(float(args.omega[0]), float(args.omega[1]), int(args.omega[2]))
    receivers = _parse_receivers(args.receivers)
    r = laplace_comparison(case, args.N or case.lattice.N, receivers, omega)
    errors = laplace_errors(r["bkv"], r["half"], receivers)
    for rec in receivers:
        for c, comp in enumerate("xz"):
            e = errors[tuple(rec)][c]
            print(f"{_rec(rec)} {comp}: " + ("zero in both (symmetry)" if e is None else
                                            f"max relative difference {e:.3e}"))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hexbem.report", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_validate_parser(sub)
    p = sub.add_parser("compare", help="relative L2 of run A against run B (or 'ilt') per receiver")
    p.add_argument("a")
    p.add_argument("b", help="results file, or 'ilt' for the half-plane by inverse Laplace")
    p.add_argument("--receivers", nargs="+", help="m,n pairs (default 0,0 8,4)")
    p.add_argument("--t-max", type=float, help="compare only t < T")
    p.add_argument("--tol", type=float, default=1e-10, help="inverse-Laplace tolerance for 'ilt'")
    p.set_defaults(func=_cmd_compare)
    p = sub.add_parser("summary", help="events by transition and energy-balance residual of a results file")
    p.add_argument("file")
    p.set_defaults(func=_cmd_summary)
    p = sub.add_parser("laplace", help="Laplace-domain BKV vs half-plane at s = iΩ")
    p.add_argument("case")
    p.add_argument("--N", type=int, help="near-field dimension (default the case's)")
    p.add_argument("--receivers", nargs="+", default=["0,0", "8,4"])
    p.add_argument("--omega", nargs=3, default=["0.02", "2", "200"], metavar=("MIN", "MAX", "COUNT"))
    p.set_defaults(func=_cmd_laplace)
    from .cli import dispatch

    return dispatch(parser, argv, (CaseError, Unavailable, KeyError))


if __name__ == "__main__":
    sys.exit(main())
