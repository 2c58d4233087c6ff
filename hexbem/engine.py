"""Many runs of one case: variants in, runs keyed by hash, results on disk, one far field, Dask as executor.

:class:`Engine` runs a list of :class:`~hexbem.sweep.Variant` objects. Each variant's results go to
``runs/<name>.nc`` (``name`` = :func:`hexbem.sweep.variant_name`, a hash of its case text, end time and
hexbem's code) with a record ``runs/<name>.json`` (status, one-line reason, wall time, values). A
variant whose complete result is on disk (``complete = 1`` and the same hash) is not run again; a
partial, failed or missing one is (re)run. Files are written atomically, so an interrupted sweep
leaves finished variants intact and nothing half-written.

The far field: variants that share N, ζ and the far-field settings share one modal fit or sampled
kernel. :meth:`Engine.prepare` computes each distinct one once, in the calling process and for the
longest window any of them needs, into the store ``store`` (:mod:`hexbem.cache`) before any variant
runs; the workers then only read it (under the store's shared lock). On a cluster the store and the
runs directory must be on a file system every worker sees.

Executors: ``"dask"`` submits every variant to a Dask ``distributed`` scheduler: a local cluster of
processes with one thread each (``workers``, default the cores), or a running scheduler
(``scheduler = "tcp://host:8786"``), so the same sweep runs on a workstation or an HPC cluster. A
worker that dies mid-run has its variant rescheduled by Dask (up to its ``allowed-failures``); finished
variants are on disk already. ``"serial"`` runs the variants one after the other in this process (no
Dask needed).
"""

from __future__ import annotations

import json
import os
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from .atomic import write_text

__all__ = ["Engine", "Job", "Record", "run_variant", "finished", "EngineUnavailable"]

class EngineUnavailable(RuntimeError):
    """The executor asked for cannot be used here (Dask is not installed, or the scheduler cannot be reached)."""


@dataclass
class Record:
    """What became of one variant: ``status`` "ok" or "failed" with a one-line ``reason``."""

    name: str
    status: str
    reason: str = ""
    wall: float = 0.0
    values: dict = field(default_factory=dict)
    label: str = ""
    reused: bool = False

    def to_json(self) -> str:
        return json.dumps({k: v for k, v in self.__dict__.items() if k != "reused"}, sort_keys=True, default=str)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) < 400 else text[:397] + "..."


def run_variant(text: str, directory: str, t_end: float, out: str, store: str | None, name: str,
                values: dict, label: str, progress=None) -> dict:
    """Run one variant (its case text, read as if in ``directory``) to ``t_end``, write its results to ``out``
    atomically (with ``variant`` = ``name``), and its record beside it; returns the record as a dict.

    Runs in a worker process: everything it needs is in its arguments. A run that cannot start, or stops
    early (solver failure, event storm), is a "failed" record with its reason; its partial results are
    written too (``complete = 0``).
    """
    start = time.perf_counter()
    out = Path(out)
    try:
        with _local_dask_scheduler():
            record = _run(text, directory, t_end, out, store, name, values, label, progress, start)
    except Exception as exc:   # any failure of one variant is recorded, and the sweep goes on
        record = Record(name, "failed", _one_line(exc), time.perf_counter() - start, values, label)
    write_text(out.with_suffix(".json"), record.to_json())
    return record.__dict__


def _local_dask_scheduler():
    """A context in which dask computes in this thread: xarray asks dask for its scheduler when it writes a
    file, and inside a Dask worker that would open a client back to the scheduler, one per task (which then
    outlives the worker's loop at shutdown); a run needs none."""
    import contextlib

    try:
        import dask
    except ImportError:
        return contextlib.nullcontext()
    return dask.config.set(scheduler="synchronous")


def _run(text, directory, t_end, out, store, name, values, label, progress, start) -> Record:
    """The body of :func:`run_variant`: parse, check, simulate, write; raises on a variant that cannot run."""
    import dataclasses
    import tomllib

    from .case import lattice_error, parse_case
    from .results import write_dataset
    from .simulation import simulate

    case = parse_case(tomllib.loads(text), Path(directory), origin=f"variant {name}")
    error = lattice_error(case)
    if error:
        raise ValueError(error)
    case = dataclasses.replace(case, text=text)
    ds, hist = simulate(case, t_end=t_end, store=store, progress=progress)
    ds.attrs.update(variant=name, variant_label=label, wall_s=time.perf_counter() - start)
    write_dataset(ds, out)
    return Record(name, "ok" if hist.complete else "failed", "" if hist.complete else hist.message,
                  time.perf_counter() - start, values, label)


def finished(path: Path, name: str, stopped: bool = False) -> bool:
    """Whether ``path`` holds the complete results of variant ``name`` (``complete = 1``; cheap: reads the
    attributes only). With ``stopped`` also a run that ended early by itself (a solver failure or an event
    storm, which a rerun would repeat), but never one that was interrupted."""
    if not path.is_file():
        return False
    try:
        import netCDF4

        with netCDF4.Dataset(path) as nc:
            if str(getattr(nc, "variant", "")) != name:
                return False
            if int(getattr(nc, "complete", 0)) == 1:
                return True
            return stopped and not str(getattr(nc, "status", "")).startswith("interrupted")
    except OSError:
        return False


