"""The standard figures of any hexbem results file (``hexbem plot RESULTS.nc``).

Every figure function is pure: a results Dataset (schema of :mod:`hexbem.results`) in, a
:class:`matplotlib.figure.Figure` out; :func:`plot_results` writes them all as PNGs through
:func:`hexbem.plots.save_figure`. Axes are dimensionless (hexbem.conventions §1: lengths in ℓ, time in 1/ω0,
energies in 3 K_e ℓ²) with the SI value on a secondary axis where the file carries the scale: time in
ms (from the ``time_s`` coordinate), displacement in mm and positions in m (from the displacement's
``si_scale``, which is ℓ in metres), energy in kJ (from the energies' ``si_scale``).

- :func:`receiver_figure`: u_x and u_z of the receivers against time;
- :func:`energy_figure`: the energy partition (kinetic, stored, dissipated by kind, radiated) stacked
  against the input work, and the balance residual (W_in − Σ) / max|W_in|;
- :func:`event_figure`: the event raster, element index against time, one marker per state event
  coloured by its transition;
- :func:`lattice_figure`: the deformed lattice at one output time, elements coloured by their state
  then. The drawing itself is :class:`LatticeView`, which :mod:`hexbem.animation` also uses.

Particle positions at rest are the case's exact (perturbed) ones, rebuilt from the ``case_toml``
attribute (:func:`hexbem.case.parse_case`, then the case's lattice) because results files do not hold
them; without a usable ``case_toml`` the regular positions x = m/2, z = n √3/2 are drawn and the
figure says so.

>>> transition_kind([0, 1, 0, 2, 2], [1, 0, 2, 0, 1]).tolist()
[0, 1, 2, 3, 3]
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .case import CaseError
from .results import check_writable

#: Colour, line width and name of each element state (0 stick, 1 slip, 2 lock) in the lattice drawings.
STATE_STYLES = {0: ("0.6", 0.8, "stick"), 1: ("tab:orange", 2.2, "slip"), 2: ("tab:red", 2.8, "lock")}

#: Colours of the lattice at rest and of the loaded particle's marker in the lattice drawings.
REST_COLOUR, LOAD_COLOUR = "0.88", "tab:blue"

#: Every colour a :class:`LatticeView` draws with (besides white), e.g. for a movie's fixed palette.
LATTICE_COLOURS = ("k", REST_COLOUR, LOAD_COLOUR) + tuple(c for c, _, _ in STATE_STYLES.values())

#: Colour, marker and label of each transition class of :func:`transition_kind` in the event raster.
TRANSITION_STYLES = (("tab:orange", "^", "stick→slip"), ("tab:blue", "v", "slip→stick"),
                     ("tab:red", "s", "→lock"), ("tab:purple", "x", "lock→ (release)"),
                     ("k", "o", "other"))

#: Dissipation by mechanism, when the results file carries it (bottom of the energy stack first).
DISSIPATION_KINDS = (("energy_dissipated_viscous", "dissipated: viscous (C_e)", "tab:brown"),
                     ("energy_dissipated_bingham", "dissipated: Bingham (C_f)", "peru"),
                     ("energy_dissipated_friction", "dissipated: friction (F_cr)", "gold"),
                     ("energy_dissipated_lock", "dissipated: lock impacts", "tab:red"))

#: The energies that every energy figure needs besides some dissipation.
ENERGY_REQUIRED = ("work_input", "energy_kinetic", "energy_stored", "energy_radiated")

#: Variables without which a file is not a results file this module can draw.
RESULTS_REQUIRED = ("time", "m", "n", "element_i", "element_j")

#: Largest displacement (in ℓ) that the default magnification draws it at.
MAGNIFIED_TARGET = 0.3


class PlotFiles(list):
    """The paths written by :func:`plot_results` (a list of :class:`~pathlib.Path`), with ``notes``: one
    line for every figure that was skipped or drawn with a caveat."""

    def __init__(self, paths=(), notes=()):
        super().__init__(paths)
        self.notes = list(notes)


# --- reading a results file -------------------------------------------------------------------------

def time_scale(ds) -> float | None:
    """Seconds per dimensionless time unit (1/ω0): from the ``time_s`` coordinate, else the ``si_scale`` of
    ``time``; None when the file has neither."""
    t = np.asarray(ds.time.values, dtype=float)
    if "time_s" in ds.coords and len(t) and abs(t[-1]) > 0:
        return float(np.asarray(ds.time_s.values)[-1] / t[-1])
    scale = ds.time.attrs.get("si_scale")
    return float(scale) if scale else None


def _si_scale(ds, name) -> float | None:
    scale = ds[name].attrs.get("si_scale") if name in ds.variables else None
    return float(scale) if scale else None


def case_of(ds):
    """The :class:`~hexbem.case.Case` recorded in the ``case_toml`` attribute, or None when it is empty or
    no longer parses (e.g. a file from a version with other case keys)."""
    from .case import parse_case

    text = ds.attrs.get("case_toml", "")
    if not isinstance(text, str) or not text.strip():
        return None
    try:
        # The run's case directory, where a load table's file lives; "." for files written before it was kept.
        directory = Path(str(ds.attrs.get("case_directory", ".")))
        return parse_case(tomllib.loads(text), directory, origin="case_toml attribute")
    except (CaseError, ValueError, KeyError, tomllib.TOMLDecodeError):
        return None


def reference_positions(ds, case=None) -> tuple[np.ndarray, bool]:
    """Rest positions (P, 2) of the file's particles in ℓ, (x, z) with z into the medium, and whether they
    are exact.

    Exact: the case's (perturbed) lattice rebuilt from ``case_toml`` and matched by (m, n); a matched
    lattice carries the same perturbation whatever its dimension, so this also holds for ``fixed`` runs.
    Otherwise (no usable ``case_toml``) the regular positions x = m/2, z = n √3/2, flagged False.
    """
    mn = np.stack([np.asarray(ds.m.values, int), np.asarray(ds.n.values, int)], axis=1)
    regular = np.stack([mn[:, 0] / 2.0, mn[:, 1] * math.sqrt(3.0) / 2.0], axis=1)
    case = case_of(ds) if case is None else case
    if case is None:
        return regular, False
    try:
        lat = case.build_lattice()
    except (ValueError, KeyError):
        return regular, False
    lookup = {(int(m), int(n)): i for i, (m, n) in enumerate(lat.mn)}
    rows = [lookup.get((int(m), int(n))) for m, n in mn]
    if any(r is None for r in rows):
        return regular, False
    return lat.position[np.asarray(rows, int)], True


def particle_index(ds, m: int, n: int) -> int | None:
    """Index of particle (m, n) in the file, or None."""
    hit = np.flatnonzero((np.asarray(ds.m.values) == m) & (np.asarray(ds.n.values) == n))
    return int(hit[0]) if len(hit) else None


def _loads(case) -> list:
    """The case's loads (:meth:`hexbem.case.Case.loads`), or none without a case."""
    return [] if case is None else list(case.loads())


