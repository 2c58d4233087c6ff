"""Benchmark of sweeps: throughput on one and two Dask workers against a plain loop of `hexbem run`.

    python validation/bench_sweep.py [--variants 8] [--t-end 30] [--case cases/nonlinear-N8-2MN] [--no-loop]
                                     [--repeat R]

The variants are ``--variants`` seeds of the case (bem, recursive far field) to ``--t-end``. Each
configuration starts from an empty far-field store, so the table also shows how often the far field was
computed (target: once per sweep). Printed: variants per minute, and the engine's overhead: the sweep's wall
time minus the fit and the variants' own run time (timed inside the workers) spread over the workers, per
variant, relative to a variant's mean run time. It splits into

* what a sweep pays once, whatever its number of variants: the local cluster's start and close, and each
  worker's warm-up before its first variant (the worker imports hexbem, Dask sends the first task);
* the idle tail: workers waiting once the last variants have started;
* the time between two variants on a worker, the scheduling and IO of one variant (target ≤ 2 %).

The variants' start and end times come from their records (written as each finishes, with its run time),
chained per worker. Also printed: the speed-up of two workers over one (target ≥ 1.8;
validation/bench_contention.py measures the ceiling two processes reach here).

This VM's speed drifts by 10–20 % over minutes, more than the effect measured. With ``--repeat R`` the
one- and two-worker sweeps run R times, interleaved in the order 1, 2, 2, 1, 1, 2, … (an ABBA design, which
cancels a drift linear in time within each pair of repetitions), and the speed-up is given per adjacent pair
(the two configurations a few minutes apart) with its median and range.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hexbem.engine import Engine  # noqa: E402
from hexbem.sweep import parse_sweep, variants  # noqa: E402
from hexbem.case import load_case  # noqa: E402


def sweep_run(case, spec, workers: int, work: Path, tag: str = "") -> dict:
    store = work / f"store-{workers}{tag}"
    engine = Engine(work / f"runs-{workers}{tag}", store=store, workers=workers)
    todo = variants(case, spec)
    start = time.perf_counter()
    engine.prepare(todo)
    fit = time.perf_counter() - start
    # The cluster's start (processes spawned, the scheduler up) and close are once per sweep, whatever the
    # number of variants: timed apart from the variants.
    mark = time.perf_counter()
    engine.start()
    once = time.perf_counter() - mark
    ready = time.time()
    try:
        records = engine.run(todo)
    finally:
        mark = time.perf_counter()
        engine.close()
        once += time.perf_counter() - mark
    wall = time.perf_counter() - start
    runs = sum(r.wall for r in records)
    n = len(records)
    per_variant = runs / n
    overhead = (wall - fit - runs / workers) / n
    # Each variant's record is written as it finishes and holds its run time (timed inside the worker), so
    # its file's mtime and that give when it ran. Chained per worker (a variant follows the worker that became
    # free last before it started), the gaps are the engine's time outside the runs: before a worker's first
    # variant, its warm-up (the worker imports hexbem and Dask sends it the first task: once per worker), and
    # between two variants, the scheduling and IO of one variant.
    spans = sorted((engine.path(v).with_suffix(".json").stat().st_mtime - r.wall,
                    engine.path(v).with_suffix(".json").stat().st_mtime) for v, r in zip(todo, records))
    free = [ready] * workers
    first, between = [], []
    for begin, end in spans:
        j = max((k for k in range(workers) if free[k] <= begin + 0.05), key=lambda k: free[k],
                default=min(range(workers), key=lambda k: free[k]))
        (first if free[j] == ready else between).append(max(begin - free[j], 0.0))
        free[j] = end
    # The idle tail: once the last variant has started, the other workers finish theirs and wait.
    done = sorted(free)
    tail = sum(done[-1] - t for t in done[:-1])
    return {"config": f"hexbem sweep, {workers} worker{'s' if workers > 1 else ''}", "wall": wall, "fit": fit,
            "once": once, "warm_up": statistics.mean(first) if first else float("nan"),
            "between": statistics.mean(between) if between else float("nan"),
            "per_minute": 60 * n / wall, "run": per_variant, "overhead": overhead / per_variant,
            "tail": tail / workers / n / per_variant, "far_fields": engine.far_fields_computed,
            "ok": sum(r.status == "ok" for r in records)}


def loop_run(case, spec, work: Path) -> dict:
    env = {**os.environ, "HEXBEM_CACHE_DIR": str(work / "store-loop")}
    start = time.perf_counter()
    for k, v in enumerate(variants(case, spec)):
        d = work / "loop" / f"v{k}"
        v.write(d)
        subprocess.run([sys.executable, "-m", "hexbem.cli", "run", str(d), "--t-end", str(v.end), "--quiet"],
                       check=True, env=env)
    wall = time.perf_counter() - start
    n = spec.size
    far_fields = len(list((work / "store-loop").rglob("*.nc")))
    return {"config": "loop of hexbem run (1 process at a time)", "wall": wall, "fit": float("nan"),
            "once": float("nan"), "warm_up": float("nan"), "between": float("nan"), "per_minute": 60 * n / wall, "run": float("nan"), "overhead": float("nan"),
            "tail": float("nan"),
            "far_fields": far_fields,
            "ok": n}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default=str(ROOT / "cases" / "nonlinear-N8-2MN"))
    parser.add_argument("--variants", type=int, default=8)
    parser.add_argument("--t-end", type=float, default=30.0)
    parser.add_argument("--no-loop", action="store_true", help="leave out the loop of hexbem run")
    parser.add_argument("--repeat", type=int, default=1,
                        help="run the 1- and 2-worker sweeps this many times each, interleaved (ABBA order)")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat must be >= 1, got {args.repeat}")
    case = load_case(args.case)
    # The first --variants seeds whose lattice can be built (a seed that inverts a triangle would be a failed
    # variant in the sweep and an error in the loop, and time nothing).
    trial = parse_sweep({"vary": {"lattice.seed": {"start": 0, "stop": 10 * args.variants}}}, "bench")
    seeds = [v.values["lattice.seed"] for v in variants(case, trial) if v.error is None]
    spec = parse_sweep({"sweep": {"t_end": args.t_end}, "vary": {"lattice.seed": seeds[:args.variants]}}, "bench")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        rows, pairs = [], []
        for rep in range(args.repeat):
            order = (1, 2) if rep % 2 == 0 else (2, 1)
            got = {w: sweep_run(case, spec, w, work, tag=f"-{rep}") for w in order}
            for w in order:
                got[w]["config"] += f" (repetition {rep + 1})" if args.repeat > 1 else ""
                rows.append(got[w])
            pairs.append((got[1]["wall"] - got[1]["fit"]) / (got[2]["wall"] - got[2]["fit"]))
        if not args.no_loop:
            rows.append(loop_run(case, spec, work))
        shutil.rmtree(work, ignore_errors=True)
    print(f"# hexbem sweep benchmark: {case.name}, {args.variants} seeds to t = {args.t_end:g} "
          f"(lattice.seed {', '.join(map(str, seeds[:args.variants]))})")
    print(f"# machine: {platform.node()}, {os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}; load before {os.getloadavg()[0]:.2f}")
    print(f"# command: python validation/bench_sweep.py --variants {args.variants} --t-end {args.t_end:g}"
          + (" --no-loop" if args.no_loop else "") + (f" --repeat {args.repeat}" if args.repeat > 1 else ""))
    print("| configuration | wall (s) | far-field fit (s) | cluster start and close (s) | worker warm-up (s) | "
          "variants / min | run per variant (s) | overhead / run | of which once per sweep | idle tail | "
          "between variants: scheduling and IO / run | far fields computed | ok |")
    print("| --- " * 13 + "|")
    for r in rows:
        share = (r["once"] + r["warm_up"]) / len(seeds[:args.variants]) / r["run"]
        print(f"| {r['config']} | {r['wall']:.1f} | {r['fit']:.1f} | {r['once']:.1f} | {r['warm_up']:.1f} | "
              f"{r['per_minute']:.2f} | {r['run']:.2f} | {100 * r['overhead']:.1f} % | {100 * share:.1f} % | "
              f"{100 * r['tail']:.1f} % | {1e3 * r['between']:.0f} ms = {100 * r['between'] / r['run']:.2f} % | "
              f"{r['far_fields']} | {r['ok']} |")
    one, two = rows[0], rows[1]
    if args.repeat == 1:
        print(f"\nspeed-up of 2 workers over 1 (variants per minute, fit included): "
              f"{two['per_minute'] / one['per_minute']:.2f}; without the one-off fit: {pairs[0]:.2f}")
    else:
        print(f"\nspeed-up of 2 workers over 1 without the one-off fit, per repetition (adjacent pairs): "
              f"{', '.join(f'{x:.2f}' for x in pairs)}; median {statistics.median(pairs):.2f}, "
              f"range {min(pairs):.2f}–{max(pairs):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
