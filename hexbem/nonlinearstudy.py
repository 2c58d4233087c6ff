"""The validation report's nonlinear response (Figs. 11–14): the nonlinear runs at both sizes and amplitudes,
the small model in a big fixed lattice, the same-system (confined) pairs, their rows, notes and figures."""

from __future__ import annotations

import math

import numpy as np

from .metrics import REFLECTION_SPEED, compare_runs, event_kinds, events_beyond, receiver_series, reflection_time
from .plan import RunSpec, boundary_overrides, combine, drop_unchanged, size_overrides
from .report import TARGETS, display_path, receiver_label
from .study import COMPARE, NonlinearRuns, Study


# ---- nonlinear runs (Figs. 11-14) -----------------------------------------------------------------

def nonlinear_runs(s: Study) -> NonlinearRuns:
    """The nonlinear bem runs at both sizes and amplitudes, and the small model in a big fixed lattice."""
    plan, runner, t_end = s.plan, s.runner, s.plan.t_end
    amps = sorted({a for (_, a) in plan.nonlinear_cases})
    nl = {}
    for (size, amp), source in plan.nonlinear_cases.items():
        data, _, _ = runner.source_data(source)
        N = plan.N_small if size == "small" else plan.N_large
        o = combine(size_overrides(plan, data, N, t_end), plan.nonlinear_overrides,
                    boundary_overrides(s.far_field, plan.fixed_N_nonlinear))
        nl[(size, amp)] = runner.run(RunSpec(f"nonlinear-N{N}-{amp.replace(' ', '')}-bem", source,
                                             drop_unchanged(o, data), f"nonlinear N = {N}, {amp}"))
    fixed_nl = {}
    t_refl_nl = {r: reflection_time(s.lin_case.load.particle, r, plan.fixed_N_nonlinear, 0.0, REFLECTION_SPEED)
                 for r in s.lrec}
    t_fixed_nl = min(t_end, math.ceil(max(t_refl_nl.values())))
    for amp in amps:
        source = plan.nonlinear_cases[("small", amp)]
        data, _, _ = runner.source_data(source)
        o = combine(size_overrides(plan, data, plan.N_small, t_end if s.same_system else t_fixed_nl),
                    plan.nonlinear_overrides, {"boundary": {"kind": "fixed", "fixed_N": plan.fixed_N_nonlinear}})
        fixed_nl[amp] = runner.run(RunSpec(f"nonlinear-N{plan.N_small}-{amp.replace(' ', '')}-fixed"
                                           f"{plan.fixed_N_nonlinear}", source, drop_unchanged(o, data),
                                           f"nonlinear N = {plan.N_small}, {amp}, in a big fixed lattice"))
    return NonlinearRuns(amps, nl, fixed_nl, t_refl_nl)


def nonlinear_rows(s: Study, nl: NonlinearRuns):
    """Rows N small against N large and bem against the fixed lattice per amplitude, and the headline number."""
    plan, lrec, same_system = s.plan, s.lrec, s.same_system
    nl_worst = []
    for amp in nl.amps:
        a, b = nl.runs[("small", amp)], nl.runs[("large", amp)]
        c = compare_runs(a.ds, b.ds, lrec)
        for r in lrec:
            nl.rows.append((f"N = {plan.N_small} vs N = {plan.N_large}, {amp}", receiver_label(r), c[r][0],
                            TARGETS["nonlinear"], f"[0, {c[r][1]:.1f}] (common window)",
                            f"`{COMPARE} {display_path(a.path)} {display_path(b.path)} --receivers {r[0]},{r[1]}`"))
            nl_worst.append(c[r][0])
        f = nl.fixed[amp]
        cf = compare_runs(a.ds, f.ds, lrec, None if same_system else nl.t_refl)
        for r in lrec:
            nl.rows.append((f"N = {plan.N_small} bem vs fixed N = {plan.fixed_N_nonlinear}, {amp}",
                            receiver_label(r), cf[r][0], TARGETS["nonlinear"], f"[0, {cf[r][1]:.1f}]"
                            + (" (identical systems)" if same_system else " (before the first edge reflection)"),
                            f"`{COMPARE} {display_path(a.path)} {display_path(f.path)} --receivers {r[0]},{r[1]}"
                            + ("" if same_system else f" --t-max {nl.t_refl[r]:.2f}") + "`"))
    s.rep.headline.append((f"Nonlinear: rel. L2, N = {plan.N_small} vs N = {plan.N_large}, each nonlinear out to its "
                           f"own Γ (worst of receivers and amplitudes)", max(nl_worst) if nl_worst else None,
                           TARGETS["nonlinear"], f"{COMPARE} A.nc B.nc (rows below)",
                           # why a miss here is not the boundary's: the two models are different systems
                           "not expected in quick mode: the nonlinear zone reaches Γ of the small near field, "
                           "see below" if plan.mode == "quick" else
                           f"the models differ in the ring between the two Γ, nonlinear in N = {plan.N_large} and "
                           f"linear far field in N = {plan.N_small}; see below"
                           + ("; the same-system row is the boundary's test" if plan.confined else "")))


