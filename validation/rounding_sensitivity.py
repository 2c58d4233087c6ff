"""How much a run's cost depends on the far field's last bits: the same case, fits that differ by rounding.

Usage::

    python validation/rounding_sensitivity.py [--N 12] [--t-end 200] [--draws 2] [--scale 1e-15]

It makes the modal fit of ``cases/nonlinear-N{N}-2MN`` for the window t_end in a temporary far-field store,
then runs the case with that fit and with ``--draws`` copies whose residue vectors are multiplied by
(1 + scale·ξ), ξ standard normal per entry (a change at the level of the fit's own rounding, far below its
accuracy of ~1e-11), each run in its own process with one BLAS thread. Printed per run: wall time, IDA
steps, Jacobians, events and the energy residual, and the max |Δβ̈| / max |β̈| of the perturbed fit. IDA's
step and Jacobian counts are chaotic in such perturbations: the spread of these counts is the spread any
single measurement of a run's cost carries (README, "Scale").
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_run import run_one  # noqa: E402
from hexbem.case import load_case  # noqa: E402
from hexbem.modal import modal_kernels  # noqa: E402
from hexbem.modalstore import load_modal_fit, modal_fit_for_case, modal_store_path, save_modal_fit  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=12)
    parser.add_argument("--t-end", type=float, default=200.0)
    parser.add_argument("--draws", type=int, default=2)
    parser.add_argument("--scale", type=float, default=1e-15)
    args = parser.parse_args(argv)
    name = f"nonlinear-N{args.N}-2MN"
    if not (ROOT / "cases" / name / "case.toml").is_file():
        parser.error(f"--N: no case cases/{name}")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load average at start {os.getloadavg()[0]:.1f}")
    print("command: python validation/" + Path(__file__).name + " " + " ".join(argv or sys.argv[1:]))
    case = load_case(ROOT / "cases" / name)
    t = np.linspace(args.t_end / 400, args.t_end, 400)
    with tempfile.TemporaryDirectory() as tmp:
        stores = [Path(tmp) / f"store{k}" for k in range(args.draws + 1)]
        fit = modal_fit_for_case(case, args.t_end, store=stores[0])
        path = modal_store_path(case, args.t_end, store=stores[0])
        ref = modal_kernels(t, fit.poles, fit.vectors, fit.zeta, derivatives=(2,))[0]
        rows = [("fit as computed", stores[0], 0.0)]
        rng = np.random.default_rng(0)
        for k, store in enumerate(stores[1:], start=1):
            V = fit.vectors * (1 + args.scale * rng.standard_normal(fit.vectors.shape))
            target = store / path.relative_to(stores[0])
            target.parent.mkdir(parents=True, exist_ok=True)
            save_modal_fit(replace(fit, vectors=V), target)
            got = modal_kernels(t, fit.poles, load_modal_fit(target).vectors, fit.zeta, derivatives=(2,))[0]
            rows.append((f"vectors × (1 + {args.scale:g} ξ), draw {k}", store, np.abs(got - ref).max() / np.abs(ref).max()))
        print(f"\n{name} to t = {args.t_end:g}, recursive far field ({fit.n_poles} modes)\n")
        print("| fit | max \\|Δβ̈\\| / max \\|β̈\\| | run (s) | steps | Jacobians | events | energy residual |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for label, store, dev in rows:
            r = run_one(name, 'kind = "bem"\nkernel = "recursive"', args.t_end, store=store)
            print(f"| {label} | {dev:.1e} | {r['wall']:.1f} | {r['steps']} | {r['jacobians']} | {r['events']} | "
                  f"{r['balance']:.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
