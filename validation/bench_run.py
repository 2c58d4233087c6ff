"""Benchmark of time-domain runs: wall time, cost per simulated time, events and peak memory.

Usage::

    python validation/bench_run.py [--quick] [--t-end T] [--far-field half-plane|finite]
                                   [--kernels direct recursive] [--cases ...] [--N 8 12] [--big]

For each case it runs the ``bem`` boundary with each far-field representation (``direct``: the
sampled kernel and the history convolution; ``recursive``: the modal far field), and the same near
field with Γ held fixed (``fixed_N = N``): the boundary overhead is the ratio of the two wall times.
``--big`` adds a big fixed lattice (``fixed_N = 45``). Each configuration runs once to t_end in its
own subprocess, so that its peak resident memory is its own; the wall time to t = 50, 100 and 200 and
the cost per simulated time unit between them (flat = a cost per step independent of the history)
come from that one run. ``setup`` is the far field's kernel or modal fit (computed once and then
reused from the far-field store, hexbem.cache); the run's wall time includes it only when it had to be computed.
The direct kernel of N = 24 to t = 200 would take 2 GB on its own and is skipped unless named with
``--kernels direct --cases nonlinear-N24-2MN``. The table lists the machine, its load and the command.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, os, resource, sys, time
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from hexbem.case import load_case
from hexbem.simulation import far_field_kernel, simulate
case = load_case(sys.argv[1])
t_end = float(sys.argv[2])
t0 = time.perf_counter()
if case.boundary.kind == "bem":
    far_field_kernel(case, t_end)        # computed and stored, or loaded: the one-off setup
setup = time.perf_counter() - t0
marks = {}
def progress(t, n_events):
    for m in (50.0, 100.0, 200.0):
        if t >= m - 1e-9 and m not in marks:
            marks[m] = time.perf_counter() - t0
t0 = time.perf_counter()
ds, hist = simulate(case, t_end=t_end, progress=progress)
wall = time.perf_counter() - t0
print(json.dumps({"wall": wall, "setup": setup, "marks": marks, "complete": hist.complete,
                  "events": hist.stats["events"], "steps": hist.stats["steps"],
                  "jacobians": hist.stats["jacobian_evaluations"], "factorizations": hist.stats["factorizations"],
                  "linear_iterations": hist.stats["linear_iterations"],
                  "balance": ds.attrs["energy_balance_residual"], "particles": int(ds.sizes["particle"]),
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _with_linear_solver(text: str, linear_solver: str) -> str:
    """The case text with ``[solver] linear_solver`` set (hexbem.solver.LINEAR_SOLVERS)."""
    text = re.sub(r'(?m)^linear_solver = .*$', "", text)
    if re.search(r"(?m)^\[solver\]$", text):
        return re.sub(r"(?m)^\[solver\]$", f'[solver]\nlinear_solver = "{linear_solver}"', text)
    return text + f'\n[solver]\nlinear_solver = "{linear_solver}"\n'


def run_one(case_name: str, boundary: str, t_end: float, N: int | None = None,
            linear_solver: str | None = None, store=None) -> dict:
    """Run a variant of ``cases/<case_name>`` (its boundary lines replaced by ``boundary``) to ``t_end`` in a child
    process with one BLAS thread, its far field from the far-field store ``store`` (default: the environment's);
    returns the child's measurements."""
    src = ROOT / "cases" / case_name
    text = (src / "case.toml").read_text()
    if N is not None:
        text = re.sub(r"(?m)^N = \d+.*$", f"N = {N}", text)
        text = re.sub(r"(?m)^\[nonlinearity\]$", "[nonlinearity]\nradius = 8", text)
    text = re.sub(r'(?m)^kernel = "(direct|recursive)".*$', "", text)     # the variant sets its own
    text = re.sub(r'(?m)^kind = "bem".*$', boundary, text)
    if linear_solver is not None:
        text = _with_linear_solver(text, linear_solver)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / case_name
        d.mkdir()
        (d / "case.toml").write_text(text)      # its far field comes from the shared far-field store
        env = dict(os.environ, OMP_WAIT_POLICY="PASSIVE", OPENBLAS_NUM_THREADS="1")
        if store is not None:
            env["HEXBEM_CACHE_DIR"] = str(store)
        out = subprocess.run([sys.executable, "-c", CHILD, str(d), str(t_end)], capture_output=True, text=True,
                             env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="cases/nonlinear-N8-2MN only, to t = 20")
    parser.add_argument("--t-end", type=float, default=None, help="simulated time (default 200, quick 20)")
    parser.add_argument("--far-field", default="half-plane", choices=("half-plane", "finite"))
    parser.add_argument("--cases", nargs="+", default=None, help="case names under cases/")
    parser.add_argument("--big", action="store_true", help="add the big fixed lattice (fixed_N = 45)")
    parser.add_argument("--N", nargs="+", type=int, default=None,
                        help="run each case at these near-field dimensions instead of its own (its nonlinearity "
                             "then stays confined to N = 8, as in the report's same-system pairs)")
    parser.add_argument("--kernels", nargs="+", default=None, choices=("direct", "recursive"),
                        help="far-field representations to time (default both; recursive only for N = 24)")
    args = parser.parse_args(argv)
    t_end = args.t_end or (20.0 if args.quick else 200.0)
    cases = args.cases or (["nonlinear-N8-2MN"] if args.quick else
                           ["nonlinear-N8-2MN", "nonlinear-N12-2MN", "nonlinear-N24-2MN"])
    for name in cases:
        if not (ROOT / "cases" / name / "case.toml").is_file():
            parser.error(f"--cases: no case file cases/{name}/case.toml")
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, load average at start {os.getloadavg()[0]:.1f}")
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    print()
    marks = [m for m in (50.0, 100.0, 200.0) if m < t_end] + [t_end]
    print("| case | boundary | t_end | setup (s) | " + " | ".join(f"wall to t = {m:g} (s)" for m in marks)
          + " | wall per unit t: " + ", ".join(f"[{a:g}, {b:g}]" for a, b in zip([0.0] + marks[:-1], marks))
          + " (s) | steps | events | Jacobians | energy residual | peak RSS (MB) |")
    print("| --- " * (10 + len(marks)) + "|")
    runs = [(name, None) for name in cases] if not args.N else [(name, N) for name in cases for N in args.N]
    for name, N_set in runs:
        N = N_set or int(name.split("-N")[1].split("-")[0])
        label_case = name if N_set is None else f"{name} at N = {N}"
        far = f'far_field = "{args.far_field}"' + (f"\nfar_field_N = {2 * N}" if args.far_field == "finite" else "")
        kernels = args.kernels or (["recursive"] if N >= 24 else ["direct", "recursive"])
        layered = "[[medium.layers]]" in (ROOT / "cases" / name / "case.toml").read_text()
        far_label = "layered" if layered and args.far_field == "half-plane" else args.far_field
        variants = [(f"bem {far_label}, {k}", f'kind = "bem"\n{far}\nkernel = "{k}"') for k in kernels]
        variants.append(("fixed at Γ", f'kind = "fixed"\nfixed_N = {N}'))
        if args.big:
            variants.append(("big fixed N = 45", 'kind = "fixed"\nfixed_N = 45'))
        walls = {}
        for label, boundary in variants:
            r = run_one(name, boundary, t_end, N_set)
            walls[label] = r["wall"]
            at = [r["marks"].get(str(m)) for m in marks[:-1]] + [r["wall"]]
            per = [(b - a) / (mb - ma) if a is not None and b is not None else float("nan")
                   for a, b, ma, mb in zip([0.0] + at[:-1], at, [0.0] + marks[:-1], marks)]
            print(f"| {label_case} | {label} | {t_end:g} | {r['setup']:.1f} | "
                  + " | ".join("—" if a is None else f"{a:.1f}" for a in at) + " | "
                  + ", ".join(f"{x:.2f}" for x in per)
                  + f" | {r['steps']} | {r['events']} | {r['jacobians']} | {r['balance']:.1e} | "
                  f"{r['peak_mb']:.0f} |", flush=True)
        for label, _ in variants:
            if label.startswith("bem"):
                print(f"| {label_case} | overhead of {label} (bem / fixed at Γ, wall of the runs) | | | "
                      f"{walls[label] / walls['fixed at Γ']:.2f} |" + " |" * (len(marks) + 5), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
