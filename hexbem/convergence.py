"""The validation report's convergence study of the linear case: solver tolerances, the kernel's time step,
the boundary's drift feedback, the kernel's inverse-Laplace accuracy and the reference's own accuracy, each
swept alone at the tightest other settings, against the inverse-Laplace half-plane or a tight fixed lattice."""

from __future__ import annotations

import numpy as np

from .codeversion import ILT_CODE
from .metrics import common_window, receiver_series, relative_l2
from .plan import RunSpec, boundary_overrides, combine, drop_unchanged
from .references import halfplane_reference
from .report import TARGETS, convergence_section
from .study import LinearRuns, Study


# ---- convergence ----------------------------------------------------------------------------------

def default_settings():
    """The current defaults of the settings the convergence study sweeps."""
    from .caseschema import SCHEMA

    return {"rtol": SCHEMA["solver"]["rtol"].default, "atol": SCHEMA["solver"]["atol"].default,
            "kernel_dt": SCHEMA["boundary"]["kernel_dt"].default,
            "kernel_tolerance": SCHEMA["boundary"]["kernel_tolerance"].default,
            "stabilization": SCHEMA["boundary"]["stabilization"].default}


def convergence_study(s: Study, lin: LinearRuns) -> str:
    """The convergence study of the linear case: its runs and figure, and its Markdown
    (:func:`hexbem.report.convergence_section`)."""
    from . import figures as F

    plan, runner, rep, lrec, far_field, ilt, r_bem = s.plan, s.runner, s.rep, s.lrec, s.far_field, lin.ilt, lin.bem
    defaults = default_settings()
    src = plan.linear_case
    bnd = boundary_overrides(far_field, plan.fixed_N)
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
        o = drop_unchanged(combine(lin.base, {"boundary": {"kind": "fixed", "fixed_N": plan.fixed_N},
                                              "solver": {"rtol": rt, "atol": at}}), s.lin_data)
        ref = runner.run(RunSpec(f"conv-reference-fixed{plan.fixed_N}", src, o,
                                 f"reference: fixed N = {plan.fixed_N} at rtol {rt:g}"))
        ref_t = ref.ds.time.values
        ref_u = {r: receiver_series(ref.ds, r) for r in lrec}
        ref_name = f"fixed lattice N = {plan.fixed_N} at rtol = {rt:g}, atol = {at:g}"
        window = None if s.same_system else lin.t_refl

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
        vals, errs, walls, submitted = [], [], [], []
        for v in values:
            extra = {"solver": {"rtol": tight[0], "atol": tight[1]}} if tight_solver else {}
            o = drop_unchanged(combine(lin.base, bnd, override(v), extra), s.lin_data)
            tag = f"{v[0]:g}" if isinstance(v, tuple) else f"{v:g}"
            submitted.append(runner.run(RunSpec(f"conv-{label}{tag}", src, o, f"convergence: {row_name} {tag}")))
        for v, res in zip(values, submitted):     # read only now: the runs above were submitted together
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
    return convergence_section(plan, far_field, ref_name, window, rows, ilt_rows, fig, sweeps, defaults)
