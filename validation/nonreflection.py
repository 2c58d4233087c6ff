"""Non-reflection check: a ``bem`` run against a big ``fixed`` lattice of the same near field.

Usage::

    python validation/nonreflection.py CASE [--fixed-N 40] [--t-end T] [--far-field half-plane|finite]
                                       [--kernel direct|recursive]

The big lattice (dimension ``--fixed-N``, edge held fixed) carries the case's near field inside it and
the regular far field outside; until waves reflected at its edge reach a receiver it *is* the
half-plane (hexbem.conventions §5). For every receiver of the case the script prints the relative L2
difference of the two displacement histories over [0, t_reflect), where t_reflect is the earliest
arrival of an edge reflection at that receiver, from the mirror-image path source → edge → receiver
at a front speed of 1.2 ℓω0: the damped lattice's precursor outruns the long-wave P speed
c_P = sqrt(3/8) = 0.61 (reflections were measured at the 1e-6 level at about 1.6 c_P), so c_P would let
reflected waves into the comparison window.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hexbem.case import load_case  # noqa: E402
from hexbem.metrics import REFLECTION_SPEED, reflection_time as _reflection_time  # noqa: E402
from hexbem.simulation import simulate  # noqa: E402


def reflection_time(source, receiver, fixed_N: int) -> float:
    """Earliest edge-reflection arrival at ``receiver``, at the measured front speed (module docstring)."""
    return _reflection_time(source, receiver, fixed_N, margin=0.0, speed=REFLECTION_SPEED)


def _variant(case_dir: Path, tmp: Path, name: str, boundary: str, t_end: float) -> Path:
    text = (case_dir / "case.toml").read_text()
    lines, out, section = text.splitlines(), [], None
    for line in lines:
        s = line.strip()
        if s.startswith("["):
            section = s
        replaced = {"kind", "fixed_N", "far_field", "far_field_N"} | {b.split("=")[0].strip() for b in boundary.splitlines()}
        if section == "[boundary]" and s.split("=")[0].strip() in replaced:
            continue
        out.append(line)
        if s == "[boundary]":
            out.append(boundary)
    if "[boundary]" not in text:
        out += ["[boundary]", boundary]
    d = tmp / name
    d.mkdir()
    (d / "case.toml").write_text("\n".join(out).replace(f"end = {load_case(case_dir).time.end!r}",
                                                        f"end = {t_end!r}") + "\n")
    return d


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", help="case directory")
    parser.add_argument("--fixed-N", type=int, default=40, help="dimension of the big fixed lattice (default 40)")
    parser.add_argument("--t-end", type=float, default=None, help="end time (default: the earliest t_reflect)")
    parser.add_argument("--far-field", default="half-plane", choices=("half-plane", "finite"))
    parser.add_argument("--far-field-N", type=int, default=None,
                        help="with --far-field finite: its outer dimension (default: --fixed-N)")
    parser.add_argument("--kernel", default=None, choices=("direct", "recursive"),
                        help="far-field representation of the bem run (default: the case's)")
    args = parser.parse_args(argv)
    case_dir = Path(args.case)
    case = load_case(case_dir)
    receivers = case.output.receivers
    t_ref = {r: reflection_time(case.load.particle, r, args.fixed_N) for r in receivers}
    t_end = float(args.t_end or min(min(t_ref.values()), case.time.end))
    far = f'far_field = "{args.far_field}"'
    if args.far_field == "finite":
        far += f"\nfar_field_N = {args.far_field_N or args.fixed_N}"
    if args.kernel:
        far += f'\nkernel = "{args.kernel}"'
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"command: python {' '.join(sys.argv)}")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, boundary in (("bem", f'kind = "bem"\n{far}'), ("fixed", f'kind = "fixed"\nfixed_N = {args.fixed_N}')):
            d = _variant(case_dir, tmp, name, boundary, t_end)
            start = time.perf_counter()
            ds, hist = simulate(load_case(d))
            results[name] = (ds, time.perf_counter() - start, hist)
            print(f"{name:>5}: {hist.message}, {hist.stats['events']} events, {results[name][1]:.1f} s wall",
                  flush=True)
    bem, fixed = results["bem"][0], results["fixed"][0]
    print()
    print(f"| receiver | t_reflect | compared on | rel. L2 (x, z together) | max abs diff / max abs |")
    print("| --- | --- | --- | --- | --- |")
    worst = 0.0
    for r in receivers:
        pick = lambda ds: ds.displacement.sel(particle=ds.particle[(ds.m == r[0]) & (ds.n == r[1])]).values[:, 0]
        t = bem.time.values
        keep = t < t_ref[r]
        a, b = pick(bem)[keep], pick(fixed)[keep]
        rel = np.linalg.norm(a - b) / np.linalg.norm(b)
        worst = max(worst, rel)
        print(f"| {tuple(r)} | {t_ref[r]:.1f} | [0, {t[keep][-1]:.1f}] | {rel:.2e} | "
              f"{np.abs(a - b).max() / np.abs(b).max():.2e} |")
    print(f"\nboundary overhead (bem wall / fixed wall): {results['bem'][1] / results['fixed'][1]:.2f}")
    return 0 if worst <= 1e-4 else 1


if __name__ == "__main__":
    sys.exit(main())
