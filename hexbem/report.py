"""The validation report's Markdown: the tables, the figures' places and the page (``<out>/README.md``).

:class:`Report` collects the headline numbers, the notes on what could not be produced and the figures while
:func:`hexbem.validate.validate` runs; :func:`render` writes the page from them and the sections' rows, and
:func:`validity_table`, :func:`permanent_displacement_table` and :func:`convergence_section` are its tables.
Nothing here runs or compares anything (:mod:`hexbem.validate`, :mod:`hexbem.metrics`); the figures are
:mod:`hexbem.figures`.
"""

from __future__ import annotations

import sys

if __name__ == "__main__":
    # ``python -m hexbem.report …`` is the old name of ``python -m hexbem.validate …``, which reports generated
    # before the split (such as the committed validation/report/README.md) cite. hexbem.validate is imported
    # first so that it sets the thread environment before numpy loads.
    from hexbem.validate import main

    sys.exit(main())

import math  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TYPE_CHECKING  # noqa: E402

import numpy as np  # noqa: E402

from . import __version__  # noqa: E402
from .metrics import REFLECTION_SPEED, receiver_series  # noqa: E402

if TYPE_CHECKING:
    from .plan import Plan

#: The paper's event counts for its own lattice (hexbem.conventions §6).
PAPER_EVENTS = {"elements": 18, "events": 50, "stick_slip": 6, "slip_stick": 6, "into_lock": 19, "lock_stick": 19}
PAPER_EVENTS_NOTE = ("The paper's lattice realisation (its random perturbation) and the position of its weak "
                     "cluster are unknown, and it leaves K_l and C_f open (hexbem.conventions §6), so these counts are "
                     "comparable in kind (which transitions occur, where, roughly how many), not equal in number.")
#: Targets of issue 6.
TARGETS = {"laplace": 1e-10, "linear": 1e-4, "nonlinear": 1e-3, "t_large": 100.0, "recursive": 1e-5}