def _local_cluster(LocalCluster, n_workers: int):
    """A local cluster of ``n_workers`` processes with one thread each, whose workers ignore SIGINT: a Ctrl-C in
    the terminal reaches the whole process group, and only this process should act on it (it stops the
    sweep and closes the cluster, which ends the workers); otherwise each worker prints a traceback.

    The scheduler's HTTP server takes a free port (``dashboard_address=":0"``): with None it still tried 8787,
    and a second cluster on the machine (another user's sweep, or two tests at once) printed Dask's "Port 8787
    is already in use" warning even under ``--quiet``.

    Dask's own log messages below CRITICAL are silenced. A variant's failure reaches the engine as the task's
    exception (recorded with its reason), so the logs add nothing a user needs. And when a Ctrl-C closes the
    scheduler, a worker whose heartbeat was on its way logs an ERROR with a traceback ("Failed to communicate
    with scheduler during heartbeat"; one interrupted sweep in several under load, in CI)."""
    import logging
    import signal
    import threading

    def start():
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                            silence_logs=logging.CRITICAL)

    if threading.current_thread() is not threading.main_thread():
        return start()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)     # inherited by the spawned workers
    try:
        return start()
    finally:
        signal.signal(signal.SIGINT, previous)


class Engine:
    """Run variants into ``runs_dir`` (see the module docstring).

    ``executor`` "dask" (``workers`` local processes, or ``scheduler`` an address) or "serial"; ``store`` the
    far-field store; ``progress`` a callable ``(done, total, note)`` or None; ``code`` the code version in the
    variants' names (default :func:`hexbem.codeversion.code_version`, hashed once here: hashing the sources
    takes 0.2 s, and per variant name it had added 3 s before a sweep of 16 variants started).
    """

    def __init__(self, runs_dir, store=None, executor: str = "dask", workers: int | None = None,
                 scheduler: str | None = None, progress=None, code: str | None = None):
        if executor not in ("dask", "serial"):
            raise ValueError(f"executor must be 'dask' or 'serial', got {executor!r}")
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.runs_dir = Path(runs_dir)
        self.store = None if store is None else str(store)
        self.executor, self.workers, self.scheduler = executor, workers, scheduler
        self.progress = progress
        if code is None:
            from .codeversion import code_version

            code = code_version()
        self.code = code
        self.far_fields_computed = 0
        self._dask = None            # (client, cluster or None) once started

    # --- what to run ----------------------------------------------------------------------------------

    def name(self, variant) -> str:
        from .sweep import variant_name

        return variant_name(variant, self.code)

    def path(self, variant) -> Path:
        return self.runs_dir / f"{self.name(variant)}.nc"

    def pending(self, variants) -> list:
        """The variants without a complete result on disk."""
        return [v for v in variants if not finished(self.path(v), self.name(v))]

    def prepare(self, variants) -> int:
        """Compute every distinct far field of ``variants`` once (longest window first) into the store; returns
        how many were computed (the rest were in the store already)."""
        from .simulation import far_field_kernel

        seen = set()
        before = self._store_files()
        for v in sorted((v for v in variants if v.error is None and v.case.boundary.kind == "bem"),
                        key=lambda v: -v.end):
            b, c = v.case.boundary, v.case
            key = (c.lattice.N, c.medium.damping_ratio, b.far_field, b.far_field_N, b.kernel, b.kernel_tolerance,
                   b.kernel_dt, b.ilt)
            if key in seen:
                continue
            seen.add(key)
            far_field_kernel(c, v.end, store=self.store)
        self.far_fields_computed = len(self._store_files() - before)
        return self.far_fields_computed

    def _store_files(self) -> set:
        from .cache import store_root

        root = store_root(self.store)
        return {str(p) for p in root.rglob("*.nc")} if root.is_dir() else set()

    # --- running --------------------------------------------------------------------------------------

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def start(self) -> "Engine":
        """Start the executor now rather than at the first submitted variant (the Dask client and, without a
        scheduler address, the local cluster; nothing for the serial executor), so that its start-up can be
        timed or failed apart from the runs. :meth:`run` then leaves it open: close it with :meth:`close`."""
        if self.executor == "dask":
            self._client()
        return self

    def close(self):
        """Close the Dask client (and the local cluster this engine started), if any."""
        if self._dask is not None:
            client, cluster = self._dask
            self._dask = None
            try:
                client.close()
            finally:
                if cluster is not None:
                    cluster.close()

    def _client(self):
        """The Dask client, started on first use: a local cluster of processes with one thread each, or a
        client of the running scheduler ``scheduler``."""
        if self._dask is None:
            try:
                from distributed import Client, LocalCluster
            except ImportError:
                raise EngineUnavailable("hexbem sweep needs Dask: pip install 'hexbem[sweep]' (dask and "
                                        "distributed)") from None
            cluster = None
            try:
                # Not the process's default client: dask.compute() elsewhere in a user's program stays as it was.
                if self.scheduler:
                    # The connect timeout is Dask's distributed.comm.timeouts.connect (30 s unless configured).
                    client = Client(self.scheduler, set_as_default=False)
                else:
                    cluster = _local_cluster(LocalCluster, self.workers or os.cpu_count() or 1)
                    client = Client(cluster, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                if cluster is not None:
                    cluster.close()
                raise EngineUnavailable(f"cannot reach the Dask scheduler {self.scheduler}: {_one_line(exc)}") \
                    from None
            self._dask = (client, cluster)
        return self._dask[0]

    def submit(self, variant, out, name: str | None = None, progress=None) -> "Job":
        """Start one variant, its results to ``out`` (a path), and return its :class:`Job`. With the serial
        executor it runs here and now (``progress(t, n_events)`` follows it); with Dask it is submitted and the
        job waits for it when asked for its record."""
        name = name or self.name(variant)
        if variant.error is not None:   # refused before it could run: recorded, not submitted
            rec = Record(name, "failed", variant.error, 0.0, dict(variant.values), variant.label)
            write_text(Path(out).with_suffix(".json"), rec.to_json())
            return Job(name, record=rec)
        args = (variant.text, str(variant.case.directory), variant.end, str(out), self.store, name,
                dict(variant.values), variant.label)
        if self.executor == "serial":
            return Job(name, record=Record(**run_variant(*args, progress=progress)))
        future = self._client().submit(run_variant, *args, key=f"hexbem-{name}-{uuid.uuid4().hex[:8]}",
                                       pure=False)
        return Job(name, future=future, out=Path(out), variant=variant)

    def run(self, variants, runs_dir=None) -> list[Record]:
        """Run what is pending of ``variants`` (after :meth:`prepare`) into ``runs_dir`` (default the engine's);
        returns a record for every variant, in order (finished ones from disk, marked ``reused``)."""
        runs_dir = Path(runs_dir) if runs_dir is not None else self.runs_dir
        runs_dir.mkdir(parents=True, exist_ok=True)
        started_here = self._dask is None
        names = [self.name(v) for v in variants]
        records, jobs = {}, []
        try:
            for n, v in zip(names, variants):
                path = runs_dir / f"{n}.nc"
                if finished(path, n):
                    records[n] = _reused(path, n, v)
                elif v.error is not None:
                    records[n] = self.submit(v, path, n).result()
            done = len(records)
            self._report(done, len(variants), records, 0)
            todo = [(n, v) for n, v in zip(names, variants) if n not in records]
            if self.executor == "serial":
                for n, v in todo:
                    records[n] = self.submit(v, runs_dir / f"{n}.nc", n).result()
                    done += 1
                    self._report(done, len(variants), records, 0)
            elif todo:
                from distributed import as_completed

                jobs = [self.submit(v, runs_dir / f"{n}.nc", n) for n, v in todo]
                by_future = {job.future: job for job in jobs}
                slots = len(self._client().scheduler_info().get("workers", {})) or 1
                remaining = len(jobs)
                for future in as_completed(list(by_future), loop=self._client().loop):
                    job = by_future[future]
                    remaining -= 1
                    records[job.name] = job.result()
                    done += 1
                    self._report(done, len(variants), records, min(slots, remaining))
        finally:
            pending = [job.future for job in jobs if not job.done()]
            try:
                if pending and self._dask is not None:
                    self._dask[0].cancel(pending)
            finally:
                if started_here:
                    self.close()
        return [records[n] for n in names]

    def _report(self, done, total, records, running):
        if self.progress is not None:
            failed = sum(r.status == "failed" for r in records.values())
            self.progress(done, total, f"{failed} failed, {running} running")


def _reused(path: Path, n, v) -> Record:
    """The record of a finished variant, from its ``.json`` beside the results (rebuilt if that is lost)."""
    try:
        data = json.loads(path.with_suffix(".json").read_text())
        return Record(**{**data, "reused": True})
    except (OSError, ValueError, TypeError):
        return Record(n, "ok", "", 0.0, v.values, v.label, reused=True)


class Job:
    """One submitted variant: :meth:`result` is its :class:`Record` (waiting for it if it still runs). A task
    that Dask gave up on (its workers kept dying: ``KilledWorker``) is a failed record, written beside its
    results."""

    def __init__(self, name, record=None, future=None, out=None, variant=None):
        self.name, self.future, self.out, self.variant = name, future, out, variant
        self._record = record

    def done(self) -> bool:
        return self._record is not None or self.future.done()

    def result(self) -> Record:
        if self._record is None:
            try:
                self._record = Record(**self.future.result())
            except Exception as exc:   # the task itself failed, not the run inside it
                v = self.variant
                self._record = Record(self.name, "failed", f"{type(exc).__name__}: {_one_line(exc)}", 0.0,
                                      dict(v.values), v.label)
                write_text(self.out.with_suffix(".json"), self._record.to_json())
        return self._record

