"""Nonlinear N = 8 against N = 12 (the paper's Figs. 11–12 comparison) for either far-field representation.

Usage::

    python validation/n8_vs_n12.py [--amplitude 1MN|2MN] [--geometry linear|nonlinear] [--confine]
                                   [--kernel recursive|direct] [--t-end T]

Runs ``cases/nonlinear-N8-<amplitude>`` and ``cases/nonlinear-N12-<amplitude>`` (matched lattices) with the
given geometry and far field, and prints the relative L2 difference of the displacement histories at the
receivers. With ``--geometry nonlinear`` the difference includes the N = 12 model's geometric nonlinearity
in the ring between the two Γ, which the N = 8 model's linear far field cannot have; ``linear`` (frozen
geometry) or ``--confine`` (the N = 12 model's BKV elements and nonlinear geometry confined to the N = 8
near field, ``nonlinearity.radius = 8``) make the two the same system and isolate the boundary.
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

from hexbem.case import load_case  # noqa: E402
from hexbem.metrics import receiver_series, relative_l2  # noqa: E402
from hexbem.simulation import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--amplitude", default="2MN", choices=("1MN", "2MN"))
    parser.add_argument("--geometry", default="linear", choices=("linear", "nonlinear"))
    parser.add_argument("--confine", action="store_true",
                        help="set nonlinearity.radius = 8 in the N = 12 case (the same system as N = 8)")
    parser.add_argument("--kernel", default="recursive", choices=("recursive", "direct"))
    parser.add_argument("--t-end", type=float, default=None, help="end time (default: the cases')")
    args = parser.parse_args(argv)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"command: python {' '.join(sys.argv)}")
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for N in (8, 12):
            src = ROOT / "cases" / f"nonlinear-N{N}-{args.amplitude}"
            d = Path(tmp) / src.name
            shutil.copytree(src, d, ignore=shutil.ignore_patterns("results"))
            text = (d / "case.toml").read_text()
            text = re.sub(r'(?m)^geometry = .*$', f'geometry = "{args.geometry}"', text)
            text = re.sub(r'(?m)^kernel = .*$', "", text).replace("[boundary]", f'[boundary]\nkernel = "{args.kernel}"')
            if args.confine and N == 12:
                text = text.replace("[nonlinearity]", "[nonlinearity]\nradius = 8", 1)
            (d / "case.toml").write_text(text)
            start = time.perf_counter()
            ds, hist = simulate(load_case(d), t_end=args.t_end)
            print(f"N = {N:2d}: {hist.message}, {hist.stats['events']} events, {time.perf_counter() - start:.1f} s",
                  flush=True)
            runs[N] = ds
        receivers = load_case(d).output.receivers
    print(f"\n| receiver | rel. L2, N = 8 vs N = 12 ({args.amplitude}, geometry {args.geometry}"
          f"{', confined to N = 8' if args.confine else ''}, {args.kernel}) |")
    print("| --- | --- |")
    worst = 0.0
    for r in receivers:
        e = relative_l2(receiver_series(runs[8], r), receiver_series(runs[12], r))
        worst = max(worst, e)
        print(f"| {tuple(r)} | {e:.2e} |")
    return 0 if worst <= 1e-3 else 1


if __name__ == "__main__":
    sys.exit(main())