def load_end(case) -> float | None:
    """When the last load of ``case`` ends (its signal's ``duration``, dimensionless), or None when unknown
    or never (a harmonic load)."""
    ends = [float(load.signal.duration) for load in _loads(case)]
    return max(ends) if ends and all(np.isfinite(ends)) else None


def loaded_particle(ds, case=None) -> int:
    """Index of the loaded particle: the case's (first) load's particle, else (0, 0), else the first particle."""
    case = case_of(ds) if case is None else case
    for mn in [tuple(load.particle) for load in _loads(case)] + [(0, 0)]:
        k = particle_index(ds, *mn)
        if k is not None:
            return k
    return 0


def _label(ds, k: int) -> str:
    return f"({int(ds.m.values[k])}, {int(ds.n.values[k])})"


def receiver_histories(ds, case=None) -> list[tuple[str, np.ndarray]]:
    """``[(label, u)]``, u of shape (n_time, 2) (components x, z) in ℓ, for the receivers of the file.

    From ``receiver_displacement(time, receiver, component)`` when the file has it, else from
    ``displacement`` at ``receiver_particle``; files without a ``receiver`` dimension fall back to the
    case's ``[output] receivers`` present in the file, then to particles (0, 0) and (8, 4), then to the
    loaded particle. Empty when the file has neither receiver histories nor ``displacement``.
    """
    if "receiver" in ds.dims and "receiver_displacement" in ds:
        rd = ds.receiver_displacement
        if "component" in rd.coords:
            rd = rd.sel(component=["x", "z"])
        rd = rd.transpose("time", "receiver", "component").values
        labels = [str(r) for r in ds.receiver.values] if "receiver" in ds.coords else \
            [f"receiver {k}" for k in range(rd.shape[1])]
        return [(label, np.asarray(rd[:, k], float)) for k, label in enumerate(labels)]
    if "displacement" not in ds:
        return []
    u = _displacement(ds)
    if "receiver" in ds.dims and "receiver_particle" in ds:
        idx = [int(k) for k in np.asarray(ds.receiver_particle.values)]
    else:
        case = case_of(ds) if case is None else case
        wanted = [tuple(r) for r in case.output.receivers] if case else [(0, 0), (8, 4)]
        idx = [k for k in (particle_index(ds, *mn) for mn in wanted) if k is not None]
        if not idx and case:   # the case's receivers are gone (another file layout): the defaults
            idx = [k for k in (particle_index(ds, *mn) for mn in [(0, 0), (8, 4)]) if k is not None]
        idx = idx or [loaded_particle(ds, case)]
    return [(_label(ds, k), u[:, k]) for k in idx]


