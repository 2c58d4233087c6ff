"""The validation report's section "Layered far field" (issue 15): soil layers on a rigid base.

Three checks and a figure, on the shipped layered cases (``cases/layer-N8-rigid-base``: 16 rows of the
paper's soil on bedrock, the 2 MN nonlinear case; ``cases/two-layers-N8``: 8 rows over 8 rows at 4E,
linear), at the plan's sizes:

- *Laplace domain* (as Figs. 7–8): the linear BKV near field with the layered boundary against the layered
  Green's function times the load, at s = σ + iΩ with σ = :data:`SIGMA` (the layered medium is computed on
  Re s > 0), target 1e-10;
- *linear time domain*: the ``bem`` run against the wide ``fixed`` reference on the same base
  (:meth:`hexbem.case.Case.reference_lattice`, ``Plan.fixed_N_layered``), over the window before its side
  edges answer (which must hold two reflections from the base), target 1e-5;
- *nonlinear*: the 2 MN layer case at N_small against N_large with the nonlinearity confined to N_small
  (the same system), target 1e-5;
- a figure of u_z(0, 0) and u(8, 4) for the half-plane, the 16-row layer and the two layers, with the arrival
  of the base reflection marked.
"""

from __future__ import annotations

import math

import numpy as np

from .codeversion import LAPLACE_CODE
from .metrics import REFLECTION_SPEED, compare_runs, receiver_series, reflection_time
from .plan import RunSpec, combine, drop_unchanged, size_overrides
from .references import laplace_comparison, laplace_errors
from .report import display_path, receiver_label
from .study import COMPARE, LinearRuns, Study

__all__ = ["layered_section", "base_reflection_time", "SIGMA", "LAYER_CASE", "TWO_LAYER_CASE"]

#: Re s of the Laplace-domain comparison.
SIGMA = 0.1
#: The shipped layered cases.
LAYER_CASE, TWO_LAYER_CASE = "layer-N8-rigid-base", "two-layers-N8"
#: The issue's targets.
TARGET_LAPLACE, TARGET_TIME = 1e-10, 1e-5


def base_reflection_time(case, receiver, row: int | None = None) -> float:
    """Arrival at ``receiver`` of the P wave from the load reflected once at ``row`` (default: the rigid
    base; a layer interface reflects too), by vertical travel through the bands at their layers' long-wave
    c_P (down from the surface to ``row``, up to the receiver's row): a marker for the figure, not a bound.
    Dimensionless time.

    >>> import hexbem
    >>> case = hexbem.load_case(hexbem.shipped_case_path(LAYER_CASE))
    >>> round(base_reflection_time(case, (0, 0)), 1)      # 2 · 16 · (√3/2) / √(3/8)
    45.3
    """
    lay = case.layering
    row = lay.depth if row is None else int(row)
    band = lay.band_layer(row)
    slow = np.array([1.0 / lay.layers[k].wave_speeds[0] for k in band]) * (math.sqrt(3.0) / 2.0)
    return float(slow.sum() + slow[int(receiver[1]):].sum())


def _side_window(case, receiver, fixed_N: int) -> float:
    """The end of the fixed reference's window at ``receiver``: its side edges' first answer at the report's
    :data:`~hexbem.metrics.REFLECTION_SPEED` scaled to the fastest layer."""
    return reflection_time(case.load.particle, receiver, fixed_N, 0.0, REFLECTION_SPEED * case.layering.speed_ratio)