def _fmt(x, digits=2) -> str:
    """``x`` in e-notation, "—" for None or not finite."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.{digits}e}"


def _ok(x, target) -> str:
    """The "met" column: "yes" when ``x`` ≤ ``target``, "**no**" otherwise, "—" without a value."""
    if x is None or not math.isfinite(x):
        return "—"
    return "yes" if x <= target else "**no**"


def display_path(path: Path) -> str:
    """``path`` as the report prints it: relative to the working directory where it can be."""
    try:
        return os.path.relpath(path)
    except ValueError:
        return str(path)


def receiver_label(r) -> str:
    """A particle (m, n) as the report prints it: ``(m,n)``."""
    return f"({r[0]},{r[1]})"


class Report:
    """Collects sections, figures, numbers and notes while :func:`hexbem.validate.validate` runs; :func:`render`
    writes them out."""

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




def convergence_section(plan: Plan, far_field: str, ref_name: str, window, rows, ilt_rows, fig: str, sweeps,
                        defaults) -> str:
    """The convergence study's Markdown: its case and reference (``window`` None, or the windows before the
    reference's edge reflection), the table of ``rows`` (parameter, value, error, wall, IDA steps, run) and
    ``ilt_rows`` (tolerance, difference, own estimate), the figure ``fig`` and the recommendation drawn from
    ``sweeps``, with the current ``defaults``."""
    src = plan.linear_case
    margin = TARGETS["linear"] / 10
    lines = [f"Case: `{src}` at N = {plan.N_small}, t ≤ {plan.t_end:g}, boundary "
             f"{'half-plane kernel' if far_field == 'half-plane' else f'finite far field N_F = {plan.fixed_N}'}; "
             f"reference: {ref_name}"
             + ("" if window is None else " (up to its first edge reflection)")
             + ". Error: relative L2 over both receivers, x and z together.", "",
             "| parameter | value | rel. L2 error | wall (s) | IDA steps | reproduce |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, value, e, wall, steps, res in rows:
        lines.append(f"| {name} | {value} | {_fmt(e)} | {wall:.1f} | {steps} | "
                     f"`hexbem run {display_path(res.case_dir)} --out {res.name}.nc` |")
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


def render(rep, plan, far_field, cmd_validate, lap_err, lap_cmd, lrec, fig7, fig8, fig9, lin_rows, nl_rows, figs_nl,
           figs13, fig14, ev_rows, kern_rows, conv_text, runner, large_t, wall, same_system, nl_notes=(),
           perm_rows=(), perm_spacing=None, realisations_text="", layered_text="") -> str:
    """The page: the headline numbers of ``rep``, then the sections (Laplace domain, linear time domain, nonlinear
    response with its events and permanent displacement, energy balance and kernels, convergence study) from
    their rows and figures, and how to reproduce it."""
    now = datetime.now(timezone.utc).isoformat(timespec="seconds")
    L = [f"# hexbem validation report ({plan.mode})", "",
         f"Generated by `{cmd_validate}` on {now} with hexbem {__version__}, code version "
         f"`{runner.code}` (git `{runner.commit}` when the runs started), Python {platform.python_version()} on {platform.machine()} "
         f"with {os.cpu_count()} cores, in {wall / 60:.1f} min ({len(runner.simulated)} runs simulated, "
         f"{len(runner.results) - len(runner.simulated)} reused).", ""]
    if plan.mode == "quick":
        L += [f"**Quick mode**: reduced sizes — near fields N = {plan.N_small} and N = {plan.N_large} instead of "
              f"8 and 12, big fixed lattice N = {plan.fixed_N}, t ≤ {plan.t_end:g}, receivers "
              f"{', '.join(map(receiver_label, lrec))} (the second stands in for the paper's (8,4), which lies "
              f"outside N = 4), {plan.n_omega} frequencies; the nonlinear cases are perturbed inside "
              f"N = {plan.N_small} with a smaller weak cluster that fits there. Run `hexbem validate` for the "
              f"paper's sizes.", ""]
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
                L.append(f"| {receiver_label(r)} | {comp} | zero in both (symmetry) | — | — | `{lap_cmd}` |")
                continue
            L.append(f"| {receiver_label(r)} | {comp} | {_fmt(v)} | ≤ 1e-10 | {_ok(v, TARGETS['laplace'])} | "
                     f"`{lap_cmd}` |")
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
    if realisations_text:
        L += ["## Realisations", "", realisations_text]
    if layered_text:
        L += ["## Layered far field", "", layered_text]
    L += ["## Energy balance and kernels", "",
          "Energy-balance residual max|W − (E_kin + E_stored + dissipated + radiated)| / max|W| of every run "
          "(the attribute `energy_balance_residual`; `python -m hexbem.validate summary RUN.nc` prints it).", "",
          "| run | boundary | N | t_end | complete | IDA steps | events | energy-balance residual | wall (s) | reproduce |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, res in runner.results.items():
        ds, case = res.ds, res.case
        b = case.boundary
        far = "layered" if case.layering is not None and b.far_field == "half-plane" else b.far_field
        bd = (f"fixed N = {b.fixed_N}" if b.kind == "fixed" else
              f"bem, {far}, {b.kernel}" + (f" N_F = {b.far_field_N}" if b.far_field == "finite" else ""))
        L.append(f"| {name} | {bd} | {case.lattice.N} | {float(ds.time.values[-1]):g} | "
                 f"{'yes' if res.complete else 'no: ' + str(ds.attrs.get('status', ''))} | "
                 f"{ds.attrs.get('solver_steps', '—')} | {ds.attrs.get('solver_events', '—')} | "
                 f"{_fmt(float(ds.attrs.get('energy_balance_residual', float('nan'))))} | "
                 + (f"same run as {res.same_as}" if res.same_as else f"{res.wall:.1f}{' (reused)' if res.reused else ''}")
                 + f" | `hexbem run {display_path(res.case_dir)} --out {display_path(res.path)}` |")
    L += ["", "What every run did physically (`python -m hexbem.validate summary RUN.nc` prints it): the "
          "energy-balance residual against the run's `[solver] energy_tolerance`, the smallest signed-area ratio of "
          "a near-field triangle (deformed / at rest; negative = inverted, particles have passed through each other "
          "and the model is outside its validity) and the smallest length ratio d/d0 of an element, each over the "
          "output times, with where and when.", ""]
    L += validity_table((name, res.ds) for name, res in runner.results.items())
    L += ["", "| kernel of | N | far field | error estimate (of max abs β̈) | source |",
              "| --- | --- | --- | --- | --- |"]
    for name, N, ff, err, how in kern_rows:
        L.append(f"| {name} | {N} | {ff} | {_fmt(err) if err else ('0 (exact)' if err == 0.0 else '—')} | {how} |")
    if conv_text:
        L += ["", "## Convergence study", "", conv_text]
    L += ["", "## Reproducing", "",
          f"`{cmd_validate}` regenerates this page. Results are cached in `{display_path(runner.runs_dir)}/` (one "
          f"netCDF per run, with the variant case files); a run is reused when the hash of its case file, the hexbem "
          f"version and the code version match (the `variant` attribute, the hash `hexbem sweep` uses), otherwise it "
          f"is recomputed. Each run can "
          f"be reproduced alone with the `hexbem run` command in the table above, and each number with the "
          f"`python -m hexbem.validate` command beside it.", ""]
    return "\n".join(L)

