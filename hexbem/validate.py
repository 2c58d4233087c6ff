"""``hexbem validate``: the validation report — the paper's evidence (Figs. 7–9, 11–14), reproduced and measured.

:func:`validate` runs the shipped cases and their variants (or reuses their up-to-date results),
computes every table number, draws every figure (:mod:`hexbem.figures`) and writes
``<out>/README.md`` with the PNGs beside it, all atomically. It reads as the list of the report's
sections: the far field and the Laplace domain (Figs. 7–8, here), the linear time domain (Fig. 9,
:mod:`hexbem.linearstudy`), the nonlinear runs, their comparisons and figures (Figs. 11–14,
:mod:`hexbem.nonlinearstudy`), the realisations (:mod:`hexbem.realisations`), the convergence study
(:mod:`hexbem.convergence`) and the tables of every run (here); what the sections share is a
:class:`hexbem.study.Study`. The pieces they use: :mod:`hexbem.plan` (which runs, at which sizes),
:mod:`hexbem.runner` (running and reusing them), :mod:`hexbem.references` (the Laplace-domain and
inverse-Laplace references), :mod:`hexbem.metrics` (the comparisons), :mod:`hexbem.codeversion` (the
hashes that decide reuse) and :mod:`hexbem.report` (the Markdown).

Runs and reuse
--------------
A run is a shipped case (``cases/…``) or a *variant* of one: the shipped TOML with some keys
overridden, written to ``<out>/runs/<name>/case.toml`` so that ``hexbem run`` reproduces it.
Results go to ``<out>/runs/<name>.nc`` with the attribute ``variant``, the engine's hash
(:func:`hexbem.sweep.variant_name`) of the case file text, end time, hexbem version and
:func:`~hexbem.codeversion.code_version` (a hash of the package sources that determine results). A later
call reuses a results file whose hash matches and that was not interrupted; anything else is recomputed.
The runs go through :class:`hexbem.engine.Engine`, the engine of ``hexbem sweep``: in this process, or
with ``workers > 1`` on a local Dask cluster, each section's runs submitted together. Laplace-domain and
inverse-Laplace references are cached the same way (``.npz``). The far fields of the ``bem`` runs (sampled kernels, modal fits) come from the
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
  the N = 8 region (``nonlinearity.radius = 8``), and the 64 realisations of the shipped sweep.

The ``bem`` runs use the sampled kernel (``kernel = "direct"``), whose time step and accuracy the
convergence study sweeps; the linear case and the confined pairs are run again with the
recursive (modal) far field and compared with the direct runs (``Plan.recursive``).

When the half-plane kernel (:mod:`hexbem.kernel`) cannot be used, the ``bem`` runs use the finite far
field (``far_field = "finite"``) of the same dimension as the big fixed lattice, and the report says
so; when :mod:`hexbem.halfplane` is missing, the inverse-Laplace half-plane reference is left out and
the report says so.

Command line (also ``python -m hexbem.validate``; ``python -m hexbem.report`` is its old name)::

    hexbem validate [--out validation/report] [--quick] [--workers N]
    python -m hexbem.validate compare A.nc B.nc [--receivers 0,0 8,4] [--t-max T]   # B may be "ilt"
    python -m hexbem.validate summary A.nc          # events by transition, energy-balance residual
    python -m hexbem.validate laplace CASE [--N 8] [--receivers 0,0 8,4] [--omega 0.02 2 200]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tomllib
from pathlib import Path

# SuperLU_MT's OpenMP workers spin-wait under contention (PRACTICE.md); set before any solver loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# One BLAS thread: the dense blocks are small and threads contend badly on a busy 2-core machine (effective only
# when this module is imported before numpy, as with ``python -m hexbem.validate``; the CLI sets it too).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from .atomic import write_text  # noqa: E402
from .case import CaseError, load_case  # noqa: E402
from .codeversion import LAPLACE_CODE  # noqa: E402
from .metrics import (TRANSITIONS, compare_runs, compare_series, event_counts, events_beyond,  # noqa: E402
                      receiver_series)
from .plan import Plan, full_plan, quick_plan  # noqa: E402
from .realisations import realisations_section  # noqa: E402
from .references import (Unavailable, halfplane_reference, kernel_error, laplace_comparison,  # noqa: E402
                         laplace_errors, probe_half_plane)
from .report import TARGETS, Report, display_path, receiver_label, render  # noqa: E402
from .results import read_dataset  # noqa: E402
from .runner import Runner, progress_bar  # noqa: E402
from .shipped import cases_root  # noqa: E402
from .study import LinearRuns, NonlinearRuns, Study  # noqa: E402
from .layeredstudy import layered_section  # noqa: E402
from .linearstudy import linear_time_domain  # noqa: E402
from .nonlinearstudy import (confined_rows, nonlinear_figures, nonlinear_notes, nonlinear_rows,  # noqa: E402
                             nonlinear_runs)
from .convergence import convergence_study  # noqa: E402


def validate(out="validation/report", quick: bool = False, progress: bool = True, *, plan: Plan | None = None,
             cases_dir=None, runs_dir=None, workers: int = 1) -> Path:
    """Run (or reuse) everything, write ``<out>/README.md`` and its figures; returns the README path.

    ``plan`` overrides the sizes (:func:`~hexbem.plan.quick_plan` / :func:`~hexbem.plan.full_plan` by default),
    ``cases_dir`` the shipped cases (default :func:`hexbem.shipped.cases_root`: the installed package data, or
    the checkout's ``cases/``; so it runs from any directory), ``runs_dir`` the results cache (default
    ``<out>/runs``), ``workers`` the processes that run the time-domain runs (1: in this process; more: a local
    Dask cluster, :class:`hexbem.engine.Engine`, with each section's runs submitted together).
    """
    wall0 = time.perf_counter()
    plan = plan or (quick_plan() if quick else full_plan())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases_dir = Path(cases_dir) if cases_dir else cases_root()
    runs_dir = Path(runs_dir) if runs_dir else out / "runs"
    rep = Report(out, plan)
    outer = progress_bar(progress, total=8, desc="hexbem validate", unit="stage", position=0)
    runner = Runner(runs_dir, cases_dir, progress=progress, workers=workers)
    quick_flag = " --quick" if plan.mode == "quick" else ""
    cmd_validate = f"hexbem validate --out {display_path(out)}{quick_flag}"

    def stage(name):
        outer.set_description_str(f"hexbem validate: {name}")
        outer.update(1)

    try:
        stage("far field")
        far_field = _far_field(plan, cases_dir, rep, cmd_validate)
        lin_data, _, _ = runner.source_data(plan.linear_case)

        stage("Laplace domain")
        s = Study(plan, runner, rep, progress, cases_dir, far_field, load_case(cases_dir / plan.linear_case),
                   lin_data)
        lap_err, lap_cmd, fig7, fig8 = _laplace_domain(s)

        stage("linear time domain")
        lin = linear_time_domain(s)

        stage("nonlinear runs")
        nl = nonlinear_runs(s)

        stage("nonlinear figures")
        nonlinear_rows(s, nl)
        nl.notes = nonlinear_notes(s, nl)
        confined_rows(s, nl)
        figs_nl, figs13, fig14, large_t = nonlinear_figures(s, nl)

        stage("realisations")
        real_text = (realisations_section(plan, runner, out, cases_dir, far_field, progress)
                     if plan.realisations else "")
        layered_text = layered_section(s, lin) if plan.layered else ""

        stage("convergence")
        conv_text = convergence_study(s, lin) if plan.convergence else ""

        stage("report")
        ev_rows, perm_rows, perm_spacing, kern_rows = _run_tables(s, lin, nl)
        text = render(rep, plan, far_field, cmd_validate, lap_err, lap_cmd, s.lrec, fig7, fig8, lin.fig9, lin.rows,
                      nl.rows, figs_nl, figs13, fig14, ev_rows, kern_rows, conv_text, runner, large_t,
                      time.perf_counter() - wall0, s.same_system, nl.notes, perm_rows, perm_spacing, real_text,
                      layered_text)
        readme = write_text(out / "README.md", text)
    finally:
        runner.close()
        outer.close()
    return readme


# ---- far field ------------------------------------------------------------------------------------

def _far_field(plan: Plan, cases_dir: Path, rep: Report, cmd_validate: str) -> str:
    """The far field of the ``bem`` runs: the plan's; with "auto" the half-plane kernel if it works here, else
    the finite far field (and the report says why)."""
    if plan.far_field != "auto":
        return plan.far_field
    ok, why = probe_half_plane(cases_dir)
    if not ok:
        rep.missing.append(f"The half-plane far-field kernel is not usable here ({why}). Every `bem` run "
                           f"uses the finite far field instead (`far_field = \"finite\"`: the regular "
                           f"lattice out to a fixed edge, exact modal kernel) of the same dimension as the "
                           f"big fixed lattice it is compared with, so the bem-against-fixed comparisons "
                           f"compare identical systems over the whole run and test the time-domain "
                           f"boundary coupling (Eqs. 44–46), not the half-plane kernel. Rerun "
                           f"`{cmd_validate}` once `hexbem.kernel` lands.")
    return "half-plane" if ok else "finite"


# ---- Laplace domain (Figs. 7-8) -------------------------------------------------------------------

def _laplace_domain(s: Study) -> tuple[dict, str, str, str]:
    """The BKV near field with its boundary against the half-plane at s = iΩ: (errors, reproduce command,
    Fig. 7, Fig. 8)."""
    from . import figures as F

    plan, lin_case, lrec = s.plan, s.lin_case, s.lrec
    omega = np.linspace(plan.omega[0], plan.omega[1], plan.n_omega)
    bar = progress_bar(s.progress, total=plan.n_omega, desc="Laplace domain", unit="Ω", leave=False, position=1)

    def lprog(done, total):
        bar.update(done - bar.n)

    try:
        lap = s.runner.cached(f"laplace-N{plan.N_small}", {"N": plan.N_small, "receivers": lrec,
                                                           "omega": omega.tolist(), "case": lin_case.raw},
                              lambda: laplace_comparison(lin_case, plan.N_small, lrec, omega, lprog),
                              roots=LAPLACE_CODE)
    finally:
        bar.close()
    med = lin_case.medium
    lap_err = laplace_errors(lap["bkv"], lap["half"], lrec)
    lap_cmd = (f"python -m hexbem.validate laplace {display_path(s.cases_dir / plan.linear_case)} "
               f"--N {plan.N_small} --receivers {' '.join(f'{m},{n}' for m, n in lrec)} --omega {plan.omega[0]:g} "
               f"{plan.omega[1]:g} {plan.n_omega}")
    fig7 = s.rep.figure(F.fig7_laplace(omega, lap["pulse"], lap["half"][:, 0, 1], lap["bkv"][:, 0, 1],
                                       receiver=lrec[0], medium=med, N=plan.N_small), "fig07-laplace-origin.png")
    fig8 = s.rep.figure(F.fig8_laplace(omega, lap["half"][:, 1], lap["bkv"][:, 1], receiver=lrec[1], medium=med,
                                       N=plan.N_small), "fig08-laplace-receiver.png")
    lap_worst = max(e for v in lap_err.values() for e in v if e is not None)
    s.rep.headline.append(("Laplace domain: max relative difference BKV vs half-plane", lap_worst,
                           TARGETS["laplace"], lap_cmd))
    return lap_err, lap_cmd, fig7, fig8


# ---- tables of every run --------------------------------------------------------------------------

def _run_tables(s: Study, lin: LinearRuns, nl: NonlinearRuns) -> tuple[list, list, float, list]:
    """Rows of the events table (every nonlinear run), the permanent-displacement table (with the spacing ℓ in m)
    and the kernels table (one row per distinct far field)."""
    plan = s.plan
    ev_rows = []
    all_runs = [r for r in s.runner.results.values() if r.case.nonlinearity.enabled]
    for res in all_runs:
        ds = res.ds
        c = event_counts(ds.event_from.values, ds.event_to.values, ds.event_element.values)
        c["beyond"] = (f"{events_beyond(ds, plan.N_small)[0]}" if res.case.lattice.N > plan.N_small
                       or res.case.boundary.kind == "fixed" else "—")
        ev_rows.append((res.name, res.case.lattice.N, res.case.load.amplitude / 1e6, c,
                        f"`python -m hexbem.validate summary {display_path(res.path)}`"))
    perm_rows = [(res.name, res.case.lattice.N, res.case.load.amplitude / 1e6, res.ds,
                  tuple(res.case.load.particle))
                 for amp in nl.amps for res in (nl.runs[("small", amp)], nl.runs[("large", amp)])]
    perm_spacing = nl.runs[("small", nl.amps[0])].case.medium.spacing
    kern_rows = []
    seen = set()
    for res in [lin.bem] + [nl.runs[(size, a)] for size in ("small", "large") for a in nl.amps]:
        key = (res.case.lattice.N, res.case.boundary.far_field, res.case.boundary.far_field_N)
        if key in seen:
            continue
        seen.add(key)
        err, how = kernel_error(res)
        kern_rows.append((res.name, res.case.lattice.N, res.case.boundary.far_field, err, how))
    return ev_rows, perm_rows, perm_spacing, kern_rows


# ---- command line ---------------------------------------------------------------------------------

def add_validate_parser(subparsers):
    """Add ``validate`` to an argparse subparsers object (``hexbem validate``)."""
    p = subparsers.add_parser("validate", help="run (or reuse) the validation cases and write the report")
    p.add_argument("--out", default="validation/report", help="report directory (default validation/report)")
    p.add_argument("--quick", action="store_true", help="reduced sizes (N = 4 vs 6, t <= 30): a few minutes")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="run the time-domain runs on a local Dask cluster of N processes (default 1: in this "
                        "process); needs hexbem[sweep]")
    p.set_defaults(func=run_validate)
    return p


def run_validate(args) -> int:
    """Entry point of ``hexbem validate``: writes the report, prints its path and headline numbers (nothing with
    ``--quiet``); exit status 1 when a headline target is missed."""
    start = time.perf_counter()
    if args.workers < 1:
        raise CaseError(f"--workers must be >= 1, got {args.workers}")
    if args.workers > 1:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise CaseError("--workers > 1 runs on Dask: pip install 'hexbem[sweep]' (dask, distributed)") from None
    try:
        readme = validate(out=args.out, quick=args.quick, progress=not args.quiet, workers=args.workers)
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
            print(f"{receiver_label(r)}: rel. L2 = {e:.3e} over [0, {tl:.2f}]")
        return 0
    b = read_dataset(args.b)
    c = compare_runs(a, b, receivers, args.t_max)
    for r in receivers:
        print(f"{receiver_label(r)}: rel. L2 = {c[r][0]:.3e} over [0, {c[r][1]:.2f}]")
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
    r = laplace_comparison(case, args.N or case.lattice.N, receivers, omega, sigma=args.sigma)
    errors = laplace_errors(r["bkv"], r["half"], receivers)
    for rec in receivers:
        for c, comp in enumerate("xz"):
            e = errors[tuple(rec)][c]
            print(f"{receiver_label(rec)} {comp}: " + ("zero in both (symmetry)" if e is None else
                                            f"max relative difference {e:.3e}"))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hexbem.validate", description=__doc__.splitlines()[0])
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
    p = sub.add_parser("laplace", help="Laplace-domain BKV vs half-plane (or the case's layers) at s = σ + iΩ")
    p.add_argument("case")
    p.add_argument("--N", type=int, help="near-field dimension (default the case's)")
    p.add_argument("--receivers", nargs="+", default=["0,0", "8,4"])
    p.add_argument("--omega", nargs=3, default=["0.02", "2", "200"], metavar=("MIN", "MAX", "COUNT"))
    p.add_argument("--sigma", type=float, default=0.0, help="Re s (default 0; a layered medium needs > 0)")
    p.set_defaults(func=_cmd_laplace)
    from .cli import dispatch

    return dispatch(parser, argv, (CaseError, Unavailable, KeyError))


if __name__ == "__main__":
    sys.exit(main())
