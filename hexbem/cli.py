"""Command-line interface: ``hexbem info CASE``, ``hexbem plot-lattice CASE``, ``hexbem run CASE``.

Errors in case files and arguments are printed as one line, without a
traceback, and give exit status 2. ``run`` prints the results file's ``energy_warning`` and
``interpenetration_warning`` (:mod:`hexbem.diagnostics`) to stderr as ``hexbem: warning: …``, also
with ``--quiet``; they do not change the exit status.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
from collections import Counter
from pathlib import Path

# SuperLU_MT's OpenMP workers spin-wait under contention (PRACTICE.md), and multi-threaded OpenBLAS
# on hexbem's small dense blocks (n ≤ 150) was measured 5–100× slower than one thread when the machine
# is busy; both are set before numpy or the solver load.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from . import __version__  # noqa: E402
from .case import CaseError, load_case  # noqa: E402
from .geometry import CELL_CONFIGURATIONS  # noqa: E402
from .progress import FarFieldProgress, RunProgress, choose_mode  # noqa: E402


def _layer_lines(case) -> list[str]:
    """``hexbem info``'s lines on a layered medium: each layer in SI and in the top layer's units, its wave
    speeds and quarter-wave frequencies, and the lattice's first cut-offs on a rigid base."""
    lay = case.layering
    if lay is None:
        return []
    med = case.medium
    w0, ell = med.omega0, med.spacing
    lines = [f"layers          {lay.describe()}; units of the top layer"]
    top = 0
    for k, (layer, si) in enumerate(zip(lay.layers, case.layers_si)):
        cp, cs = layer.wave_speeds
        rows = f"rows {top}–{top + layer.rows}" if layer.rows else f"rows {top}–∞"
        line = (f"  layer {k + 1}       {rows}: ρ = {si['density']:g} kg/m³ ({layer.density:g}), E = "
                f"{si['youngs_modulus']:g} Pa ({layer.stiffness:g}), ζ = {layer.damping_ratio:g} (C_e/K_e = "
                f"{2 * layer.loss:.4g}/ω0); c_P = {cp * ell * w0:.4g} m/s ({cp:.4g}), c_S = {cs * ell * w0:.4g} m/s "
                f"({cs:.4g})")
        if layer.rows:
            H = layer.rows * math.sqrt(3.0) / 2.0
            f = [c * math.pi / (2.0 * H) for c in (cs, cp)]
            line += (f"; quarter-wave S {f[0] * w0 / (2 * math.pi):.4g} Hz ({f[0]:.4g}), "
                     f"P {f[1] * w0 / (2 * math.pi):.4g} Hz ({f[1]:.4g})")
            top += layer.rows
        lines.append(line)
    if lay.rigid:
        c = lay.cutoffs(3)
        lines.append(f"rigid base      row {lay.depth} ({lay.depth * math.sqrt(3) / 2 * ell:.4g} m) fixed; first "
                     f"cut-offs " + ", ".join(f"{x * w0 / (2 * math.pi):.4g} Hz ({x:.4g})" for x in c)
                     + " (lattice column at κ_x = 0; below the first nothing radiates)")
    if not lay.proportional:
        lines.append("damping         C_e/K_e differs between layers: not proportional, β(s) is computed in s")
    return lines