def _displacement(ds) -> np.ndarray:
    """``displacement`` as an array (n_time, n_particle, 2), components x, z, in ℓ (KeyError naming what to do
    when the file has none: a run with ``[output] variables`` without "displacement")."""
    if "displacement" not in ds:
        raise KeyError("the file has no displacement of every particle ([output] variables left it out)")
    u = ds.displacement
    if "component" in u.coords:
        u = u.sel(component=["x", "z"])
    return np.asarray(u.transpose("time", "particle", "component").values, float)


def time_index(ds, t: float) -> int:
    """Index of the output time nearest to ``t`` (dimensionless); ValueError if ``t`` is outside the run."""
    times = np.asarray(ds.time.values, float)
    t0, t1 = float(times[0]), float(times[-1])
    slack = 1e-9 * max(1.0, abs(t1))
    if not (np.isfinite(t) and t0 - slack <= t <= t1 + slack):
        raise ValueError(f"time {t:g} is outside the run: output times are {t0:g} to {t1:g} (dimensionless t ω0)")
    return int(np.argmin(np.abs(times - t)))


def default_times(ds, case=None, spacing: float = 0.025) -> list[float]:
    """Output times worth a deformed-lattice figure, ascending: the end of the run, the end of the load
    (:func:`load_end`), the largest |u| of the loaded particle and the most elements out of stick. A time
    within ``spacing`` × the run's length of one picked before it (in that order) is dropped: its figure would
    look the same."""
    case = case_of(ds) if case is None else case
    times = np.asarray(ds.time.values, float)
    candidates = [len(times) - 1]
    end = load_end(case)
    if end is not None and end <= times[-1]:
        candidates.append(time_index(ds, end))
    if "displacement" in ds:
        u = np.linalg.norm(_displacement(ds)[:, loaded_particle(ds, case)], axis=1)
        candidates.append(int(np.argmax(u)))
    if "state" in ds:
        active = (np.asarray(ds.state.values) != 0).sum(axis=1)
        if active.any():
            candidates.append(int(np.argmax(active)))
    gap = spacing * (times[-1] - times[0])
    picks = []
    for k in candidates:
        if all(abs(times[k] - times[j]) > gap for j in picks):
            picks.append(k)
    return [float(times[k]) for k in sorted(picks)]


def default_magnification(ds, indices=None) -> float:
    """A 1–2–5 magnification that draws the largest displacement (over ``indices`` of the output times, all
    by default) at about :data:`MAGNIFIED_TARGET` ℓ, and never below 1 (true scale)."""
    from .figures import nice_magnification

    u = _displacement(ds)
    if indices is not None:
        u = u[np.asarray(indices, int)]
    umax = float(np.linalg.norm(u, axis=-1).max()) if u.size else 0.0
    return max(1.0, nice_magnification(umax, MAGNIFIED_TARGET))


def transition_kind(event_from, event_to) -> np.ndarray:
    """Index into :data:`TRANSITION_STYLES` of each event: 0 stick→slip, 1 slip→stick, 2 into lock (from stick
    or slip), 3 out of lock (to stick or slip), 4 anything else."""
    f = np.asarray(event_from, int).reshape(-1)
    t = np.asarray(event_to, int).reshape(-1)
    kind = np.full(f.shape, 4)
    kind[(f == 0) & (t == 1)] = 0
    kind[(f == 1) & (t == 0)] = 1
    kind[(t == 2) & (f != 2)] = 2
    kind[(f == 2) & (t != 2)] = 3
    return kind


# --- figure helpers ------------------------------------------------------------------------------------

