"""The validation report's section "Realisations": the shipped sweep of random lattices, run by the engine.

The paper's lattice is one random realisation (its perturbation is unknown, hexbem.conventions §6), so its
event counts (50 events in 18 elements) can only be compared in distribution. :func:`realisations_section`
runs the sweep file of a shipped case (``cases/nonlinear-N8-2MN/sweep.toml``: 32 seeds at 1 and 2 MN; in
quick mode the first ``Plan.realisations`` seeds at the quick sizes) through the runner's
:class:`~hexbem.engine.Engine`, exactly as ``hexbem sweep`` would, and returns the Markdown: per amplitude,
the distribution over the seeds of the event counts by kind (:func:`hexbem.metrics.event_counts`) and of the
final u_z of (0, 0), beside the shipped realisation (the case's own seed) and the paper's counts, with the
sweep's figures (:mod:`hexbem.sweepfigures`).
"""

from __future__ import annotations

import dataclasses
import textwrap
from pathlib import Path

import numpy as np

from .metrics import event_counts
from .plan import Plan, boundary_overrides, combine, size_overrides
from .report import PAPER_EVENTS, PAPER_EVENTS_NOTE, display_path

__all__ = ["realisations_section"]

#: The rows of the table: (key of :func:`~hexbem.metrics.event_counts`, label).
KINDS = (("elements", "elements with events"), ("events", "events"), ("stick_slip", "stick→slip"),
         ("slip_stick", "slip→stick"), ("into_lock", "→lock"), ("lock_stick", "lock→stick"), ("other", "other"))


def _spread(values) -> str:
    """median [5 %, 95 %] and mean ± std of ``values``."""
    v = np.asarray(values, float)
    if not v.size:
        return "—", "—"
    q05, q50, q95 = np.quantile(v, [0.05, 0.5, 0.95])
    return f"{q50:.3g} [{q05:.3g}, {q95:.3g}]", f"{v.mean():.3g} ± {v.std(ddof=1) if v.size > 1 else 0.0:.2g}"


def _interpenetrated(summary, spec) -> list[str]:
    """The complete variants of ``summary`` with inverted triangles, as "seed 18 at 2 MN (t = 9.7)"."""
    from .sweepsummary import inverted_left_out

    over = spec.statistics_over
    out = []
    for i in np.flatnonzero(inverted_left_out(summary)):
        label = f"{over.split('.')[-1]} {summary[over].values[i]}" if over in summary.coords else \
            str(summary.variant_name.values[i])
        if "load.amplitude" in summary.coords:
            label += f" at {summary['load.amplitude'].values[i] / 1e6:g} MN"
        t = float(summary.first_inversion_time.values[i])
        out.append(label + (f" (from t = {t:.3g})" if np.isfinite(t) else ""))
    return out


