"""Runs the validation report's time-domain runs, or reuses their up-to-date results: variants in, results out.

A :class:`Runner` takes a :class:`~hexbem.plan.RunSpec` (a shipped case with overrides) and returns a
:class:`RunResult`. A variant is written to ``<runs>/<name>/case.toml`` so that ``hexbem run`` reproduces
it. Its runs go through the engine of sweeps (:class:`hexbem.engine.Engine`): the results go to
``<runs>/<name>.nc`` with the attribute ``variant``, the engine's hash of the case text, end time and code
version. A later call reuses a results file whose hash matches and that was not interrupted (also one that
stopped early by itself, which a rerun would repeat), and a second spec with the same hash in one session
gets the first one's results (``RunResult.same_as``); anything else is run: here, one after the other
(``workers = 1``), or on a local Dask cluster of ``workers`` processes. The far fields come from the
far-field store (:mod:`hexbem.cache`), computed once in this process before a run that needs them starts.
:meth:`Runner.cached` keeps other arrays (the Laplace-domain and inverse-Laplace references) the same way
in ``.npz`` files.

This module decides nothing about which runs to make (:mod:`hexbem.plan`, :mod:`hexbem.validate`) and
compares nothing (:mod:`hexbem.metrics`).
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path

import numpy as np

from . import __version__
from .atomic import atomic_path, write_text
from .case import CASE_FILE, CaseError, load_case
from .codeversion import RUN_CODE, code_version, git_commit
from .engine import Engine, finished
from .plan import RunSpec
from .results import read_dataset
from .sweep import Variant
from .tomltext import dump_toml, merge


class RunResult:
    """One run's results (``ds``, the results Dataset read from or written to ``path``), the case it ran
    (``case``, from ``case_dir``) and how it was obtained: ``reused`` (not simulated in this call), ``wall``
    (the simulation's wall time in s, also when reused) and ``same_as`` (the name of an earlier spec of this
    session with the same run hash, whose results these are).

    A run submitted to Dask (``Runner(workers > 1)``) is pending until ``ds`` (or ``wall``) is first asked
    for, which waits for it; so a section that submits all its runs before it reads any runs them in
    parallel."""

    def __init__(self, name, case, case_dir, path, spec, *, reused=False, ds=None, wall=0.0, job=None,
                 on_done=None, source: "RunResult | None" = None):
        self.name, self.case, self.case_dir, self.path, self.spec = name, case, Path(case_dir), Path(path), spec
        self.reused = reused
        self.same_as = source.name if source is not None else ""
        self._ds, self._wall, self._job, self._on_done, self._source = ds, wall, job, on_done, source

    def _resolve(self):
        if self._ds is None and self._source is not None:
            self._ds, self._wall = self._source.ds, self._source.wall
        elif self._ds is None:
            record = self._job.result()
            if not self.path.is_file():
                raise RuntimeError(f"run {self.name} wrote no results: {record.reason}")
            self._ds = read_dataset(self.path)
            self._wall = float(self._ds.attrs.get("wall_s", record.wall))
            if self._on_done is not None:
                self._on_done(self, record)
        return self

    @property
    def ds(self):
        return self._resolve()._ds

    @property
    def wall(self) -> float:
        return self._resolve()._wall

    @property
    def complete(self) -> bool:
        """Whether the run reached its end time (the results attribute ``complete``)."""
        return bool(int(self.ds.attrs.get("complete", 0)))


def progress_bar(progress, **kw):
    """A tqdm bar with ``kw``, shown only when ``progress``."""
    from tqdm import tqdm

    return tqdm(disable=not progress, dynamic_ncols=True, **kw)


def _atomic_savez(path: Path, **arrays) -> Path:
    with atomic_path(path, ".npz") as tmp:
        np.savez(tmp, **arrays)
    return path


class Runner:
    """Runs or reuses :class:`~hexbem.plan.RunSpec` runs in ``runs_dir``, the shipped cases read from
    ``cases_dir``.

    - :meth:`run` (spec → :class:`RunResult`): one time-domain run, keyed by its run hash;
    - :meth:`cached` (name, key, compute → arrays): any other result, keyed by ``key`` and a code version;
    - :meth:`source_data`: a shipped case's TOML, which the specs' overrides apply to.

    It records ``results`` (spec name → :class:`RunResult`, in the order asked for), ``simulated`` (the names
    simulated rather than reused), ``by_hash`` (run hash → first result), ``code`` (the
    :func:`~hexbem.codeversion.code_version` of the runs) and ``commit`` (the git commit when they started).
    """

    def __init__(self, runs_dir: Path, cases_dir: Path, progress: bool = True, workers: int = 1):
        self.runs_dir = Path(runs_dir)
        self.cases_dir = Path(cases_dir)
        self.progress = progress
        self.code = code_version(RUN_CODE)
        # One worker runs in this process (with a progress bar per run); more are a local Dask cluster.
        self.engine = Engine(self.runs_dir, executor="serial" if workers == 1 else "dask", workers=workers,
                             code=self.code)
        self.commit = git_commit()          # read when the runs start: the code they ran with
        self.simulated: list[str] = []
        self.by_hash: dict[str, RunResult] = {}
        self.results: dict[str, RunResult] = {}

    def say(self, text: str):
        """Print a line above the progress bars (nothing without ``progress``)."""
        if self.progress:
            from tqdm import tqdm

            tqdm.write(text)

    def source_data(self, source: str) -> tuple[dict, str, Path]:
        """(TOML data, text, directory) of the shipped case ``source``."""
        path = self.cases_dir / source / CASE_FILE
        if not path.exists():
            raise CaseError(f"{path}: shipped case not found (cases directory {self.cases_dir})")
        text = path.read_text()
        return tomllib.loads(text), text, path.parent

    def prepare(self, spec: RunSpec):
        """(case, case_dir, case_text, t_end) of a spec; variants are written to runs/<name>/case.toml."""
        data, text, directory = self.source_data(spec.source)
        merged = merge(data, spec.overrides)
        if merged != data:
            header = (f"Variant of cases/{spec.source}, written by hexbem validate.\n"
                      f"Overrides: {json.dumps(spec.overrides, ensure_ascii=False)}")
            text = dump_toml(merged, header)
            directory = self.runs_dir / spec.name
            target = directory / CASE_FILE
            if not target.exists() or target.read_text() != text:
                write_text(target, text)
        case = load_case(directory)
        return case, directory, text, case.time.end

    def run(self, spec: RunSpec) -> RunResult:
        """The results of ``spec``: from this session or an up-to-date results file if its run hash matches,
        else run by the engine (here, or submitted to Dask and pending; see :class:`RunResult`). An
        interrupted run raises ``KeyboardInterrupt`` once its partial results are written."""
        case, directory, _, t_end = self.prepare(spec)
        variant = Variant(case, t_end=t_end)
        key = self.engine.name(variant)
        path = self.runs_dir / f"{spec.name}.nc"
        if key in self.by_hash:
            res = self.by_hash[key]
            out = RunResult(spec.name, case, directory, res.path, spec, reused=True, source=res)
            self.results[spec.name] = out
            return out
        if finished(path, key, stopped=True):
            try:
                ds = read_dataset(path)
            except (OSError, ValueError):
                ds = None
            if ds is not None:
                self.say(f"reused {path} (up to date)")
                res = RunResult(spec.name, case, directory, path, spec, reused=True, ds=ds,
                                wall=float(ds.attrs.get("wall_s", 0.0)))
                self.by_hash[key] = self.results[spec.name] = res
                return res
        self.engine.prepare([variant])      # the far field, once, here: workers only read it
        if self.engine.executor == "serial":
            bar = progress_bar(self.progress, total=t_end, desc=spec.name, unit="t", leave=False, position=1,
                               bar_format="{l_bar}{bar}| t = {n:.1f}/{total:g} [{elapsed}<{remaining}{postfix}]")

            def progress(t, n_events):
                bar.update(t - bar.n)
                bar.set_postfix_str(f"{n_events} events", refresh=False)

            try:
                job = self.engine.submit(variant, path, key, progress=progress)
            finally:
                bar.close()
        else:
            job = self.engine.submit(variant, path, key)
        res = RunResult(spec.name, case, directory, path, spec, job=job, on_done=self._finished)
        self.simulated.append(spec.name)
        self.by_hash[key] = self.results[spec.name] = res
        if self.engine.executor == "serial":
            res._resolve()
        return res

    def _finished(self, res: RunResult, record):
        if str(res._ds.attrs.get("status", "")).startswith("interrupted"):
            raise KeyboardInterrupt
        self.say(f"ran {res.name}: {res._ds.attrs.get('status', record.reason)}, "
                 f"{int(res._ds.attrs.get('solver_events', 0))} events, {res._wall:.1f} s")

    def close(self):
        """Stop the engine's workers (a no-op for the serial engine)."""
        self.engine.close()

    def cached(self, name: str, key_data: dict, compute, roots=RUN_CODE):
        """Arrays from ``runs/<name>.npz`` if its key matches ``key_data`` and the code version of the modules
        ``roots`` (and their imports), else ``compute()``."""
        key = hashlib.sha256(json.dumps({**key_data, "code": code_version(roots), "hexbem": __version__},
                                        sort_keys=True, default=str).encode()).hexdigest()
        path = self.runs_dir / f"{name}.npz"
        if path.exists():
            try:
                with np.load(path, allow_pickle=False) as z:
                    if str(z["_key"]) == key:
                        self.say(f"reused {path} (up to date)")
                        return {k: z[k] for k in z.files if k != "_key"}
            except (OSError, ValueError, KeyError):
                pass
        arrays = compute()
        _atomic_savez(path, _key=np.array(key), **arrays)
        return arrays