def _info(args) -> int:
    from .loads import describe_loads

    case = load_case(args.case)
    lat = case.build_lattice()
    med = case.medium
    nl = case.nonlinearity
    counts = Counter(lat.configuration.tolist())
    nonlinear = (~lat.touches_gamma).sum() if nl.enabled else 0
    weak = int((lat.factor < 1).sum())
    t_s = med.to_si(case.time.end, "time")
    lines = [
        f"case            {case.name}  ({case.directory})",
        f"near field      N = {lat.N}: {lat.n_particles} particles "
        f"({lat.n_particles - len(lat.gamma)} free, {len(lat.gamma)} on Γ), {lat.n_bonds} elements",
        f"elements        {nonlinear} BKV (friction + lock), {lat.n_bonds - nonlinear} Kelvin-Voigt"
        f"{' (touching Γ)' if nl.enabled else ''}, {weak} weak (factor "
        f"{', '.join(f'{c.factor:g}' for c in nl.weak_clusters) or '-'})",
        *([f"lock            {_lock_summary(nl)}"] if nl.enabled else []),
        "Γ by cell       " + ", ".join(f"{code} {CELL_CONFIGURATIONS[code]}: {counts.get(code, 0)}"
                                      for code in CELL_CONFIGURATIONS),
        f"perturbation    σ = {lat.sigma:.4g} ℓ, seed {lat.seed}, inside N = {lat.match_N}"
        if lat.sigma > 0 else "perturbation    none (regular lattice)",
        f"medium          ρ = {med.density:g} kg/m³, E = {med.youngs_modulus:g} Pa, ν = 0.25, "
        f"ℓ = {med.spacing:g} m, h = {med.thickness:g} m, ζ = {med.damping_ratio:g}",
        f"lattice         M = {med.particle_mass:.4g} kg, K_e = {med.bond_stiffness:.4g} N/m, "
        f"C_e = {med.bond_damping:.4g} N s/m, ω0 = {med.omega0:.4g} rad/s",
        f"scales          length {med.scale('length'):.4g} m, time {med.scale('time'):.4g} s, "
        f"force {med.scale('force'):.4g} N, energy {med.scale('energy'):.4g} J",
        f"wave speeds     c_P = {med.wave_speeds()['P']:.4g} m/s, c_S = {med.wave_speeds()['S']:.4g} m/s",
        *_layer_lines(case),
        *describe_loads(case),
        f"time            t_end = {case.time.end:g} = {t_s * 1e3:.4g} ms, output every "
        f"{case.time.output_interval:g} ({int(round(case.time.end / case.time.output_interval))} samples)",
        f"boundary        {case.boundary.kind}"
        + (f" (inverse Laplace: {case.boundary.ilt}, kernel {case.boundary.kernel}, "
           f"tolerance {case.boundary.kernel_tolerance:g})" if case.boundary.kind == "bem"
           else f" (Γ of an N = {case.boundary.fixed_N} lattice held fixed)"),
        f"output          receivers {', '.join(f'({m}, {n})' for m, n in case.output.receivers)}; fields "
        f"{', '.join(case.output.variables) or 'none'}",
    ]
    if nl.enabled:
        lines.append(f"nonlinearity    F_cr = {nl.friction_ratio:g} F̂, d_min = {nl.lock_distance:g} d0, "
                     f"K_l = {nl.lock_stiffness_ratio:g} K_e, C_f = {nl.bingham_damping_ratio:g} C_e, "
                     f"{nl.geometry} geometry"
                     + (f"; BKV elements and nonlinear geometry only inside N = {nl.radius} (linear beyond)"
                        if nl.radius and nl.radius < case.lattice.N else ""))
    print("\n".join(lines))
    return 0


def _plot_lattice(args) -> int:
    from .plots import plot_lattice, save_figure

    case = load_case(args.case)
    lat = case.build_lattice()
    fig = plot_lattice(lat, case.load.particle, case.load.direction, case.output.receivers,
                       spacing=case.medium.spacing, title=f"{case.name}: N = {lat.N}, {lat.n_particles} particles")
    out = Path(args.out) if args.out else case.directory / "lattice.png"
    written = save_figure(fig, out)
    if not args.quiet:
        print(f"wrote {written}")
    return 0


def _copy(args) -> int:
    from .atomic import write_text
    from .shipped import shipped_case_path

    try:
        source = shipped_case_path(args.name) / "case.toml"
    except KeyError as exc:
        raise CaseError(exc.args[0]) from None
    dest = Path(args.dest)
    if (dest / "case.toml").exists():
        raise CaseError(f"{dest / 'case.toml'} exists; hexbem copy does not overwrite a case")
    if dest.exists() and not dest.is_dir():
        raise CaseError(f"{dest} is a file; give a new or empty directory")
    load_case(source.parent)        # the copy must be a valid case wherever it lands
    write_text(dest / "case.toml", f"# Copied from the shipped case {args.name} (hexbem {__version__}).\n"
               + source.read_text())
    if not args.quiet:
        print(f"wrote {dest / 'case.toml'} (a copy of the shipped case {args.name})")
    return 0