def realisations_section(plan: Plan, runner, out: Path, cases_dir: Path, far_field: str,
                         progress: bool = True) -> str:
    """Run (or reuse) the realisations and return the section's Markdown (see the module docstring); their
    runs go to ``<runner.runs_dir>/realisations/``, the summary and figures to ``<out>/realisations/``. At
    full size they are the shipped sweep as it is; otherwise at the plan's sizes with the report's
    ``far_field``."""
    from .case import parse_case
    from .results import read_dataset, write_dataset
    from .runner import progress_bar
    from .sweep import load_sweep, variants
    from .sweepfigures import sweep_figures
    from .sweepsummary import build_summary, in_statistics
    from .tomltext import merge

    case, spec = load_sweep(cases_dir / plan.realisations_case)
    seeds = spec.values[spec.statistics_over][:plan.realisations]
    spec = dataclasses.replace(spec, values={**spec.values, spec.statistics_over: seeds})
    if plan.mode != "full":     # the quick sizes, and the weak cluster that fits them
        o = combine(size_overrides(plan, case.raw, plan.N_small, plan.t_end), plan.nonlinear_overrides,
                    boundary_overrides(far_field, plan.fixed_N_nonlinear))
        case = parse_case(merge(case.raw, o), case.directory, origin=f"{case.name} (quick)")
    todo = variants(case, spec)
    runs = runner.runs_dir / "realisations"
    engine = runner.engine
    bar = progress_bar(progress, total=len(todo), desc="realisations", unit="run", leave=False, position=1)
    engine.progress = lambda done, total, note: (bar.update(done - bar.n), bar.set_postfix_str(note))
    try:
        engine.prepare(todo)
        records = engine.run(todo, runs_dir=runs)
    finally:
        engine.progress = None
        bar.close()
    names = [engine.name(v) for v in todo]
    summary = build_summary(spec, todo, runs, names, attrs={"case": case.name})
    dest = Path(out) / "realisations"
    write_dataset(summary, dest / "summary.nc")
    first = next((n for n, r in zip(names, records) if r.status == "ok"), None)
    figures = sweep_figures(summary, dest, read_dataset(runs / f"{first}.nc") if first else None)

    amp_key = "load.amplitude"
    amps = spec.values.get(amp_key, (case.load.amplitude,))
    ship_seed = case.lattice.seed
    L = [f"The shipped sweep `{display_path(cases_dir / plan.realisations_case / 'sweep.toml')}`"
         + (f" (its first {len(seeds)} seeds at the quick sizes N = {plan.N_small}, t ≤ {plan.t_end:g})"
            if plan.mode != "full" else "")
         + f": lattice.seed {seeds[0]}…{seeds[-1]} ({len(seeds)} random lattices, σ = "
         f"{case.lattice.perturbation:g} ℓ) at {', '.join(f'{a / 1e6:g}' for a in amps)} MN, each an ordinary "
         f"case run to t = {todo[0].end:g} by the engine of `hexbem sweep` ({engine.executor}"
         + (f", {engine.workers} workers" if engine.executor == "dask" else "") + "). "
         f"The shipped realisation is the case's own seed ({ship_seed}). {PAPER_EVENTS_NOTE}", ""]
    failed = [r for r in records if r.status != "ok"]
    if failed:
        reasons = sorted({textwrap.shorten(r.reason.split(' at t =')[0], 160, placeholder=" …") for r in failed})
        L += [f"{len(failed)} of {len(records)} realisations did not complete and are left out of the "
              f"distributions: " + "; ".join(reasons) + ".", ""]
    inverted = _interpenetrated(summary, spec)
    if inverted:
        L += [f"{len(inverted)} complete realisation{'s' if len(inverted) > 1 else ''} inverted a near-field "
              "triangle (particles passed through each other, so the model is outside its validity from then on) "
              "and " + ("are" if len(inverted) > 1 else "is") + " left out of the "
              "distributions: " + ", ".join(inverted) + ".", ""]
    valid = {str(n) for n, keep in zip(summary.variant_name.values, in_statistics(summary)) if keep}
    L += ["| F̂ (MN) | quantity | the paper (its lattice) | shipped realisation | median [5 %, 95 %] over seeds | "
          "mean ± std | realisations |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for amp in amps:
        rows = {k: [] for k, _ in KINDS}
        final, shipped = [], None
        for v, n, rec in zip(todo, names, records):
            if v.values.get(amp_key, amp) != amp or n not in valid:
                continue
            ds = read_dataset(runs / f"{n}.nc")
            c = event_counts(ds.event_from.values, ds.event_to.values, ds.event_element.values)
            u = float(ds.receiver_displacement.sel(receiver="(0, 0)", component="z").values[-1])
            for k, _ in KINDS:
                rows[k].append(c[k])
            final.append(u)
            if v.values.get(spec.statistics_over) == ship_seed:
                shipped = (c, u)
        n_ok = len(final)
        for k, label in KINDS:
            med, mean = _spread(rows[k])
            paper = PAPER_EVENTS.get(k, 0 if k == "other" else "—")
            ship = shipped[0][k] if shipped else "—"
            L.append(f"| {amp / 1e6:g} | {label} | {paper} | {ship} | {med} | {mean} | {n_ok} |")
        med, mean = _spread(final)
        ship = f"{shipped[1]:.3g}" if shipped else "—"
        L.append(f"| {amp / 1e6:g} | final u_z(0, 0) / ℓ (+: into the medium) | — | {ship} | {med} | {mean} | "
                 f"{n_ok} |")
    L += ["", f"Summary: `{display_path(dest / 'summary.nc')}` (a `variant` dimension with the varied keys as "
          "coordinates, and the statistics over the seeds). Run the same sweep at full size with "
          f"`hexbem sweep {display_path(cases_dir / plan.realisations_case)}`.", ""]
    L += [f"![{p.name}](realisations/{p.name})\n" for p in figures]
    return "\n".join(L)
