"""The validation report's linear time domain (Fig. 9): the linear case with the boundary against the big fixed
lattice and the half-plane by inverse Laplace, and (``Plan.recursive``) with the recursive far field."""

from __future__ import annotations

import math

from .codeversion import ILT_CODE
from .metrics import REFLECTION_SPEED, compare_runs, compare_series, receiver_series, reflection_time
from .plan import RunSpec, boundary_overrides, combine, drop_unchanged, size_overrides
from .references import Unavailable, halfplane_reference
from .report import TARGETS, display_path, receiver_label
from .runner import RunResult, progress_bar
from .study import COMPARE, LinearRuns, Study


# ---- linear time domain (Fig. 9) ------------------------------------------------------------------

def linear_time_domain(s: Study) -> LinearRuns:
    """The linear bem run against the big fixed lattice, the half-plane by inverse Laplace and (with
    ``Plan.recursive``) the recursive far field: the rows, Fig. 9 and the headline numbers."""
    plan, runner, lin_data = s.plan, s.runner, s.lin_data
    t_end = plan.t_end
    lin_base = size_overrides(plan, lin_data, plan.N_small, t_end)
    bem_lin = drop_unchanged(combine(lin_base, boundary_overrides(s.far_field, plan.fixed_N)), lin_data)
    t_refl = {r: reflection_time(s.lin_case.load.particle, r, plan.fixed_N, 0.0, REFLECTION_SPEED) for r in s.lrec}
    # Against the half-plane the big lattice is only compared up to its first reflection; a few time units
    # past it show the reflection's arrival in Fig. 9 without paying for the rest of the window.
    t_fixed = t_end if s.same_system else min(t_end, math.ceil(max(t_refl.values())) + 5.0)
    fixed_lin = drop_unchanged(combine(size_overrides(plan, lin_data, plan.N_small, t_fixed),
                                       {"boundary": {"kind": "fixed", "fixed_N": plan.fixed_N}}), lin_data)
    r_bem = runner.run(RunSpec("linear-bem", plan.linear_case, bem_lin, "linear BKV lattice with the boundary"))
    r_fix = runner.run(RunSpec(f"linear-fixed{plan.fixed_N}", plan.linear_case, fixed_lin,
                               f"big fixed lattice N = {plan.fixed_N}"))
    lin = LinearRuns(lin_base, t_refl, r_bem, r_fix)
    if plan.recursive:   # submitted now, read after the inverse-Laplace reference: the runs overlap with it
        o = drop_unchanged(combine(lin_base, boundary_overrides(s.far_field, plan.fixed_N),
                                   {"boundary": {"kernel": "recursive"}}), lin_data)
        lin.recursive = runner.run(RunSpec("linear-bem-recursive", plan.linear_case, o,
                                           "linear BKV lattice, recursive (modal) far field"))
    lin.ilt, ilt_tol = _ilt_reference(s, r_bem)
    lin.rows, lin_fix_worst, lin_l2_ilt = _linear_rows(s, lin, ilt_tol)
    if plan.recursive:
        lin.rows += _recursive_rows(s, lin)
    lin.fig9 = _fig9(s, lin)
    if lin_l2_ilt is not None:
        s.rep.headline.append(("Linear time domain: rel. L2, BKV vs half-plane (inverse Laplace)"
                               + ("" if s.far_field == "half-plane" else
                                  ", finite far field, before its edge reflection"), lin_l2_ilt,
                               TARGETS["linear"], f"{COMPARE} {display_path(r_bem.path)} ilt"))
    s.rep.headline.append((f"Linear time domain: rel. L2, BKV vs fixed N = {plan.fixed_N}"
                           + (" (identical systems)" if s.same_system else " (before reflection)"), lin_fix_worst,
                           TARGETS["linear"], f"{COMPARE} {display_path(r_bem.path)} {display_path(r_fix.path)}"))
    return lin


