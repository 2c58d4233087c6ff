"""Why the recursive far field updates its oscillators per accepted step instead of carrying them in IDA.

Usage::

    python validation/bench_auxiliary_states.py [--cases nonlinear-N8-2MN nonlinear-N24-2MN] [--t-window 200]

The modal far field (hexbem.modal) has P damped oscillators, each coupled to all n interface dofs
through its rank-one residue v_p. Carried as auxiliary DAE states (z_p, ż_p), they would add 2P states to
IDA and a P × n block to its Jacobian in each direction. This script times SuperLU's factorization (what
IDA does at every Jacobian update) of the case's own near-field Jacobian, and of the same Jacobian with
the 2P oscillator states and their coupling pattern appended (unit couplings in place of V; the pattern,
not the values, sets the fill). That is a lower bound on the cost of the auxiliary-state form: it leaves
out the extra residual work and the local error test on 2P more states. hexbem's form instead advances
the oscillators exactly once per accepted step (hexbem.convolution.ModalConvolution, two products with V)
and leaves the Jacobian as it is.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

from hexbem.case import load_case  # noqa: E402
from hexbem.modalstore import modal_fit_for_case  # noqa: E402
from hexbem.simulation import build_dae  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _factor_seconds(J, repeat: int = 3) -> tuple[float, int]:
    best, fill = np.inf, 0
    for _ in range(repeat):
        t = time.perf_counter()
        lu = spla.splu(J)
        best = min(best, time.perf_counter() - t)
        fill = lu.L.nnz + lu.U.nnz
    return best, fill


def measure(name: str, t_window: float) -> dict:
    case = load_case(ROOT / "cases" / name)
    fit = modal_fit_for_case(case, t_end=t_window)
    dae, lat, _, _ = build_dae(case, kernel=fit.convolution())
    n_nl = int(dae.nonlinear.sum())
    y = np.zeros(dae.size)
    J = dae.jacobian(1.0, y, y, 10.0, np.zeros(n_nl, int), np.zeros(n_nl)).tocsc()
    n, P = fit.vectors.shape
    # The Γ velocity rows/columns of the DAE (ordering of hexbem.model: u, v, ε_B), and the oscillator
    # block: z rows driven by Vᵀ g, Γ rows by V z, and the (z, ż) pair of each oscillator.
    free = list(dae.free)
    gdof = 2 * dae.n_free + (2 * np.array([free.index(p) for p in lat.gamma])[:, None] + np.arange(2)).ravel()
    rows = np.repeat(np.arange(P), n)
    cols = np.tile(gdof, P)
    to_osc = sp.csr_matrix((np.ones(P * n), (rows, cols)), shape=(2 * P, dae.size))
    to_gamma = sp.csr_matrix((np.ones(P * n), (cols, rows)), shape=(dae.size, 2 * P))
    osc = sp.eye(2 * P) * 10.0 + sp.eye(2 * P, k=P) + sp.eye(2 * P, k=-P)
    big = sp.bmat([[J, 1e-3 * to_gamma], [1e-3 * to_osc, osc]]).tocsc()
    t_near, fill_near = _factor_seconds(J)
    t_big, fill_big = _factor_seconds(big, repeat=1)
    return {"case": name, "states": dae.size, "nnz": J.nnz, "t_near": t_near, "fill_near": fill_near, "P": P,
            "n": n, "states_big": big.shape[0], "nnz_big": big.nnz, "t_big": t_big, "fill_big": fill_big}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["nonlinear-N8-2MN", "nonlinear-N24-2MN"])
    parser.add_argument("--t-window", type=float, default=200.0, help="window of the modal fit (default 200)")
    args = parser.parse_args(argv)
    for name in args.cases:
        if not (ROOT / "cases" / name / "case.toml").is_file():
            parser.error(f"--cases: no case file cases/{name}/case.toml")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load average at start {os.getloadavg()[0]:.1f}")
    print(f"command: python {' '.join(sys.argv)}")
    print()
    print("| case | DAE states / Jacobian nnz | SuperLU factorization | oscillators P (n Γ dofs) | with 2P auxiliary "
          "states: states / nnz | factorization | ratio |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in args.cases:
        r = measure(name, args.t_window)
        print(f"| {r['case']} | {r['states']} / {r['nnz']} | {r['t_near'] * 1e3:.1f} ms | {r['P']} ({r['n']}) | "
              f"{r['states_big']} / {r['nnz_big']} | {r['t_big'] * 1e3:.0f} ms | {r['t_big'] / r['t_near']:.0f}× |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
