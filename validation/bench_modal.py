"""Benchmark: the modal (recursive) half-plane far field, hexbem.modal.modal_fit.

For each N (default 8 and 12; ``--N 24`` adds it) and window t_w = 100, 200 (ζ = 0.2, tol = 1e-8)
prints: the quadrature blocks k, the number of poles P (= rank-one components, k·n), the fit's own
estimates error_t and error_s (k against k − 4 blocks), the achieved errors

* in t: max over 0 < t ≤ t_w of |β̈_fit − β̈_direct| / max|β̈_direct|, against
  :func:`hexbem.kernel.compute_kernel` to t = 200 (dt = 0.05, tol = 1e-8; its own estimate printed too);
* in s: max over :func:`hexbem.modal.check_points` of |β_fit(s) − β(s)| / max|β(s)| against
  :func:`hexbem.boundary.compliance`;

and the fit's wall time split into Lanczos (sparse products), eigh (dense, per parity) and the estimate.
Then, for the first N, a convergence table over k (fixed blocks): P against the achieved β̈ error to
t = 100 and 200. ``--run`` adds the end-to-end check: a linear-N8-like bem run (cases/linear-N8's
medium, load and solver; t_end = ``--run-end``, default 50) with ``kernel = "recursive"`` against
``kernel = "direct"``, relative L2 of the displacement history at (0, 0) and (8, 4).

Run:  nice -n 5 /work/venv/bin/python validation/bench_modal.py [--N 8 12] [--windows 100 200] [--t-ref 200]
          [--no-ladder] [--run [--run-end 50]]
      (N = 24: ``--N 24 --windows 100 --no-direct --no-ladder``: its direct kernel to t = 100 took
      longer than 15 min on the shared machine, and to t = 200 it would need 2 GB)
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from hexbem import boundary as bd  # noqa: E402
from hexbem import modal as hm  # noqa: E402
from hexbem.kernel import compute_kernel  # noqa: E402

ZETA = 0.2
TOL = 1e-8
T_MAX = 200.0


def ddot_error(fit_or_quad, ref, t_hi):
    """max over 0 < t ≤ t_hi of |β̈_fit − β̈_ref| / max|β̈_ref| (parity-wise evaluation)."""
    coeffs, quads = fit_or_quad
    t = ref.t[1:]
    keep = t <= t_hi + 1e-9
    t = t[keep]
    want = ref.kernel.beta_ddot[1:][keep]
    peak = np.abs(want).max()
    worst = 0.0
    for a in range(0, t.size, 256):
        sl = slice(a, a + 256)
        got = sum(hm._parity_ddot(t[sl], c, th, U, ZETA) for c, (th, U) in zip(coeffs, quads))
        worst = max(worst, float(np.abs(got - want[sl]).max()))
    return worst / peak


def s_error(lam, V, t_w, N):
    pts = hm.check_points(ZETA, t_w)
    exact = bd.compliance(pts, N, ZETA)
    got = hm.modal_compliance(pts, lam, V, ZETA)
    return float((np.abs(got - exact).max(axis=(1, 2)) / np.abs(exact).max(axis=(1, 2))).max())


def fit_row(N, t_w, ref, s_check=True):
    t0 = time.perf_counter()
    fit = hm.modal_fit(N, ZETA, t_w, TOL)
    wall = time.perf_counter() - t0
    coeffs = hm.lanczos_coefficients(N, fit.blocks)
    quads = [hm._parity_quadrature(c, fit.blocks) for c in coeffs]
    e_t = {} if ref is None else {T: ddot_error((coeffs, quads), ref, T) for T in (100.0, 200.0)
                                  if T <= ref.t[-1] + 1e-9}
    e_s = s_error(fit.poles, fit.vectors, t_w, N) if s_check else float("nan")
    i = fit.info
    print(f"{N:>3} {t_w:>6.0f} {fit.blocks:>4} {fit.n_poles:>6} {fit.error_t:>9.1e} {fit.error_s:>9.1e} "
          f"{e_t.get(100.0, float('nan')):>9.1e} {e_t.get(200.0, float('nan')):>9.1e} {e_s:>9.1e} "
          f"{wall:>7.1f} {i['time_lanczos']:>7.1f} {i['time_eigh']:>7.1f} {i['time_estimate']:>7.1f}", flush=True)
    return fit


def ladder(N, ref, ks):
    print(f"\nConvergence over blocks, N = {N} (fixed k, no growth): achieved β̈ error vs the direct kernel")
    print(f"{'k':>4} {'P':>6} {'err t<=50':>10} {'err t<=100':>10} {'err t<=200':>10} {'err s(200)':>10}")
    coeffs_all = hm.lanczos_coefficients(N, max(ks))
    for k in ks:
        coeffs = tuple(hm._prefix(c, k) for c in coeffs_all)
        quads = [hm._parity_quadrature(c, k) for c in coeffs]
        lam, V = hm._assemble(coeffs, quads)
        errs = [ddot_error((coeffs, quads), ref, T) for T in (50.0, 100.0, 200.0)]
        print(f"{k:>4} {lam.size:>6} {errs[0]:>10.1e} {errs[1]:>10.1e} {errs[2]:>10.1e} "
              f"{s_error(lam, V, 200.0, N):>10.1e}", flush=True)


CASE = """[medium]
damping_ratio = 0.2
[lattice]
N = 8
[nonlinearity]
enabled = false
geometry = "linear"
[load]
particle = [0, 0]
direction = [0.0, 1.0]
amplitude = 0.1e6
frequency = 0.5
periods = 1.0
[time]
end = {end}
output_interval = 0.1
[boundary]
kind = "bem"
kernel = "{mode}"
[output]
receivers = [[0, 0], [8, 4]]
"""


def end_to_end(t_end):
    from hexbem.case import load_case
    from hexbem.simulation import simulate

    print(f"\nEnd-to-end: linear N = 8 bem run to t = {t_end:g}, recursive against direct (default rtol 1e-7)")
    tmp = Path(tempfile.mkdtemp(prefix="bench_modal_"))
    out = {}
    try:
        for mode in ("direct", "recursive"):
            d = tmp / mode
            d.mkdir()
            (d / "case.toml").write_text(CASE.format(end=t_end, mode=mode))
            t0 = time.perf_counter()
            ds, hist = simulate(load_case(d))
            print(f"  {mode:>9}: {time.perf_counter() - t0:6.1f} s wall (kernel/fit included), "
                  f"{hist.stats.get('steps')} steps, complete = {hist.complete}", flush=True)
            out[mode] = ds
        for m, n in ((0, 0), (8, 4)):
            i = int(np.flatnonzero((out["direct"].m.values == m) & (out["direct"].n.values == n))[0])
            a = out["recursive"].displacement.values[:, i]
            b = out["direct"].displacement.values[:, i]
            print(f"  ({m}, {n}): relative L2 difference {np.linalg.norm(a - b) / np.linalg.norm(b):.2e}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, nargs="+", default=[8, 12])
    ap.add_argument("--windows", type=float, nargs="+", default=[100.0, 200.0])
    ap.add_argument("--no-ladder", action="store_true")
    ap.add_argument("--run", action="store_true")
    ap.add_argument("--run-end", type=float, default=50.0)
    ap.add_argument("--t-ref", type=float, default=T_MAX, help="horizon of the direct reference kernel")
    ap.add_argument("--no-direct", action="store_true", help="no direct reference kernel (only estimates, s errors)")
    ap.add_argument("--no-s-check", action="store_true", help="no comparison with hexbem.boundary.compliance")
    args = ap.parse_args(argv)
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cpus, load {os.getloadavg()[0]:.2f}, "
          f"python {platform.python_version()}, numpy {np.__version__}")
    print("command: " + " ".join([Path(sys.executable).name] + sys.argv))
    print(f"zeta = {ZETA}, tol = {TOL}; errors are max abs / max |.| ; times in s wall\n")
    print(f"{'N':>3} {'t_w':>6} {'k':>4} {'P':>6} {'est t':>9} {'est s':>9} {'err t100':>9} {'err t200':>9} "
          f"{'err s':>9} {'wall':>7} {'lanczos':>7} {'eigh':>7} {'est':>7}")
    refs = {}
    for N in args.N:
        t0 = time.perf_counter()
        ref = None if args.no_direct else compute_kernel(N, ZETA, args.t_ref, 0.05, TOL)
        refs[N] = ref
        if ref is not None:
            print(f"    (direct kernel N = {N} to t = {args.t_ref:g}: {time.perf_counter() - t0:.0f} s, "
                  f"its estimate {ref.error:.1e})", flush=True)
        for t_w in args.windows:
            fit_row(N, t_w, ref, not args.no_s_check)
    if not args.no_ladder and refs[args.N[0]] is not None:
        N = args.N[0]
        ladder(N, refs[N], [20, 30, 40, 55, 70, 85, 97])
    if args.run:
        end_to_end(args.run_end)


if __name__ == "__main__":
    main()