def _ilt_reference(s: Study, r_bem: RunResult) -> tuple[dict | None, float]:
    """The half-plane's response by inverse Laplace on the bem run's times (None when it cannot be computed,
    and the report says why), and its tolerance."""
    plan, lrec = s.plan, s.lrec
    ilt = None
    ilt_tol = min(plan.ilt_tolerances) if plan.ilt_tolerances else 1e-10
    ibar = progress_bar(s.progress, desc="half-plane by inverse Laplace", unit="node", leave=False, position=1)

    def iprog(done, total):
        ibar.total = total
        ibar.update(done - ibar.n)

    try:
        ilt = s.runner.cached(f"ilt-linear-N{plan.N_small}",
                              {"t": r_bem.ds.time.values.tolist(), "receivers": lrec, "tol": ilt_tol,
                               "case": r_bem.case.raw},
                              lambda: halfplane_reference(r_bem.case, r_bem.ds.time.values, lrec, tol=ilt_tol,
                                                          progress=iprog), roots=ILT_CODE)
    except Unavailable as exc:
        s.rep.missing.append(f"Fig. 9 and the errors table have no inverse-Laplace half-plane reference: {exc}. "
                             f"The linear time-domain check is then BKV against the big fixed lattice only.")
    except Exception as exc:  # noqa: BLE001
        s.rep.missing.append(f"The inverse-Laplace half-plane reference failed ({type(exc).__name__}: {exc}).")
    finally:
        ibar.close()
    return ilt, ilt_tol


def _linear_rows(s: Study, lin: LinearRuns, ilt_tol: float) -> tuple[list, float, float | None]:
    """Rows of the linear table: the bem run against the fixed lattice and, with the inverse-Laplace reference,
    both against it; and the worst errors of the bem run against the fixed lattice and against the half-plane
    (None without the reference)."""
    plan, lrec, same_system, t_refl = s.plan, s.lrec, s.same_system, lin.t_refl
    r_bem, r_fix, ilt = lin.bem, lin.fixed, lin.ilt
    lin_rows = []
    c_fix = compare_runs(r_bem.ds, r_fix.ds, lrec, None if same_system else t_refl)
    for r in lrec:
        e, tl = c_fix[r]
        lin_rows.append((f"BKV (bem{', finite far field' if same_system else ''}) vs fixed N = {plan.fixed_N}",
                         receiver_label(r), e, TARGETS["linear"], f"[0, {tl:.1f}]" +
                         (" (identical systems)" if same_system else " (before the first edge reflection)"),
                         f"`{COMPARE} {display_path(r_bem.path)} {display_path(r_fix.path)} --receivers {r[0]},{r[1]}"
                         + ("" if same_system else f" --t-max {t_refl[r]:.2f}") + "`"))
    fix_worst = max(c_fix[r][0] for r in lrec)
    if ilt is None:
        return lin_rows, fix_worst, None
    A = [receiver_series(r_bem.ds, r) for r in lrec]
    errs = []
    half = s.far_field == "half-plane"
    for i, r in enumerate(lrec):
        e, tl = compare_series(r_bem.ds.time.values, A[i], r_bem.ds.time.values, ilt["values"][:, i],
                               None if half else t_refl[r])
        errs.append(e)
        lin_rows.append((f"BKV (bem{'' if half else ', finite far field'}) vs half-plane (inverse Laplace)",
                         receiver_label(r), e, TARGETS["linear"],
                         f"[0, {tl:.1f}]" + ("" if half else " (before the far field's edge reflection)"),
                         f"`{COMPARE} {display_path(r_bem.path)} ilt --receivers {r[0]},{r[1]}"
                         + ("" if half else f" --t-max {t_refl[r]:.2f}") + "`"))
        ef, tl = compare_series(r_fix.ds.time.values, receiver_series(r_fix.ds, r), r_bem.ds.time.values,
                                ilt["values"][:, i], t_refl[r])
        lin_rows.append((f"fixed N = {plan.fixed_N} vs half-plane (inverse Laplace), check of the references",
                         receiver_label(r), ef, TARGETS["linear"], f"[0, {tl:.1f}] (before the first edge reflection)",
                         f"`{COMPARE} {display_path(r_fix.path)} ilt --receivers {r[0]},{r[1]} "
                         f"--t-max {t_refl[r]:.2f}`"))
    lin_rows.append(("half-plane by inverse Laplace: its own error estimate (max error / max|u|)"
                     + ("" if bool(ilt.get("reached", True)) else ", tolerance **not reached**"),
                     "all", float(ilt["error"]), TARGETS["linear"], f"[0, {r_bem.ds.time.values[-1]:.1f}]",
                     f"`{COMPARE} {display_path(r_bem.path)} ilt` (tol {ilt_tol:g})"))
    return lin_rows, fix_worst, max(errs)


