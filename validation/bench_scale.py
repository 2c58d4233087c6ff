"""Benchmark of how hexbem's cost grows with the near field: the modal fit, the run, and the run with Γ fixed.

Usage::

    python validation/bench_scale.py [--N 8 12 24 48] [--t-end 200] [--repeat 3] [--store DIR]
                                     [--linear-solver auto|reduced|superlu]

For each N it takes ``cases/nonlinear-N{N}-2MN`` (matched inside N = 8, 2 MN, the recursive far field) and
measures, each in its own subprocess so that its peak resident memory is its own:

* the modal fit of the half-plane for the window t_end, in a fresh far-field store (``--store``, default a
  temporary directory: nothing cached), its wall time, peak memory, blocks and number of modes;
* the run with that fit (loaded from the store), to t_end: wall time, peak memory, IDA steps, Jacobians and
  LU factorisations (with the "reduced" linear solver an LU serves several Jacobians; hexbem.solver) and
  events;
* the same near field with Γ held fixed (``kind = "fixed"``, ``fixed_N = N``): the boundary overhead is
  the ratio of the two run times.

This machine's speed drifts by ±20 % within minutes, so one pair of runs does not measure the overhead: the
two configurations run ``--repeat`` times (default 3) each, interleaved ABBA, and the table gives the median
run times and the median (range) of the per-pair ratios. Steps, Jacobians and events are those of the first
run (the runs are deterministic; their counts repeat exactly).

Then the growth exponent of each against the number of particles, the slope of a least-squares fit of
log(cost) on log(particles) over the measured N (two N give the exponent between them). The table
lists the machine, its load and the command. Children run with one BLAS thread except the fit's
(``OPENBLAS_NUM_THREADS`` unset: the fit's eigen-solves use two threads, hexbem.modal).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_run import run_one  # noqa: E402  (the run child and its case variants, shared with bench_run)

FIT_CHILD = r"""
import json, os, resource, sys, time
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
from hexbem.case import load_case
from hexbem.modalstore import modal_fit_for_case
case = load_case(sys.argv[1])
t0 = time.perf_counter()
fit = modal_fit_for_case(case, float(sys.argv[2]))
wall = time.perf_counter() - t0
print(json.dumps({"wall": wall, "origin": fit.info["origin"], "blocks": fit.blocks, "modes": fit.n_poles,
                  "error_t": fit.error_t, "lanczos": fit.info.get("time_lanczos"),
                  "eigen": fit.info.get("time_eigh"), "estimate": fit.info.get("time_estimate"),
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def fit_one(case_dir: Path, t_end: float, env: dict) -> dict:
    out = subprocess.run([sys.executable, "-c", FIT_CHILD, str(case_dir), str(t_end)], capture_output=True,
                         text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def exponent(xs, ys) -> float:
    """Least-squares slope of log y on log x (nan with fewer than two points)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y and y > 0]
    if len(pts) < 2:
        return float("nan")
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sum((p[0] - mx) ** 2 for p in pts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", nargs="+", type=int, default=[8, 12, 24, 48], help="near-field dimensions")
    parser.add_argument("--t-end", type=float, default=200.0, help="simulated time and fit window (default 200)")
    parser.add_argument("--store", default=None, help="far-field store for the fits (default: a fresh temporary one)")
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs of each of the bem and Γ-fixed configurations, interleaved (default 3)")
    parser.add_argument("--linear-solver", choices=("auto", "reduced", "superlu"), default=None,
                        help="the runs' [solver] linear_solver (default: the case's, i.e. auto)")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat: must be at least 1, got {args.repeat}")
    for N in args.N:
        if not (ROOT / "cases" / f"nonlinear-N{N}-2MN" / "case.toml").is_file():
            parser.error(f"--N: no case cases/nonlinear-N{N}-2MN/case.toml (shipped: N = 8, 12, 24, 48)")
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, load average at start {os.getloadavg()[0]:.1f}")
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    print()
    cols = ("N", "particles", "fit (s)", "fit Lanczos / eigen / estimate (s)", "fit peak (MB)", "blocks", "modes",
            "run (s)", "run peak (MB)", "steps", "Jacobians / LUs", "events", "fixed at Γ (s)", "fixed steps",
            "fixed Jacobians / LUs", "overhead, median (range)", "energy residual (bem run)")
    print("| " + " | ".join(cols) + " |")
    print("| --- " * len(cols) + "|")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(args.store) if args.store else Path(tmp) / "store"
        for N in args.N:
            name = f"nonlinear-N{N}-2MN"
            env = dict(os.environ, HEXBEM_CACHE_DIR=str(store))      # the fit goes to the store, the runs read it
            env.pop("OPENBLAS_NUM_THREADS", None)
            f = fit_one(ROOT / "cases" / name, args.t_end, env)
            bem, fixed = [], []
            for k in range(args.repeat):
                # ABBA: repetition k runs the pair in the order bem, fixed for even k and fixed, bem for odd k,
                # so that a drift of the machine's speed over the pair cancels in the median ratio.
                pair = [(bem, 'kind = "bem"\nkernel = "recursive"'), (fixed, f'kind = "fixed"\nfixed_N = {N}')]
                for out, boundary in (pair if k % 2 == 0 else pair[::-1]):
                    out.append(run_one(name, boundary, args.t_end, linear_solver=args.linear_solver, store=store))
            ratios = sorted(b["wall"] / x["wall"] for b, x in zip(bem, fixed))
            r = dict(bem[0], wall=statistics.median(b["wall"] for b in bem),
                     peak_mb=max(b["peak_mb"] for b in bem))
            x = dict(fixed[0], wall=statistics.median(x["wall"] for x in fixed))
            overhead = f"{statistics.median(ratios):.2f}" + (
                f" ({ratios[0]:.2f}–{ratios[-1]:.2f})" if len(ratios) > 1 else "")
            row = dict(N=N, particles=r["particles"], fit=f["wall"], fit_peak=f["peak_mb"], run=r["wall"],
                       run_peak=r["peak_mb"], steps=r["steps"], jac=r["jacobians"], events=r["events"],
                       fixed=x["wall"], fixed_steps=x["steps"], fixed_jac=x["jacobians"])
            rows.append(row)
            split = " / ".join(f"{f[k]:.1f}" for k in ("lanczos", "eigen", "estimate"))
            print(f"| {N} | {r['particles']} | {f['wall']:.1f}{'' if f['origin'] == 'computed' else ' (reused)'} "
                  f"| {split} | {f['peak_mb']:.0f} | {f['blocks']} | {f['modes']} | {r['wall']:.1f} | "
                  f"{r['peak_mb']:.0f} | {r['steps']} | {r['jacobians']} / {r['factorizations']} | {r['events']} | "
                  f"{x['wall']:.1f} | {x['steps']} | {x['jacobians']} / {x['factorizations']} | "
                  f"{overhead} | {r['balance']:.1e} |", flush=True)
    if len(rows) >= 2:
        p = [r["particles"] for r in rows]
        print()
        print("growth exponent against the number of particles (slope of log cost on log particles, "
              f"N = {', '.join(str(r['N']) for r in rows)}):")
        print("| fit time | fit memory | run time | run memory | steps | Jacobians | fixed-at-Γ time |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        print("| " + " | ".join(f"{exponent(p, [r[k] for r in rows]):.2f}" for k in
                                ("fit", "fit_peak", "run", "run_peak", "steps", "jac", "fixed")) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