def _new(rows, size=(9.0, 3.2), **kw):
    fig = Figure(figsize=(size[0], size[1] * rows), layout="constrained")
    return fig, fig.subplots(rows, 1, squeeze=False, **kw)[:, 0]


def _secondary_time(ax, ds):
    s = time_scale(ds)
    if s:
        f = s * 1e3
        ax.secondary_xaxis("top", functions=(lambda v: v * f, lambda v: v / f)).set_xlabel("t (ms)")


def _secondary_y(ax, factor, label):
    if factor:
        ax.secondary_yaxis("right", functions=(lambda v: v * factor, lambda v: v / factor)).set_ylabel(label)


def _title(ds) -> str:
    case = ds.attrs.get("case")
    return f"{case}" if case else "hexbem results"


def _mark_load(ax, ds, case):
    """Shade the time the load acts, 0 ≤ t ≤ :func:`load_end` (when the case gives it)."""
    end = load_end(case)
    if end is not None:
        ax.axvspan(0.0, min(end, float(ds.time.values[-1])), color="0.92", zorder=0, label="load acting")


# --- (a) receiver histories ----------------------------------------------------------------------------

def receiver_figure(ds) -> Figure:
    """The load(s) (top, when the file has ``load_force``: force in units of M ω0² ℓ and MN), then u_x and u_z
    (z into the medium) of the receivers (:func:`receiver_histories`) against time: displacement in ℓ (left)
    and mm (right), time in 1/ω0 (bottom) and ms (top); the time the load acts shaded. ValueError when the
    file holds no displacements at all."""
    case = case_of(ds)
    t = np.asarray(ds.time.values, float)
    histories = receiver_histories(ds, case)
    if not histories:
        raise ValueError("no receiver figure: the file has neither receiver_displacement nor displacement")
    has_load = "load_force" in ds and ds.sizes.get("load", 0) > 0
    fig, axes = _new(3 if has_load else 2, sharex=True)
    if has_load:
        ax, axes = axes[0], axes[1:]
        _mark_load(ax, ds, case)
        force = np.asarray(ds.load_force.values, float)
        for k in range(force.shape[1]):
            d = np.asarray(ds.load_direction.values[k], float)
            ax.plot(t, force[:, k], lw=1.4, color="k" if force.shape[1] == 1 else None,
                    label=f"load at ({int(ds.load_m[k])}, {int(ds.load_n[k])}), direction ({d[0]:g}, {d[1]:g})")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel("F / (M ω0² ℓ)")
        ax.set_title("(a) load")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        scale = _si_scale(ds, "load_force")
        _secondary_y(ax, scale and scale * 1e-6, "F (MN)")
        _secondary_time(ax, ds)
    length = _si_scale(ds, "receiver_displacement") or _si_scale(ds, "displacement")
    letters = "bc" if has_load else "ab"
    for c, (ax, comp) in enumerate(zip(axes, "xz")):
        _mark_load(ax, ds, case)
        for label, u in histories:
            ax.plot(t, u[:, c], lw=1.4, label=f"particle {label}")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"u_{comp} / ℓ" + (" (+: into the medium)" if comp == "z" else ""))
        ax.set_title(f"({letters[c]}) {'horizontal' if comp == 'x' else 'vertical'} displacement")
        ax.grid(alpha=0.3)
        ax.set_xlim(t[0], t[-1])
        _secondary_y(ax, length and length * 1e3, f"u_{comp} (mm)")
    axes[0].legend(fontsize=8, loc="best")
    axes[1].set_xlabel("t (units of 1/ω0)")
    if not has_load:
        _secondary_time(axes[0], ds)
    fig.suptitle(f"{_title(ds)}: load and receiver displacements" if has_load
                 else f"{_title(ds)}: receiver displacements")
    return fig


# --- (b) energy partition ------------------------------------------------------------------------------

def missing_energies(ds) -> list[str]:
    """The energy variables an energy figure needs and the file lacks (dissipation: the total
    ``energy_dissipated`` or its parts by kind)."""
    missing = [name for name in ENERGY_REQUIRED if name not in ds]
    if "energy_dissipated" not in ds and not any(name in ds for name, _, _ in DISSIPATION_KINDS):
        missing.append("energy_dissipated")
    return missing