def nonlinear_notes(s: Study, nl: NonlinearRuns) -> list[str]:
    """Why N small and N large differ physically: events at or beyond the small Γ, and geometric nonlinearity
    in the ring between the two Γ."""
    plan = s.plan
    nl_notes = []
    for amp in nl.amps:
        n_ev, n_el = events_beyond(nl.runs[("large", amp)].ds, plan.N_small)
        if n_ev:
            nl_notes.append(f"In the N = {plan.N_large} run at {amp}, {n_ev} events occurred on {n_el} elements "
                            f"that touch or lie beyond Γ of N = {plan.N_small}, where the N = {plan.N_small} "
                            f"model is linear by construction: the nonlinear zone reaches the smaller boundary, "
                            f"so the two models differ physically there (the paper's condition is a Γ far enough "
                            f"from the load that no nonlinearity occurs at it), and their difference is not a "
                            f"boundary error.")
    geo_kind = {res.case.nonlinearity.geometry for res in nl.runs.values()}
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
    return nl_notes


def confined_rows(s: Study, nl: NonlinearRuns):
    """N small against N large with the large model's nonlinearity confined to the small near field (the same
    system), per ``Plan.confined`` amplitude and far field: runs, rows and the headline number."""
    plan, runner, lrec = s.plan, s.runner, s.lrec
    confined_worst, pairs = [], []
    for amp in plan.confined:
        for kernel in ("direct", "recursive") if plan.recursive else ("direct",):
            pair = {}
            tag = "" if kernel == "direct" else "-recursive"
            for size in ("small", "large"):
                source = plan.nonlinear_cases[(size, amp)]
                data, _, _ = runner.source_data(source)
                N = plan.N_small if size == "small" else plan.N_large
                # The small model needs nothing more (radius = N is the default): its direct run is the
                # main nonlinear run, reused through the run hash.
                o = combine(size_overrides(plan, data, N, plan.t_end), plan.nonlinear_overrides,
                            {"nonlinearity": {"radius": plan.N_small}} if size == "large" else {},
                            boundary_overrides(s.far_field, plan.fixed_N_nonlinear), {"boundary": {"kernel": kernel}})
                name = f"nonlinear-N{N}-{amp.replace(' ', '')}{'-confined' if size == 'large' else ''}{tag}-bem"
                pair[size] = runner.run(RunSpec(name, source, drop_unchanged(o, data),
                                                f"nonlinear N = {N}, {amp}"
                                                + (f", nonlinearity confined to N = {plan.N_small}"
                                                   if size == "large" else "") + f", {kernel} far field"))
            pairs.append((amp, kernel, pair))
    for amp, kernel, pair in pairs:      # read only now: the runs above were submitted together
        c = compare_runs(pair["small"].ds, pair["large"].ds, lrec)
        for r in lrec:
            nl.rows.append((f"N = {plan.N_small} vs N = {plan.N_large} confined to N = {plan.N_small}, {amp}"
                            + ("" if kernel == "direct" else ", recursive far field"), receiver_label(r), c[r][0],
                            TARGETS["nonlinear"], f"[0, {c[r][1]:.1f}] (common window)",
                            f"`{COMPARE} {display_path(pair['small'].path)} {display_path(pair['large'].path)} "
                            f"--receivers {r[0]},{r[1]}`"))
            confined_worst.append(c[r][0])
    if confined_worst:
        s.rep.headline.append((f"Nonlinear, same system: rel. L2, N = {plan.N_small} vs N = {plan.N_large} with "
                               f"its nonlinearity confined to N = {plan.N_small} ({', '.join(plan.confined)}, "
                               f"both far fields)", max(confined_worst), TARGETS["nonlinear"],
                               f"{COMPARE} A.nc B.nc (rows below)"))


def nonlinear_figures(s: Study, nl: NonlinearRuns) -> tuple[list, list, str, float]:
    """Figs. 11-12 (the receivers), 13 (the deformed lattices) and 14 (the energies), and the end time the
    large runs all reach."""
    from . import figures as F

    plan, lrec, amps, runs, med = s.plan, s.lrec, nl.amps, nl.runs, s.lin_case.medium
    figs_nl = []
    for number, r in ((11, lrec[0]), (12, lrec[1])):
        small, large = ({amp: (runs[(size, amp)].ds.time.values, receiver_series(runs[(size, amp)].ds, r))
                         for amp in amps} for size in ("small", "large"))
        load = tuple(runs[("small", amps[0])].case.load.particle)
        plot = F.fig_nonlinear_receiver(small, large, r, plan.N_small, plan.N_large, medium=med, number=number,
                                        paper_sign=-1 if tuple(r) == load == (0, 0) else None)
        figs_nl.append(s.rep.figure(plot, f"fig{number}-nonlinear-{r[0]}-{r[1]}.png"))
    figs13 = []
    for amp in amps:
        panels = []
        for size in ("small", "large"):
            res = runs[(size, amp)]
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
        figs13.append(s.rep.figure(F.fig13_deformed(panels, spacing=med.spacing),
                                   f"fig13-deformed-{amp.replace(' ', '')}.png"))
    groups = {amp: [(f"N = {runs[(size, amp)].case.lattice.N}", runs[(size, amp)].ds) for size in ("small", "large")]
              for amp in amps}
    fig14 = s.rep.figure(F.fig14_energy(groups, medium=med), "fig14-energy.png")
    large_t = min(float(runs[("large", a)].ds.time.values[-1]) for a in amps)
    return figs_nl, figs13, fig14, large_t
