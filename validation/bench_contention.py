"""Benchmark: how much two independent runs slow each other down on this machine (no Dask, no hexbem engine).

Usage::

    python validation/bench_contention.py [--case cases/nonlinear-N8-2MN] [--t-end 50] [--seeds 1 2]

It runs one variant (a seed of the case, to ``--t-end``) alone in a subprocess, then two variants at once
in two subprocesses, each with one BLAS thread, and prints their wall times. With both cores busy each run
is slower (shared caches, memory bandwidth, clock boost); the speed-up that two workers of *any* executor
can reach is then 2 × (alone / together). This is the ceiling against which ``bench_sweep.py``'s two-worker
speed-up is judged (issue 14's target of 1.8×). The far field is computed once beforehand into a temporary
store, so every timed run only reads it. The table lists the machine and the command.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _variant(case_dir: Path, seed: int, work: Path) -> Path:
    text = (case_dir / "case.toml").read_text()
    text = re.sub(r"(?m)^seed = \d+.*$", f"seed = {seed}", text)
    d = work / f"seed{seed}"
    d.mkdir()
    (d / "case.toml").write_text(text)
    return d


def _start(d: Path, t_end: float, env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hexbem.cli", "run", str(d), "--t-end", str(t_end), "--quiet"],
                            env=env)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default=str(ROOT / "cases" / "nonlinear-N8-2MN"))
    parser.add_argument("--t-end", type=float, default=50.0)
    parser.add_argument("--seeds", type=int, nargs=2, default=(1, 2))
    args = parser.parse_args(argv)
    case_dir = Path(args.case)
    if not (case_dir / "case.toml").is_file():
        parser.error(f"--case: no case.toml in {case_dir}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        env = dict(os.environ, HEXBEM_CACHE_DIR=str(work / "store"), OMP_WAIT_POLICY="PASSIVE",
                   OPENBLAS_NUM_THREADS="1")
        a, b = (_variant(case_dir, s, work) for s in args.seeds)
        subprocess.run([sys.executable, "-m", "hexbem.cli", "kernel", str(a), "--quiet"], env=env, check=True)
        walls = {}
        for name, dirs in (("alone", [a]), ("alone", [b]), ("together", [a, b])):
            t0 = time.perf_counter()
            procs = [_start(d, args.t_end, env) for d in dirs]
            ends = []
            for p in procs:
                p.wait()
                ends.append(time.perf_counter() - t0)
                if p.returncode:
                    raise SystemExit(f"hexbem run failed with status {p.returncode}")
            walls.setdefault(name, []).extend(ends)
    alone = sum(walls["alone"]) / 2
    together = sum(walls["together"]) / 2
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load average at start {os.getloadavg()[0]:.1f}")
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    print()
    print("| runs | wall per run (s) | slowdown | speed-up two processes can reach |")
    print("| --- | --- | --- | --- |")
    print(f"| one at a time (seeds {args.seeds[0]}, {args.seeds[1]}) | {alone:.1f} | 1 | — |")
    print(f"| two at once | {together:.1f} | {together / alone:.3f} | {2 * alone / together:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