def _energy_terms(ds) -> list[tuple[str, np.ndarray, str]]:
    """``[(label, values, colour)]`` of the stacked partition, bottom first: dissipation (by kind when the file
    has it, with any remainder of the total as "other"), radiated, stored, kinetic. Monotone terms go at the
    bottom so that the oscillating ones do not make the whole stack wiggle. Kinds of dissipation that stay
    zero (friction and locks of a linear run) are left out of the stack and its legend."""
    negligible = 1e-9 * (float(np.abs(np.asarray(ds.work_input.values)).max()) or 1.0)
    kinds = [(label, np.asarray(ds[name].values, float), colour)
             for name, label, colour in DISSIPATION_KINDS if name in ds]
    terms = [term for term in kinds if np.abs(term[1]).max(initial=0.0) > negligible]
    if "energy_dissipated" in ds:
        total = np.asarray(ds.energy_dissipated.values, float)
        if not kinds:
            terms = [("dissipated", total, "tab:brown")]
        else:
            rest = total - sum(v for _, v, _ in kinds)
            if np.abs(rest).max(initial=0.0) > negligible:
                terms.append(("dissipated: other", rest, "rosybrown"))
    if not terms:   # nothing dissipated at all: still one band, so that the legend says so
        terms = [("dissipated", np.zeros(ds.sizes["time"]), "tab:brown")]
    terms += [("radiated through Γ", np.asarray(ds.energy_radiated.values, float), "tab:cyan"),
              ("stored (springs)", np.asarray(ds.energy_stored.values, float), "tab:green"),
              ("kinetic", np.asarray(ds.energy_kinetic.values, float), "tab:blue")]
    return terms


def energy_figure(ds) -> Figure:
    """Top: the energy partition stacked (dissipated by kind, radiated, stored, kinetic) against the input work
    W_in (black), in 3 K_e ℓ² (left) and kJ (right). Bottom: the balance residual (W_in − Σ) / max|W_in|.
    ValueError naming the variables when the file lacks some (:func:`missing_energies`)."""
    missing = missing_energies(ds)
    if missing:
        raise ValueError(f"no energy figure: the file has no {', '.join(missing)}")
    t = np.asarray(ds.time.values, float)
    w = np.asarray(ds.work_input.values, float)
    terms = _energy_terms(ds)
    total = sum(v for _, v, _ in terms)
    residual = (w - total) / (float(np.abs(w).max()) or 1.0)
    fig = Figure(figsize=(9.0, 6.4), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1.3])
    top.stackplot(t, *[v for _, v, _ in terms], labels=[lab for lab, _, _ in terms],
                  colors=[c for _, _, c in terms], alpha=0.85, lw=0)
    top.plot(t, w, color="k", lw=1.8, label="work input W_in")
    top.set_ylabel("energy / (3 K_e ℓ²)")
    top.set_title("(a) energy partition (stacked) against the work done by the load")
    # Legend entries top to bottom as the bands are stacked, the input work first.
    handles, labels = top.get_legend_handles_labels()
    top.legend(handles[::-1], labels[::-1], fontsize=8, loc="upper left", bbox_to_anchor=(1.12, 1.0),
               frameon=False)
    _secondary_y(top, (_si_scale(ds, "work_input") or 0) / 1e3, "energy (kJ)")
    # The residual is drawn in units of a power of ten named in the label: matplotlib's own offset text
    # would sit on top of the axis label.
    worst = float(np.abs(residual).max())
    power = int(np.floor(np.log10(worst))) if worst > 0 else 0
    bottom.plot(t, residual / 10.0**power, color="k", lw=1.2)
    bottom.axhline(0.0, color="0.5", lw=0.6)
    bottom.set_ylabel("(W_in − Σ) / max|W_in|" + (f"\n(units of 1e{power})" if power else ""))
    bottom.set_title(f"(b) energy-balance residual: max |·| = {worst:.2e}")
    bottom.set_xlabel("t (units of 1/ω0)")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.set_xlim(t[0], t[-1])
    _secondary_time(top, ds)
    fig.suptitle(f"{_title(ds)}: energy balance")
    return fig


# --- (c) event raster ----------------------------------------------------------------------------------

def _events(ds):
    """(time, element, kind) arrays of the event log; empty when the file has none."""
    if "event_time" not in ds:
        return np.zeros(0), np.zeros(0, int), np.zeros(0, int)
    return (np.asarray(ds.event_time.values, float), np.asarray(ds.event_element.values, int),
            transition_kind(ds.event_from.values, ds.event_to.values))