def _sweep(args) -> int:
    from .engine import Engine, EngineUnavailable
    from .progress import Reporter
    from .results import read_dataset, write_dataset
    from .sweep import load_sweep, variants
    from .sweepfigures import sweep_figures
    from .sweepsummary import build_summary

    if args.workers is not None and args.workers < 1:
        raise CaseError(f"--workers must be >= 1, got {args.workers}")
    case, spec = load_sweep(args.case, args.file)
    todo = variants(case, spec)           # every variant validated before anything runs
    try:
        import distributed  # noqa: F401
    except ImportError:
        print("hexbem: error: hexbem sweep runs on Dask: pip install 'hexbem[sweep]' (dask, distributed)",
              file=sys.stderr)
        return 2
    out = case.directory / "sweeps" / spec.name
    mode = choose_mode(args.quiet)
    bar = Reporter(f"sweep {spec.name}", len(todo), "variant", mode)
    engine = Engine(out / "runs", store=case.directory / "kernels", workers=args.workers, scheduler=args.scheduler,
                    progress=lambda done, total, note: bar.update(done, note))
    try:
        engine.prepare(todo)
        with engine:
            records = engine.run(todo)
    except EngineUnavailable as exc:
        bar.close()
        print(f"hexbem: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        bar.close()
        finished = len(todo) - len(engine.pending(todo))
        print(f"hexbem: sweep interrupted: {finished} of {len(todo)} variants are complete in {out / 'runs'}; "
              "run the same command again to go on", file=sys.stderr)
        return 130
    bar.close()
    names = [engine.name(v) for v in todo]
    summary = build_summary(spec, todo, out / "runs", names,
                            attrs={"case": case.name, "far_fields_computed": engine.far_fields_computed})
    write_dataset(summary, out / "summary.nc")
    first = next((r for r, rec in zip(names, records) if rec.status == "ok"), None)
    figures = sweep_figures(summary, out / "figures", read_dataset(out / "runs" / f"{first}.nc") if first else None)
    failed = [r for r in records if r.status != "ok"]
    for r in failed:
        print(f"hexbem: variant {r.label} failed: {r.reason}", file=sys.stderr)
    if not args.quiet:
        reused = sum(r.reused for r in records)
        print(f"wrote {out / 'summary.nc'}: {len(records)} variants ({len(records) - len(failed)} ok, {len(failed)} "
              f"failed, {reused} reused from disk), far fields computed {engine.far_fields_computed}, "
              f"{len(figures)} figures in {out / 'figures'}")
    return 1 if failed else 0


def _lock_summary(nl) -> str:
    """One line on the lock rule of a case's nonlinearity section."""
    if nl.lock == "rigid":
        return (f"rigid at d_min = {nl.lock_distance:g} d0, inelastic impact ({nl.impact}), released when the "
                f"contact force turns tensile; hysteresis {nl.hysteresis:g}")
    return (f"spring K_l = {nl.lock_stiffness_ratio:g} K_e at d_min = {nl.lock_distance:g} d0, anchored where each "
            f"lock begins, released at ė ≥ 0; hysteresis {nl.hysteresis:g}")


def _kernel(args) -> int:
    import time

    case = load_case(args.case)
    if case.boundary.kind != "bem" or case.boundary.far_field != "half-plane":
        raise CaseError(f"{case.directory / 'case.toml'}: [boundary] the case has no half-plane far field "
                        f"(kind = {case.boundary.kind!r}, far_field = {case.boundary.far_field!r}); "
                        "hexbem kernel computes the half-plane's (or layered medium's) compliance kernel or modal fit")
    from .simulation import UnsupportedCase, check_layered

    try:
        check_layered(case)
    except UnsupportedCase as exc:
        print(f"hexbem: error: {exc}", file=sys.stderr)
        return 2
    modal = case.boundary.kernel == "recursive"
    progress = FarFieldProgress(case, choose_mode(args.quiet))
    start = time.perf_counter()
    try:
        if modal:
            from .modalstore import modal_fit_for_case

            result = modal_fit_for_case(case, progress=progress)
        else:
            from .kernelstore import kernel_for_case

            result = kernel_for_case(case, progress=progress)
    except ValueError as exc:
        print(f"hexbem: error: {exc}", file=sys.stderr)
        return 1
    finally:
        progress.close()
    wall = time.perf_counter() - start
    if args.quiet:
        return 0
    if modal:
        medium = "" if case.layering is None else f", {case.layering.describe()}"
        print(f"modal fit N = {case.lattice.N}, ζ = {case.medium.damping_ratio:g}{medium}: {len(result.poles)} damped "
              f"oscillators ({result.blocks} Lanczos blocks) for 0 < t ≤ {result.t_window:g}; estimated error "
              f"{result.error_t:.2e} of max|β̈| (tolerance {case.boundary.kernel_tolerance:g}); {wall:.1f} s "
              f"({result.info.get('origin', 'computed')}: {result.info.get('path', '')})")
        return 0
    k = result.kernel
    print(f"kernel N = {case.lattice.N}, ζ = {case.medium.damping_ratio:g}: {len(k.beta)} times, dt = {k.dt:g}, "
          f"t_end = {k.t_max:g}; estimated error {result.error:.2e} of max|β̈| "
          f"(tolerance {case.boundary.kernel_tolerance:g}); {wall:.1f} s"
          + f" ({result.params.get('origin', 'computed')}: {result.params.get('path', '')})")
    return 0


def _run(args) -> int:
    from .results import check_writable, write_dataset
    from .simulation import UnsupportedCase, simulate

    case = load_case(args.case)
    if args.t_end is not None and not args.t_end > 0:
        raise CaseError(f"--t-end must be > 0, got {args.t_end:g}")
    t_end = case.time.end if args.t_end is None else args.t_end
    out = Path(args.out) if args.out else case.directory / "results" / f"{case.name}.nc"
    try:   # before the run, so that a bad path loses nothing
        check_writable(out, "--out", suffixes=(".nc",))
    except ValueError as exc:
        raise CaseError(str(exc)) from None
    mode = choose_mode(args.quiet)
    interrupts = _Interrupts()
    run_progress = _Checked(RunProgress(case.name, t_end, mode), interrupts)
    # simulate closes the far field's display when the far field is done, before the integration starts
    kernel_progress = _Checked(FarFieldProgress(case, mode), interrupts, on_close=interrupts.far_field_done)
    with interrupts.installed():
        try:
            ds, hist = simulate(case, t_end=t_end, progress=run_progress, kernel_progress=kernel_progress)
        except UnsupportedCase as exc:
            print(f"hexbem: error: {exc}", file=sys.stderr)
            return 2
        except ValueError as exc:   # the kernel's accuracy refusal, with its reason
            print(f"hexbem: error: {exc}", file=sys.stderr)
            return 1
        finally:
            kernel_progress.close()
            run_progress.close()
        write_dataset(ds, out)
    # A warning says the run may not mean what it seems, so it is printed even with --quiet; the run itself
    # succeeded (exit status 0 unless it stopped early).
    for key in ("energy_warning", "interpenetration_warning"):
        if key in ds.attrs:
            print(f"hexbem: warning: {ds.attrs[key]}", file=sys.stderr)
    if not hist.complete:
        print(f"hexbem: run stopped: {hist.message}; wrote the {ds.sizes['time']} output times computed so far "
              f"(t = 0..{float(ds.time[-1]):g}) to {out} (marked incomplete)", file=sys.stderr)
        return 130 if "interrupted" in hist.message else 1
    if not args.quiet:
        st = hist.stats
        print(f"wrote {out}: t = 0..{t_end:g}, {st['events']} events, energy-balance residual "
              f"{ds.attrs['energy_balance_residual']:.2e}, min area ratio {ds.attrs['min_area_ratio']:.3g}, "
              f"min length ratio {ds.attrs.get('min_length_ratio', float('nan')):.3g}, {st['wall_time_s']:.1f} s wall")
    return 0


class _Interrupts:
    """Ctrl-C during ``hexbem run``. The first press stops the run, keeping what it computed; later ones, while
    that partial result is assembled and written, only say so (a second quick Ctrl-C must not lose the run).

    While the far field is computed the first press raises ``KeyboardInterrupt`` at once. Once the far field
    is done (``far_field_done``) it is only recorded, and raised at the next output time by :meth:`check`
    (from the run's progress callback, in the solver's own loop): raised at once, it would most often land in
    a residual or Jacobian that SUNDIALS called back, unwinding through IDA's C frames, and one interrupted
    run in ~25 then died of a segmentation fault (seen under load, losing the partial result).
    """

    def __init__(self):
        self.pressed = 0
        self.deferred = False
        self.raised = False

    def handler(self, signum, frame):
        self.pressed += 1
        if self.pressed > 1 or self.raised:
            print("hexbem: saving the results computed so far; please wait", file=sys.stderr)
        elif not self.deferred:
            self.raised = True
            raise KeyboardInterrupt

    def far_field_done(self):
        self.deferred = True

    def check(self):
        if self.pressed and not self.raised:
            self.raised = True
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = signal.signal(signal.SIGINT, self.handler)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)


