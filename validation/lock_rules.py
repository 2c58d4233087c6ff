"""Measure the lock rules on the shipped nonlinear cases and the issue-12 reproducer.

    python validation/lock_rules.py [--cases nonlinear-N8-1MN nonlinear-N8-2MN reproducer]
                                    [--rules rigid spring rigid-complementarity] [--t-end T]

For every case and rule it runs the case to its end (or ``--t-end``) and prints one row: the events
(all, by kind, elements with events), the smallest signed-area ratio of a near-field triangle and the
number of inverted ones, the shortest BKV element d/d0, the energy-balance residual, the final
displacement of the loaded particle and the wall time. This is the measurement behind the default lock
rule (README, "The lock rule"; :mod:`hexbem.rheology`).

The rules: ``rigid`` (the default: rigid unilateral constraint, inelastic impact projecting onto every
locked element), ``rigid-complementarity`` (the same with one-sided impulses, which release the locks an
impact opens) and ``spring`` (the paper's finite lock spring K_l = 5 K_e, anchored where each lock
begins, released at ė ≥ 0). The far field's fit is computed once per case and reused (the far-field store,
hexbem.cache).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from hexbem.case import load_case  # noqa: E402
from hexbem.simulation import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

#: The reproducer of issue 12: N = 6, σ = 0.1, seed 3, ζ = 0.1, a horizontal 1.5 MN pulse at (4, 0).
REPRODUCER = """
[medium]
damping_ratio = 0.1
[lattice]
N = 6
perturbation = 0.1
seed = 3
[nonlinearity]
enabled = true
[load]
particle = [4, 0]
direction = [1.0, 0.0]
amplitude = 1.5e6
[time]
end = 40.0
[output]
receivers = [[0, 0]]
"""

RULES = {"rigid": {"lock": "rigid", "impact": "projection"},
         "rigid-complementarity": {"lock": "rigid", "impact": "complementarity"},
         "spring": {"lock": "spring"}}


def case_text(name: str) -> str:
    return REPRODUCER if name == "reproducer" else (ROOT / "cases" / name / "case.toml").read_text()


def with_rule(text: str, rule: str) -> str:
    """The case text with the rule's keys set in [nonlinearity] (replacing the case's own lock keys)."""
    lines = [line for line in text.splitlines(keepends=True)
             if line.split("=")[0].strip() not in RULES[rule] and line.split("=")[0].strip() not in ("lock", "impact")]
    text = "".join(lines)
    keys = "".join(f'{k} = "{v}"\n' for k, v in RULES[rule].items())
    return text.replace("[nonlinearity]\n", "[nonlinearity]\n" + keys, 1)


def run(name: str, rule: str, scratch: Path, t_end: float | None) -> dict:
    d = scratch / f"{name}-{rule}"
    d.mkdir(parents=True, exist_ok=True)
    (d / "case.toml").write_text(with_rule(case_text(name), rule))
    case = load_case(d)
    wall = time.perf_counter()
    ds, hist = simulate(case, t_end=t_end)
    wall = time.perf_counter() - wall
    kinds = {}
    for a, b in zip(ds.event_from.values.tolist(), ds.event_to.values.tolist()):
        kinds[f"{'SPL'[a]}{'SPL'[b]}"] = kinds.get(f"{'SPL'[a]}{'SPL'[b]}", 0) + 1
    m, n = case.load.particle
    u = ds.displacement.sel(particle=ds.particle[(ds.m == m) & (ds.n == n)]).values[-1, 0]
    nl = np.flatnonzero((ds.state.values != 0).any(axis=0))
    return {"case": name, "rule": rule, "t": float(ds.time[-1]), "complete": hist.complete,
            "events": len(ds.event), "elements": len(set(ds.event_element.values.tolist())),
            "kinds": " ".join(f"{k}:{v}" for k, v in sorted(kinds.items())),
            "area": ds.attrs["min_area_ratio"], "inverted": ds.attrs["inverted_triangles"],
            "shortest": float(ds.element_min_length_ratio.values[nl].min()) if nl.size else float("nan"),
            "residual": ds.attrs["energy_balance_residual"], "u": u, "wall": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=["nonlinear-N8-1MN", "nonlinear-N8-2MN", "reproducer"])
    ap.add_argument("--rules", nargs="+", default=list(RULES), choices=list(RULES))
    ap.add_argument("--t-end", type=float, help="end time (default: each case's)")
    ap.add_argument("--scratch", help="working directory (default: a temporary one)")
    args = ap.parse_args(argv)
    scratch = Path(args.scratch or tempfile.mkdtemp(prefix="hexbem-lock-rules-"))
    print(f"# {' '.join(['python', 'validation/lock_rules.py'] + (argv if argv is not None else sys.argv[1:]))}")
    print(f"# {platform.node()}, {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print("| case | rule | t | events | elements | kinds (S stick, P slip, L lock) | min area ratio | inverted | "
          "shortest BKV d/d0 | energy residual | u of the loaded particle (ℓ) | wall (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in args.cases:
        for rule in args.rules:
            r = run(name, rule, scratch, args.t_end)
            print(f"| {r['case']} | {r['rule']} | {r['t']:g}{'' if r['complete'] else ' (stopped)'} | {r['events']} | "
                  f"{r['elements']} | {r['kinds']} | {r['area']:.3f} | {r['inverted']} | {r['shortest']:.4f} | "
                  f"{r['residual']:.2e} | ({r['u'][0]:+.4f}, {r['u'][1]:+.4f}) | {r['wall']:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