def event_figure(ds) -> Figure:
    """Event raster: element index against the event's time (1/ω0 bottom, ms top), one marker per state event,
    coloured and shaped by its transition (:data:`TRANSITION_STYLES`, counts in the legend). Without events
    the axes say "no state events"."""
    t_run = np.asarray(ds.time.values, float)
    times, elements, kinds = _events(ds)
    n_el = int(ds.sizes.get("element", 0))
    fig, (ax,) = _new(1, size=(9.0, 4.6))
    # A faint track for each element with events guides the eye along its row.
    for e in np.unique(elements):
        ax.axhline(e, color="0.8", lw=0.6, zorder=1)
    for k, (colour, marker, label) in enumerate(TRANSITION_STYLES):
        sel = kinds == k
        if sel.any():
            # Unfilled markers (x) take no edge colour; filled ones get a thin dark edge to separate overlaps.
            edge = {} if marker == "x" else {"edgecolors": "k", "linewidths": 0.3}
            ax.scatter(times[sel], elements[sel], s=22, c=colour, marker=marker, zorder=3,
                       label=f"{label} ({int(sel.sum())})", **edge)
    if "event_time" not in ds:
        ax.text(0.5, 0.5, "no event log in this file", transform=ax.transAxes, ha="center", va="center",
                fontsize=14, color="0.3")
        ax.set_title(f"state events: not recorded ({n_el} elements)")
    elif len(times):
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False,
                  title=f"{len(times)} events", title_fontsize=8)
        ax.set_title(f"state events of {len(np.unique(elements))} of {n_el} elements")
    else:
        ax.text(0.5, 0.5, "no state events", transform=ax.transAxes, ha="center", va="center", fontsize=14,
                color="0.3")
        ax.set_title(f"state events: none in t ≤ {t_run[-1]:g} ({n_el} elements)")
    ax.set_xlim(t_run[0], t_run[-1])
    ax.set_ylim(-0.5, max(n_el - 0.5, 0.5))
    ax.set_xlabel("t (units of 1/ω0)")
    ax.set_ylabel("element index")
    ax.grid(alpha=0.3, axis="x")   # rows: only the tracks of elements with events, so that they stand out
    _secondary_time(ax, ds)
    fig.suptitle(f"{_title(ds)}: event raster")
    return fig


# --- (d) deformed lattice ------------------------------------------------------------------------------

