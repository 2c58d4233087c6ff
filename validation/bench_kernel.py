"""Benchmark: the time-domain compliance kernels β, β̇, β̈ (hexbem.kernel.compute_kernel).

For N = 8 to t = 100 and N = 12 to t = 200 (``--quick``: N = 4 to t = 100) at dt = 0.05 and
tol = 1e-8, prints per kernel: the de Hoog windows and nodes (direct Green's-function evaluations
and moment-series ones), the wall time split into sampling β(s) and the inverse transform
(combine), the estimated max abs error of each kernel relative to its max, the size of the stored
netCDF file and of the arrays in memory, and the peak resident memory.

Then, for the smallest N of the run:

* a cross-check with an independent de Hoog plan (other windows, T = 1.6 t_hi, hence other nodes):
  the largest difference against the sum of the two estimates;
* the cubic-Hermite interpolation error of β (from β, β̇) and β̇ (from β̇, β̈) at the midpoints of
  the grid, as :class:`hexbem.convolution.SampledKernel` interpolates, for dt = 0.05, 0.1, 0.2:
  the kernel is computed on dt = 0.025 and every other point is compared with the Hermite
  interpolant of the coarser grid; and the same for a quintic Hermite interpolant of β from β, β̇
  and β̈.

BLAS threads are pinned to 1 before numpy loads (on a loaded 2-core machine OpenBLAS threads make
a 215x215 solve 90x slower).

Run:  /work/venv/bin/python validation/bench_kernel.py [--quick] [--no-checks]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from hexbem import kernel as K  # noqa: E402
from hexbem import kernelstore as KS  # noqa: E402
from hexbem.convolution import SampledKernel  # noqa: E402

ZETA = 0.2
DT = 0.05
TOL = 1e-8


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(N, t_end, tmpdir):
    t0, c0 = time.perf_counter(), time.process_time()
    r = K.compute_kernel(N, zeta=ZETA, t_end=t_end, dt=DT, tol=TOL)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    path = Path(tmpdir) / f"kernel-N{N}.nc"
    t1 = time.perf_counter()
    KS.save_kernel(r, path)
    write = time.perf_counter() - t1
    size = path.stat().st_size / 1e6
    path.unlink()
    arrays = sum(getattr(r.kernel, name).nbytes for name in K.KERNELS) / 1e6
    return r, wall, cpu, write, size, arrays


def hermite_errors(N, t_end, dts=(0.05, 0.1, 0.2)):
    fine = K.compute_kernel(N, zeta=ZETA, t_end=t_end, dt=0.025, tol=TOL)
    out = []
    for dt in dts:
        stride = int(round(dt / 0.025))
        coarse = SampledKernel(dt=dt, beta=fine.kernel.beta[::stride], beta_dot=fine.kernel.beta_dot[::stride],
                               beta_ddot=fine.kernel.beta_ddot[::stride])
        J = len(coarse.beta) - 1
        mid = (np.arange(J) + 0.5) * dt
        idx = np.arange(J) * stride + stride // 2
        b, bd = coarse(mid)
        eb = np.abs(b - fine.kernel.beta[idx]).max() / np.abs(fine.kernel.beta).max()
        ebd = np.abs(bd - fine.kernel.beta_dot[idx]).max() / np.abs(fine.kernel.beta_dot).max()
        # the same on t >= 1, away from the start where the kernels vary fastest
        late = mid >= 1.0
        eb1 = np.abs(b[late] - fine.kernel.beta[idx[late]]).max() / np.abs(fine.kernel.beta).max()
        ebd1 = np.abs(bd[late] - fine.kernel.beta_dot[idx[late]]).max() / np.abs(fine.kernel.beta_dot).max()
        # quintic Hermite of beta from beta, beta_dot, beta_ddot at both ends (a possible upgrade)
        q = quintic_midpoint(coarse)
        eq = np.abs(q - fine.kernel.beta[idx]).max() / np.abs(fine.kernel.beta).max()
        out.append((dt, eb, ebd, eb1, ebd1, eq))
    return fine, out


def quintic_midpoint(k: SampledKernel) -> np.ndarray:
    """β at the grid midpoints by quintic Hermite interpolation from β, β̇, β̈ at both ends."""
    s, dt = 0.5, k.dt
    w0 = 1 - 10 * s**3 + 15 * s**4 - 6 * s**5
    w1 = s - 6 * s**3 + 8 * s**4 - 3 * s**5
    w2 = 0.5 * (s**2 - 3 * s**3 + 3 * s**4 - s**5)
    v1 = 10 * s**3 - 15 * s**4 + 6 * s**5
    d1 = -4 * s**3 + 7 * s**4 - 3 * s**5
    c1 = 0.5 * (s**3 - 2 * s**4 + s**5)
    b, bd, bdd = k.beta, k.beta_dot, k.beta_ddot
    return (w0 * b[:-1] + w1 * dt * bd[:-1] + w2 * dt**2 * bdd[:-1]
            + v1 * b[1:] + d1 * dt * bd[1:] + c1 * dt**2 * bdd[1:])


def crosscheck(N, t_end, base):
    other = K.compute_kernel(N, zeta=ZETA, t_end=t_end, dt=DT, tol=TOL, T_factor=1.6, ratio_early=3.0,
                             ratio_late=2.5, t_switch=40.0)
    rows = []
    for name in K.KERNELS:
        a, b = getattr(base.kernel, name), getattr(other.kernel, name)
        peak = np.abs(a).max()
        diff = np.abs(a - b).max(axis=(1, 2))
        est = base.error_history[name] + other.error_history[name]
        rows.append((name, diff.max() / peak, est.max() / peak, float(np.mean(diff <= est + 1e-15 * peak)),
                     float(np.max(diff / np.maximum(est, 1e-300)))))
    return other, rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 4 to t = 100 only")
    ap.add_argument("--no-checks", action="store_true", help="skip the cross-check and the Hermite table")
    args = ap.parse_args(argv)
    configs = [(4, 100.0)] if args.quick else [(8, 100.0), (12, 200.0)]

    print("hexbem compliance-kernel benchmark (hexbem.kernel.compute_kernel)")
    print(f"command : {' '.join([Path(sys.executable).name] + sys.argv)}")
    print(f"machine : {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"os.cpu_count() = {os.cpu_count()}, load average {os.getloadavg()[0]:.2f} at start")
    print(f"python {platform.python_version()}, numpy {np.__version__}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(f"zeta = {ZETA}, dt = {DT}, tol = {TOL:g}, de Hoog (toeplitz), {K.KERNEL_CODE_VERSION}\n")
    head = (f"{'N':>3} {'t_end':>6} {'win':>4} {'nodes':>6} {'direct':>6} {'M (per window)':<28} "
            f"{'beta s':>7} {'combine':>8} {'total':>7} {'cpu':>6} {'err b':>8} {'err bd':>8} {'err bdd':>8} "
            f"{'file MB':>8} {'arrays MB':>9} {'write s':>7}")
    print(head)
    print("-" * len(head))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for N, t_end in configs:
            r, wall, cpu, write, size, arrays = run(N, t_end, tmp)
            p = r.params
            Ms = ",".join(str(m) for m in p["M"])
            print(f"{N:>3} {t_end:>6g} {len(p['windows']):>4} {p['nodes']:>6} {p['nodes_direct']:>6} {Ms:<28} "
                  f"{p['time_beta']:>7.1f} {p['time_combine']:>8.1f} {wall:>7.1f} {cpu:>6.1f} {r.errors['beta']:>8.1e} "
                  f"{r.errors['beta_dot']:>8.1e} {r.errors['beta_ddot']:>8.1e} {size:>8.1f} {arrays:>9.1f} "
                  f"{write:>7.1f}", flush=True)
            results.append((N, t_end, r))
    print(f"\npeak resident memory of this process: {peak_rss_mb():.0f} MB")
    print("err: estimated max abs error / max|kernel| over 0 < t <= t_end (target <= 1e-8 for beta_ddot);")
    print("beta s: sampling beta(s) (Green's functions below |w| = 16, moment series above); "
          "combine: de Hoog (Pade by bordered LU) for the upper triangles of the three kernels.")
    print("total: wall seconds; cpu: CPU seconds of this process (what a quiet machine would take: numpy's")
    print("batched solves hold the GIL, so one core is used). Targets: N = 8 to t = 100 <= 30 s, "
          "N = 12 to t = 200 <= 90 s.")
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    for N, t_end, r in results:
        c = r.params["checks"]
        print(f"\nN = {N} checks (relative to each kernel's max): "
              + ", ".join(f"{k} = {v:.1e}" for k, v in sorted(c.items())))
    if args.no_checks:
        return
    N, t_end, base = results[0]
    print(f"\nCross-check, N = {N} to t = {t_end:g}: an independent plan (T = 1.6 t_hi, window ratios 3 / 2.5)")
    _, rows = crosscheck(N, t_end, base)
    print(f"{'kernel':>10} {'max diff':>10} {'sum of estimates':>17} {'times diff <= est':>18} "
          f"{'max diff/est':>13}")
    for name, d, e, frac, worst in rows:
        print(f"{name:>10} {d:>10.1e} {e:>17.1e} {100 * frac:>17.2f}% {worst:>13.2f}")
    print("(diff, est: per time, max over entries; the two estimates are those of the two computations)")
    print(f"\nCubic-Hermite interpolation at grid midpoints, N = {N} to t = {t_end:g} (reference: the kernel "
          f"on dt = 0.025), error / max|kernel|:")
    _, rows = hermite_errors(N, t_end)
    print(f"{'dt':>6} {'beta':>10} {'beta_dot':>10} {'beta (t>=1)':>12} {'beta_dot (t>=1)':>16} "
          f"{'beta, quintic':>14}")
    for dt, eb, ebd, eb1, ebd1, eq in rows:
        print(f"{dt:>6g} {eb:>10.1e} {ebd:>10.1e} {eb1:>12.1e} {ebd1:>16.1e} {eq:>14.1e}")
    print("beta and beta_dot: cubic Hermite as SampledKernel interpolates (beta with beta_dot, beta_dot with "
          "beta_ddot); 'beta, quintic': Hermite from beta, beta_dot and beta_ddot at both ends.")


if __name__ == "__main__":
    main()