def layered_section(s: Study, lin: LinearRuns) -> str:
    """Run (or reuse) the section's runs and return its Markdown (the module docstring says what it holds)."""
    from .case import load_case

    plan, runner, lrec = s.plan, s.runner, s.lrec
    N, t_end = plan.N_small, plan.t_end
    cases = {name: load_case(s.cases_dir / name) for name in (LAYER_CASE, TWO_LAYER_CASE)}
    rows = []
    # ---- Laplace domain
    omega = np.linspace(plan.omega[0], plan.omega[1], max(20, plan.n_omega // 4))
    for name, case in cases.items():
        lap = runner.cached(f"laplace-layered-{name}-N{N}", {"N": N, "receivers": lrec, "omega": omega.tolist(),
                                                             "sigma": SIGMA, "case": case.raw},
                            lambda c=case: laplace_comparison(c, N, lrec, omega, sigma=SIGMA), roots=LAPLACE_CODE)
        err = laplace_errors(lap["bkv"], lap["half"], lrec)
        worst = max(e for v in err.values() for e in v if e is not None)
        rows.append(("Laplace domain: BKV with the layered boundary vs the layered Green's function", name, "all",
                     worst, TARGET_LAPLACE, f"s = {SIGMA:g} + iΩ, Ω ∈ [{omega[0]:g}, {omega[-1]:g}] ({len(omega)})",
                     f"`python -m hexbem.validate laplace {display_path(s.cases_dir / name)} --N {N} --receivers "
                     + " ".join(f"{m},{n}" for m, n in lrec) + f" --omega {omega[0]:g} {omega[-1]:g} {len(omega)} "
                     f"--sigma {SIGMA:g}`"))
    # ---- linear time domain: bem against the wide fixed reference on the same base
    two, two_data = cases[TWO_LAYER_CASE], cases[TWO_LAYER_CASE].raw
    windows = {r: _side_window(two, r, plan.fixed_N_layered) for r in lrec}
    t_fix = min(t_end, math.ceil(max(windows.values())) + 2.0)
    base = size_overrides(plan, two_data, N, t_end)
    r_bem = runner.run(RunSpec("layered-linear-bem", TWO_LAYER_CASE, drop_unchanged(base, two_data),
                               "two layers on a rigid base, with the boundary"))
    fixed = combine(size_overrides(plan, two_data, N, t_fix),
                    {"boundary": {"kind": "fixed", "fixed_N": plan.fixed_N_layered}})
    r_fix = runner.run(RunSpec(f"layered-linear-fixed{plan.fixed_N_layered}", TWO_LAYER_CASE,
                               drop_unchanged(fixed, two_data),
                               f"two layers to fixed sides at N = {plan.fixed_N_layered}, same base"))
    layer_lin = combine(size_overrides(plan, cases[LAYER_CASE].raw, N, t_end),
                        {"nonlinearity": {"enabled": False, "geometry": "linear"}, "load": {"amplitude": 1e5},
                         "lattice": {"perturbation": 0.0, "match_N": 0}})
    r_layer = runner.run(RunSpec("layered-linear-16rows", LAYER_CASE, drop_unchanged(layer_lin, cases[LAYER_CASE].raw),
                                 "16-row layer on a rigid base, linear, 0.1 MN (the figure)"))
    # ---- nonlinear: the 2 MN layer case, N small against N large confined to N small
    nl_data = cases[LAYER_CASE].raw
    o_small = combine(size_overrides(plan, nl_data, N, t_end), plan.nonlinear_overrides)
    o_large = combine(size_overrides(plan, nl_data, plan.N_large, t_end), plan.nonlinear_overrides,
                      {"nonlinearity": {"radius": N}})
    r_small = runner.run(RunSpec(f"layered-2MN-N{N}", LAYER_CASE, drop_unchanged(o_small, nl_data),
                                 "16-row layer, 2 MN, nonlinear"))
    r_large = runner.run(RunSpec(f"layered-2MN-N{plan.N_large}-confined{N}", LAYER_CASE,
                                 drop_unchanged(o_large, nl_data),
                                 f"the same system at N = {plan.N_large}, nonlinearity inside N = {N}"))
    c_fix = compare_runs(r_bem.ds, r_fix.ds, lrec, windows)
    reflections = {r: base_reflection_time(two, r) for r in lrec}
    for r in lrec:
        e, tl = c_fix[r]
        rows.append((f"linear: bem vs fixed N = {plan.fixed_N_layered} on the same base", TWO_LAYER_CASE,
                     receiver_label(r), e, TARGET_TIME,
                     f"[0, {tl:.1f}] (before the side edges answer; base reflections from t ≈ {reflections[r]:.1f}, "
                     f"{'two' if tl >= 2 * reflections[r] else '**fewer than two**'} in the window)",
                     f"`{COMPARE} {display_path(r_bem.path)} {display_path(r_fix.path)} --receivers {r[0]},{r[1]} "
                     f"--t-max {windows[r]:.2f}`"))
    c_nl = compare_runs(r_small.ds, r_large.ds, lrec)
    for r in lrec:
        rows.append((f"nonlinear 2 MN: N = {N} vs N = {plan.N_large} confined to N = {N} (same system)", LAYER_CASE,
                     receiver_label(r), c_nl[r][0], TARGET_TIME,
                     f"[0, {c_nl[r][1]:.1f}], {r_small.ds.sizes['event']} / {r_large.ds.sizes['event']} events",
                     f"`{COMPARE} {display_path(r_small.path)} {display_path(r_large.path)} --receivers {r[0]},{r[1]}`"))
    for label, group, target in (("Laplace domain", [r for r in rows if r[4] == TARGET_LAPLACE], TARGET_LAPLACE),
                                 ("time domain, linear and nonlinear", [r for r in rows if r[4] == TARGET_TIME],
                                  TARGET_TIME)):
        s.rep.headline.append((f"Layered far field, {label}: worst rel. difference", max(r[3] for r in group), target,
                               "the section Layered far field"))
    fig = s.rep.figure(_figure(lin.bem, r_layer, r_bem, cases, lrec, s.lin_case.medium), "layered-receivers.png")
    L = ["Soil layers on a rigid base (the paper's Section 5: a finite far field whose bottom reflects): "
         f"`{display_path(s.cases_dir / LAYER_CASE)}` ({cases[LAYER_CASE].layering.describe()}) and "
         f"`{display_path(s.cases_dir / TWO_LAYER_CASE)}` ({cases[TWO_LAYER_CASE].layering.describe()}, E and 4E), "
         f"at N = {N}, t ≤ {t_end:g}. The layered Green's function closes each Fourier chain at the base. The "
         f"16-row layer runs on the modal fit (kernel = \"{cases[LAYER_CASE].boundary.kernel}\"; one damping ratio "
         "in one layer is proportional damping), the two layers on the direct kernel (kernel = "
         f"\"{cases[TWO_LAYER_CASE].boundary.kernel}\", which inverts β(s) on the Bromwich line; their C_e/K_e "
         "differ, so no modal fit). Their checks against a brute-force strip, the far "
         "field's lattice integrated in time and the half-plane are in `tests/test_layers.py`, "
         "`tests/test_layered_kernel.py`, `tests/test_layered_modal.py` (README, \"Layered soil on a rigid base\").", "",
         "| comparison | case | receiver | measured | target | window | reproduce |",
         "| --- | --- | --- | --- | --- | --- | --- |"]
    for what, case, rec, e, target, window, cmd in rows:
        L.append(f"| {what} | {case} | {rec} | {e:.2e} | {target:g} {'✓' if e <= target else '✗'} | {window} | {cmd} |")
    L += ["", fig]
    return "\n".join(L)


def _interfaces(case) -> list[int]:
    """The rows of a layered case's interfaces between its layers (not its base)."""
    rows = np.cumsum([layer.rows for layer in case.layering.layers[:-1]])
    return [int(r) for r in rows]


def _figure(half, layer, two, cases, lrec, medium):
    """u_z(0, 0) and u(8, 4) of the linear runs on the half-plane, the 16-row layer and the two layers, with
    the base reflection's arrival marked."""
    from matplotlib.figure import Figure

    from .figures import Plot

    fig = Figure(figsize=(9.0, 7.5), layout="constrained")
    axes = fig.subplots(3, 1, squeeze=False)[:, 0]
    runs = (("half-plane", half, None, "k", ""),
            ("16-row layer, rigid base", layer, cases[LAYER_CASE], "tab:blue", "16-row layer"),
            ("two layers (E, 4E), rigid base", two, cases[TWO_LAYER_CASE], "tab:red", "two layers"))
    panels = ((lrec[0], 1), (lrec[1], 0), (lrec[1], 1))
    for ax, (r, c) in zip(axes, panels):
        for label, run, case, colour, short in runs:
            u = receiver_series(run.ds, r)[:, c]
            ax.plot(run.ds.time.values, u / max(float(np.abs(u).max()), 1e-300), color=colour, lw=1.3, label=label)
            if case is not None:
                ax.axvline(base_reflection_time(case, r), color=colour, ls=":", lw=1.2,
                           label=f"base reflection, {short}")
                for row in _interfaces(case):
                    ax.axvline(base_reflection_time(case, r, row), color=colour, ls="--", lw=0.9,
                               label=f"interface (row {row}) reflection, {short}")
        ax.set_ylabel(f"u_{'xz'[c]}{tuple(r)} / max")
        ax.set_xlabel("t (units of 1/ω0)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_title("the same 0.1 MN pulse on three media: the half-plane and two layered media on bedrock")
    t_ms = medium.scale("time") * 1e3
    two = cases[TWO_LAYER_CASE]
    caption = ("**Layered far field.** The vertical displacement of (0, 0) and the displacement of "
               f"{tuple(lrec[1])}, each normalised by its maximum, for the half-plane (linear case), the 16-row "
               "layer and the two layers on a rigid base, all linear under the same pulse. The dotted lines mark "
               "the one-dimensional arrival of the P wave reflected by the base (t ≈ "
               + ", ".join(f"{base_reflection_time(cases[n], lrec[0]):.1f}" for n in (LAYER_CASE, TWO_LAYER_CASE))
               + " at (0, 0)), the dashed line that of the reflection from the two-layer medium's interface (t ≈ "
               + ", ".join(f"{base_reflection_time(two, lrec[0], row):.1f}" for row in _interfaces(two))
               + f"); one time unit is {t_ms:.3g} ms. Look for: the 16-row layer leaves the half-plane's curve at "
               "its base reflection, the two-layer medium already at its interface's; and on bedrock the motion "
               "rings instead of dying out: below the first cut-off nothing radiates and only damping removes "
               "energy.")
    return Plot(fig, caption)