class LatticeView:
    """The deformed lattice drawn on ``ax``: particles at rest position + ``magnification`` · u, elements as
    line segments coloured by their state at the output time (:data:`STATE_STYLES`), the loaded particle
    marked; x and z in ℓ (z down, into the medium), x in m on top when the file gives ℓ in m. Segment e of
    :attr:`lines` (a LineCollection) is element e.

    The artists are created once; :meth:`update` moves them to output time index ``k`` (for animations).
    ``fixed_limits`` (output-time indices) sets axis limits that hold every one of those frames.
    """

    def __init__(self, ax, ds, magnification: float, fixed_limits=None):
        from matplotlib.collections import LineCollection
        from matplotlib.lines import Line2D

        self.ax, self.ds, self.magnification = ax, ds, float(magnification)
        case = case_of(ds)
        self.rest, self.exact = reference_positions(ds, case)
        self.u = _displacement(ds)
        self.bonds = np.stack([np.asarray(ds.element_i.values, int), np.asarray(ds.element_j.values, int)], axis=1)
        self.has_state = "state" in ds
        self.state = (np.asarray(ds.state.values, int) if self.has_state
                      else np.zeros((len(self.u), len(self.bonds)), int))
        self.times = np.asarray(ds.time.values, float)
        self.seconds = time_scale(ds)
        self.load = loaded_particle(ds, case)
        # The lattice at rest, faint, under the deformed one: with a magnification the eye needs the reference.
        ax.add_collection(LineCollection(self.rest[self.bonds], colors=REST_COLOUR, linewidths=0.6, zorder=0))
        self.lines = LineCollection(np.zeros((len(self.bonds), 2, 2)), zorder=1)
        ax.add_collection(self.lines)
        (self.dots,) = ax.plot([], [], "o", ms=2.2, color="k", zorder=2)
        (self.star,) = ax.plot([], [], "*", ms=12, color=LOAD_COLOUR, mec="k", mew=0.5, zorder=3)
        handles = [Line2D([], [], color=c, lw=w, label=name) for c, w, name in STATE_STYLES.values()]
        handles.append(Line2D([], [], color=REST_COLOUR, lw=2.0, label="at rest"))
        handles.append(Line2D([], [], ls="none", marker="*", ms=10, color=LOAD_COLOUR, mec="k", mew=0.5,
                              label=f"loaded particle {_label(ds, self.load)}"))
        ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        ax.set_title(" ", fontsize=10)
        ax.set_aspect("equal")
        ax.set_xlabel("x / ℓ")
        ax.set_ylabel("z / ℓ (into the medium)")
        spacing = _si_scale(ds, "displacement")
        if spacing:
            ax.secondary_xaxis("top", functions=(lambda v: v * spacing, lambda v: v / spacing)).set_xlabel("x (m)")
        self.fixed_limits = fixed_limits
        if fixed_limits is not None:
            self._limits(fixed_limits)

    @property
    def artists(self) -> tuple:
        """The artists :meth:`update` changes (elements, particles, loaded particle, title)."""
        return self.lines, self.dots, self.star, self.ax.title

    def positions(self, k: int) -> np.ndarray:
        """Drawn positions (P, 2) at output time index ``k``: rest + magnification · u."""
        return self.rest + self.magnification * self.u[k]

    def _limits(self, indices):
        pts = self.rest[None] + self.magnification * self.u[np.asarray(indices, int)]
        lo, hi = pts.reshape(-1, 2).min(axis=0), pts.reshape(-1, 2).max(axis=0)
        pad = 0.5
        self.ax.set_xlim(lo[0] - pad, hi[0] + pad)
        self.ax.set_ylim(hi[1] + pad, lo[1] - pad)   # z increases downward

    def title(self, k: int) -> str:
        """The title at output time index ``k``: time (1/ω0 and ms), magnification and state counts."""
        t = self.times[k]
        ms = f" ({t * self.seconds * 1e3:.2f} ms)" if self.seconds else ""
        counts = np.bincount(self.state[k], minlength=3)
        where = "" if self.exact else ", regular rest positions (no usable case_toml)"
        scale = "true scale" if self.magnification == 1 else f"displacements × {self.magnification:g}"
        states = (f"{counts[1]} slipping, {counts[2]} locked of {len(self.bonds)} elements" if self.has_state
                  else f"{len(self.bonds)} elements, states not recorded in the file")
        return f"{_title(self.ds)}: t = {t:.2f}{ms}, {scale}{where}\n{states}"

    def update(self, k: int):
        """Draw output time index ``k``; returns the artists changed."""
        X = self.positions(k)
        s = self.state[k]
        self.lines.set_segments(X[self.bonds])
        self.lines.set_colors([STATE_STYLES[int(v)][0] for v in s])
        self.lines.set_linewidths([STATE_STYLES[int(v)][1] for v in s])
        self.dots.set_data(X[:, 0], X[:, 1])
        self.star.set_data([X[self.load, 0]], [X[self.load, 1]])
        # Only the text: set_title would also reset the title's height, which Axes.draw lifts above the top
        # axis and a blitted animation never redraws.
        self.ax.title.set_text(self.title(k))
        if self.fixed_limits is None:
            self._limits([k])
        return self.artists


def lattice_figure(ds, time: float, magnification: float | None = None) -> Figure:
    """The deformed lattice at the output time nearest ``time`` (dimensionless; ValueError outside the run):
    :class:`LatticeView`, magnification by default :func:`default_magnification` of that time."""
    k = time_index(ds, time)
    if magnification is None:
        magnification = default_magnification(ds, [k])
    fig = Figure(figsize=(10.0, 4.8), layout="constrained")
    view = LatticeView(fig.add_subplot(), ds, magnification)
    view.update(k)
    return fig


# --- writing all figures -------------------------------------------------------------------------------

