"""Linear accuracy: a ``bem`` run of a linear case against the half-plane response by inverse Laplace.

Usage::

    python validation/linear_halfplane.py [CASE] [--t-end T] [--rtol R --atol A] [--kernel direct|recursive]
                                          [--stabilization ALPHA]

(default CASE ``cases/linear-N8``). The reference is :func:`hexbem.halfplane.time_response`, the
inverse Laplace transform of Green's displacement × load transform (the paper's Fig. 9 curve, estimated
error ~1e-11); it shares nothing with the time-domain run except the lattice definition. Prints the
relative L2 difference over the run at each receiver of the case.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from hexbem.case import load_case  # noqa: E402
from hexbem.halfplane import time_response  # noqa: E402
from hexbem.simulation import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", nargs="?", default=str(ROOT / "cases" / "linear-N8"))
    parser.add_argument("--t-end", type=float, default=None)
    parser.add_argument("--rtol", type=float, default=None)
    parser.add_argument("--atol", type=float, default=None)
    parser.add_argument("--kernel", default=None, choices=("direct", "recursive"),
                        help="far-field representation (default: the case's)")
    parser.add_argument("--stabilization", type=float, default=None,
                        help="boundary drift feedback rate α (default: the case's; 0 = off)")
    args = parser.parse_args(argv)
    src = Path(args.case)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / src.name
        shutil.copytree(src, d, ignore=shutil.ignore_patterns("results"))
        if args.rtol or args.atol:
            text = (d / "case.toml").read_text()
            text += f"\n[solver]\nrtol = {args.rtol or 1e-7}\natol = {args.atol or 1e-11}\n"
            (d / "case.toml").write_text(text)
        boundary = {"kernel": f'"{args.kernel}"' if args.kernel else None, "stabilization": args.stabilization}
        text = (d / "case.toml").read_text()
        if "[boundary]" not in text:
            text += "\n[boundary]\n"
        for key, value in boundary.items():
            if value is not None:
                text = re.sub(rf"(?m)^{key} = .*$", "", text).replace("[boundary]", f"[boundary]\n{key} = {value}", 1)
        (d / "case.toml").write_text(text)
        case = load_case(d)
        if case.nonlinearity.enabled or case.boundary.kind != "bem":
            print(f"{src}: needs a linear case with boundary.kind = 'bem'", file=sys.stderr)
            return 2
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
        print(f"command: python {' '.join(sys.argv)}")
        start = time.perf_counter()
        ds, hist = simulate(case, t_end=args.t_end)
        run_wall = time.perf_counter() - start
        t = ds.time.values[1:]
        start = time.perf_counter()
        ref = time_response(case.load.particle, case.load.direction, case.pulse(), list(case.output.receivers), t,
                            zeta=case.medium.damping_ratio)
        ref_wall = time.perf_counter() - start
    print(f"run: {hist.message}, rtol {case.solver.rtol:g}, {run_wall:.1f} s (kernel included); reference "
          f"{ref_wall:.1f} s, estimated error {np.max(ref.error):.1e}")
    print("\n| receiver | rel. L2 over [0, t_end] | max abs diff / max abs |")
    print("| --- | --- | --- |")
    worst = 0.0
    for k, (m, n) in enumerate(case.output.receivers):
        u = ds.displacement.sel(particle=ds.particle[(ds.m == m) & (ds.n == n)]).values[1:, 0]
        r = ref.values[:, k]
        rel = np.linalg.norm(u - r) / np.linalg.norm(r)
        worst = max(worst, rel)
        print(f"| ({m}, {n}) | {rel:.2e} | {np.abs(u - r).max() / np.abs(r).max():.2e} |")
    return 0 if worst <= 1e-4 else 1


if __name__ == "__main__":
    sys.exit(main())