def _recursive_rows(s: Study, lin: LinearRuns) -> list:
    """The linear case with the recursive (modal) far field against the direct one, and against the half-plane;
    adds the headline number."""
    lrec, r_bem, ilt, r_rec = s.lrec, lin.bem, lin.ilt, lin.recursive
    rows, rec_worst = [], []
    c_rd = compare_runs(r_rec.ds, r_bem.ds, lrec)
    for i, r in enumerate(lrec):
        rows.append(("BKV recursive (modal far field) vs BKV direct", receiver_label(r), c_rd[r][0],
                     TARGETS["recursive"], f"[0, {c_rd[r][1]:.1f}]",
                     f"`{COMPARE} {display_path(r_rec.path)} {display_path(r_bem.path)} --receivers {r[0]},{r[1]}`"))
        rec_worst.append(c_rd[r][0])
        if ilt is not None and s.far_field == "half-plane":
            e, tl = compare_series(r_rec.ds.time.values, receiver_series(r_rec.ds, r), r_bem.ds.time.values,
                                   ilt["values"][:, i], None)
            rows.append(("BKV recursive vs half-plane (inverse Laplace)", receiver_label(r), e, TARGETS["linear"],
                         f"[0, {tl:.1f}]", f"`{COMPARE} {display_path(r_rec.path)} ilt --receivers {r[0]},{r[1]}`"))
    s.rep.headline.append(("Recursive vs direct far field: rel. L2, linear case", max(rec_worst),
                           TARGETS["recursive"], f"{COMPARE} {display_path(r_rec.path)} {display_path(r_bem.path)}"))
    return rows


def _fig9(s: Study, lin: LinearRuns) -> str:
    """Fig. 9 at the second receiver: the bem run and the fixed lattice, against the half-plane by inverse Laplace
    where there is one (else against the bem run)."""
    from . import figures as F

    plan, lrec, r_bem, r_fix, t_refl = s.plan, s.lrec, lin.bem, lin.fixed, lin.t_refl
    curves = {}
    if lin.ilt is not None:
        curves["half-plane (inverse Laplace)"] = (r_bem.ds.time.values, lin.ilt["values"][:, 1])
    curves[f"BKV lattice on IDA (bem, N = {plan.N_small})"] = (r_bem.ds.time.values,
                                                                receiver_series(r_bem.ds, lrec[1]))
    curves[f"fixed lattice N = {plan.fixed_N}"] = (r_fix.ds.time.values, receiver_series(r_fix.ds, lrec[1]))
    ref_label = next(iter(curves))
    fixed_label, bem_label = list(curves)[-1], list(curves)[-2]
    if lin.ilt is not None:   # against the half-plane: the fixed lattice (and a finite far field) until reflection
        fig9_windows = {fixed_label: t_refl[lrec[1]], bem_label: None if s.far_field == "half-plane"
                        else t_refl[lrec[1]]}
    else:                     # against the bem run: the fixed lattice is the same system with a finite far field
        fig9_windows = {fixed_label: None if s.same_system else t_refl[lrec[1]]}
    return s.rep.figure(F.fig9_time(r_bem.ds.time.values, curves, reference=ref_label, receiver=lrec[1],
                                    medium=s.lin_case.medium, t_reflect=t_refl[lrec[1]], windows=fig9_windows),
                        "fig09-time-linear.png")