def plot_results(ds, out_dir, times=None, stem=None, magnification: float | None = None) -> PlotFiles:
    """Write the standard figures of a results Dataset as PNGs in ``out_dir``; returns their paths
    (:class:`PlotFiles`, whose ``notes`` name any figure skipped and why).

    Files: ``STEM-receivers.png`` (:func:`receiver_figure`), ``STEM-energy.png`` (:func:`energy_figure`;
    skipped with a note when energy variables are missing), ``STEM-events.png`` (:func:`event_figure`) and
    one ``STEM-lattice-tT.png`` per time (:func:`lattice_figure`) at ``times`` (dimensionless; default
    :func:`default_times`), all with one magnification (default :func:`default_magnification` over the
    run). ``stem`` defaults to the case name. ValueError, before anything is written, for a time outside
    the run or a magnification that is not > 0.
    """
    from .plots import save_figure

    case = case_of(ds)
    times = default_times(ds, case) if times is None else [float(t) for t in times]
    indices = [time_index(ds, t) for t in times]   # validates every time before any work is done
    if magnification is None:
        magnification = default_magnification(ds) if "displacement" in ds else 1.0
    elif not (np.isfinite(magnification) and magnification > 0):
        raise ValueError(f"magnification must be > 0, got {magnification:g}")
    out_dir = Path(out_dir)
    stem = stem or ds.attrs.get("case") or "results"
    files = PlotFiles()
    if receiver_histories(ds, case):
        files.append(save_figure(receiver_figure(ds), out_dir / f"{stem}-receivers.png"))
    else:
        files.notes.append("skipped the receiver figure: the file has neither receiver_displacement nor "
                           "displacement")
    missing = missing_energies(ds)
    if missing:
        files.notes.append(f"skipped the energy figure: the file has no {', '.join(missing)}")
    else:
        files.append(save_figure(energy_figure(ds), out_dir / f"{stem}-energy.png"))
    files.append(save_figure(event_figure(ds), out_dir / f"{stem}-events.png"))
    if "displacement" not in ds:
        files.notes.append("skipped the deformed-lattice figures: the file has no displacement of every particle "
                           "([output] variables left it out)")
        return files
    t_out = np.asarray(ds.time.values, float)
    for k in sorted(set(indices)):
        fig = lattice_figure(ds, float(t_out[k]), magnification)
        files.append(save_figure(fig, out_dir / f"{stem}-lattice-t{t_out[k]:.2f}.png"))
    if not reference_positions(ds, case)[1]:
        files.notes.append("lattice figures at regular rest positions: the file has no usable case_toml")
    if "state" not in ds:
        files.notes.append("lattice figures without element states: the file has no state ([output] variables)")
    return files


# --- command line: hexbem plot -------------------------------------------------------------------------

def open_results(path):
    """Read a hexbem results file (:func:`hexbem.results.open_results`); :class:`~hexbem.case.CaseError` (one
    line) when it is missing, not netCDF, or not hexbem results with the particles and elements drawn here."""
    from . import results

    try:
        ds = results.open_results(path)
    except ValueError as exc:
        raise CaseError(str(exc)) from None
    missing = [name for name in RESULTS_REQUIRED if name not in ds.variables]
    if missing or ds.sizes.get("time", 0) == 0:
        raise CaseError(f"{path}: not a hexbem results file (no {', '.join(missing or ['time'])}; "
                        "write one with hexbem run)")
    return ds


def add_plot_parser(subparsers):
    """Add ``plot`` to an argparse subparsers object (``hexbem plot RESULTS.nc``)."""
    p = subparsers.add_parser("plot", help="write the standard figures of a results file: receivers, energy "
                                           "balance, event raster, deformed lattice")
    p.add_argument("results", help="results file (netCDF) written by hexbem run")
    p.add_argument("--out", help="directory for the PNGs (default: RESULTS-plots/ beside the results file)")
    p.add_argument("--times", type=float, nargs="+", metavar="T",
                   help="dimensionless times of the deformed-lattice figures (default: end of the load, largest "
                        "|u| of the loaded particle, most elements out of stick, end of the run)")
    p.add_argument("--magnification", type=float, metavar="X",
                   help="displacement magnification of the lattice figures (default: the largest displacement "
                        f"drawn at about {MAGNIFIED_TARGET:g} ℓ, at least 1)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=run_plot)
    return p


def run_plot(args) -> int:
    """Entry point of ``hexbem plot``: prints ``wrote PATH`` per file and any notes (nothing with ``--quiet``)."""
    results = Path(args.results)
    out = Path(args.out) if args.out else results.parent / f"{results.stem}-plots"
    if args.magnification is not None and not (math.isfinite(args.magnification) and args.magnification > 0):
        raise CaseError(f"--magnification must be > 0, got {args.magnification:g}")
    if not results.is_file():
        raise CaseError(f"{results}: no such results file")
    try:
        check_writable(out, "--out", directory=True)
    except ValueError as exc:
        raise CaseError(str(exc)) from None
    ds = open_results(results)
    for t in args.times or ():
        try:
            time_index(ds, t)
        except ValueError as exc:
            raise CaseError(f"--times: {exc}") from None
    files = plot_results(ds, out, times=args.times, stem=results.stem, magnification=args.magnification)
    if not args.quiet:
        for path in files:
            print(f"wrote {path}")
        for note in files.notes:
            print(f"note: {note}")
    return 0