class _Checked:
    """A progress display whose calls also deliver a recorded Ctrl-C (:meth:`_Interrupts.check`), and whose
    ``close`` can mark the end of the far field's computation (``on_close``)."""

    def __init__(self, progress, interrupts, on_close=None):
        self.progress, self.interrupts, self.on_close = progress, interrupts, on_close

    def __call__(self, *args):
        self.progress(*args)
        self.interrupts.check()

    def close(self):
        self.progress.close()
        if self.on_close is not None:
            self.on_close()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hexbem",
        description="Dynamics of discrete hexagonal lattices with a boundary-element far field.")
    parser.add_argument("--version", action="version", version=f"hexbem {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("info", help="print the lattice summary of a case")
    p.add_argument("case", help="case directory (holding case.toml) or a case.toml file")
    p.set_defaults(func=_info)
    p = sub.add_parser("copy", help="copy a shipped case into a new directory, to start a case of your own")
    p.add_argument("name", help="shipped case: " + ", ".join(_shipped_names()))
    p.add_argument("dest", help="new case directory")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_copy)
    p = sub.add_parser("plot-lattice", help="write a PNG of the lattice with Γ, weak clusters and the load")
    p.add_argument("case", help="case directory (holding case.toml) or a case.toml file")
    p.add_argument("--out", help="PNG path (default: CASE/lattice.png)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_plot_lattice)
    p = sub.add_parser("kernel", help="compute (or reuse) the case's far field: its modal fit (kernel = 'recursive') "
                                      "or its sampled kernels (kernel = 'direct')")
    p.add_argument("case", help="case directory (holding case.toml) or a case.toml file")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=_kernel)
    p = sub.add_parser("run", help="simulate a case in time and write CASE/results/NAME.nc")
    p.add_argument("case", help="case directory (holding case.toml) or a case.toml file")
    p.add_argument("--out", help="netCDF path (default: CASE/results/CASE.nc)")
    p.add_argument("--t-end", type=float, help="end time, dimensionless (default: the case's time.end)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary (warnings are still printed)")
    p.set_defaults(func=_run)
    p = sub.add_parser("sweep", help="run every variant of CASE/sweep.toml on Dask and write "
                                     "CASE/sweeps/NAME/ (runs, summary.nc, figures)")
    p.add_argument("case", help="case directory holding case.toml and sweep.toml")
    p.add_argument("--file", help="the sweep file (default: CASE/sweep.toml)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786 "
                                                          "(default: a local cluster)")
    p.add_argument("--workers", type=int, help="local worker processes, one thread each (default: the cores)")
    p.add_argument("--quiet", action="store_true", help="no progress or summary (failures are still printed)")
    p.set_defaults(func=_sweep)
    from .animation import add_animate_parser
    from .validate import add_validate_parser
    from .resultplots import add_plot_parser

    add_plot_parser(sub)
    add_animate_parser(sub)
    add_validate_parser(sub)
    return parser


def _shipped_names() -> list[str]:
    from .shipped import shipped_cases

    try:
        return shipped_cases()
    except FileNotFoundError:
        return []


def dispatch(parser, argv, errors=(CaseError,)) -> int:
    """Parse ``argv`` and run the chosen sub-command; the ``errors`` print as one line with exit status 2."""
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except errors as exc:
        print(f"hexbem: error: {exc}", file=sys.stderr)
        return 2


def main(argv=None) -> int:
    try:
        status = dispatch(build_parser(), argv)
        sys.stdout.flush()   # a closed pipe is found here, not at interpreter exit
        return status
    except KeyboardInterrupt:
        print("hexbem: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (`hexbem info CASE | head -1`): stop quietly, as Unix tools do.
        # Python would report the failed flush of stdout at exit, so stdout is pointed at /dev/null first.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
