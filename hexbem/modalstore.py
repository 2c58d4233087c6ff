"""Modal fits on disk and in the far-field store: netCDF files, and the fit of a case's far field.

:func:`modal_fit_for_case` keeps fits in the far-field store (:mod:`hexbem.cache`), shared by every case
directory and process, keyed by :func:`~hexbem.modal.modal_hash` (N, ζ, tol, check grid, code version — not the
window). The fit for a window T serves every request T' ≤ T (:meth:`~hexbem.modal.ModalFit.serves`: the quadrature
is accurate on its whole window; measured in tests/test_cache.py), so ``hexbem run --t-end 50`` then
``--t-end 30`` fits once, and a longer request fits anew and replaces the shorter fit.

A file holds the poles and residue vectors (float64), the per-time error estimate that
:meth:`~hexbem.modal.ModalFit.error_t_within` needs, and the fit's metadata; it is written atomically with a
checksum (:func:`hexbem.cache.write_checked`), and a damaged one is detected and recomputed.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import __version__
from . import cache
from .modal import ModalFit, modal_fit, modal_hash

__all__ = ["save_modal_fit", "load_modal_fit", "modal_store_path", "modal_fit_for_case"]


#: info entries stored as variables on ``check_time`` (per check time) rather than in the JSON attribute.
_HISTORIES = {"error_t_history": "estimated |beta_ddot_k - beta_ddot_(k-4)| per check time, max over entries, "
                                 "relative to max |beta_ddot_k| over the window",
              "beta_ddot_peak_history": "max |beta_ddot_k| over the entries per check time"}
#: info entries that are not kept in a file (the origin and path of a loaded fit are where it was found).
_NOT_STORED = ("hash", "origin", "path", "t_requested", "error_t_requested", *_HISTORIES)


def _modal_dataset(fit: ModalFit):
    import xarray as xr

    from .results import REFERENCE

    data = {"poles": xr.Variable(("pole",), fit.poles, {"units": "1", "long_name": "pole lambda_q (frequency squared, undamped)"}),
            "vectors": xr.Variable(("row", "pole"), fit.vectors,
                                   {"units": "1", "long_name": "rank-one residue vector v_q on Gamma (canonical order)"})}
    coords = cache.gamma_dof_coords(fit.N)
    if all(fit.info.get(name) is not None for name in _HISTORIES):
        hist = {name: np.asarray(fit.info[name], dtype=np.float64) for name in _HISTORIES}
        dt_check = float(fit.info["dt_check"])
        coords["check_time"] = ("check_time", dt_check * np.arange(1, len(hist["error_t_history"]) + 1),
                                {"units": "1", "long_name": "check times of the error estimate"})
        for name, long_name in _HISTORIES.items():
            data[name] = xr.Variable(("check_time",), hist[name], {"units": "1", "long_name": long_name})
    ds = xr.Dataset(data, coords=coords)
    info = {k: v for k, v in fit.info.items() if k not in _NOT_STORED}
    ds.attrs.update({
        "title": f"hexbem modal far-field compliance on Gamma, N = {fit.N}",
        "references": REFERENCE, "hexbem_version": __version__, "N": np.int32(fit.N), "zeta": fit.zeta,
        "t_window": fit.t_window, "tol": fit.tol, "error_t": fit.error_t, "error_s": fit.error_s,
        "blocks": np.int32(fit.blocks), "modal_hash": str(fit.info["hash"]),
        "info": cache.json_text(info),
    })
    if fit.medium is not None:
        ds.attrs["medium"] = json.dumps(fit.medium.fingerprint())
    return ds


def _fit_from_dataset(ds, path) -> ModalFit:
    if "poles" not in ds or "modal_hash" not in ds.attrs:
        raise ValueError(f"{path}: not a hexbem modal fit file")
    info = json.loads(ds.attrs.get("info", "{}"))
    for name in _HISTORIES:
        if name in ds:
            info[name] = np.asarray(ds[name].values, dtype=float)
    info.update(hash=str(ds.attrs["modal_hash"]), path=str(path))
    medium = None
    if "medium" in ds.attrs:
        from .layers import Layering

        medium = Layering.from_fingerprint(json.loads(ds.attrs["medium"]))
    return ModalFit(N=int(ds.attrs["N"]), zeta=float(ds.attrs["zeta"]), t_window=float(ds.attrs["t_window"]),
                    tol=float(ds.attrs["tol"]), poles=np.asarray(ds.poles.values, dtype=float),
                    vectors=np.ascontiguousarray(ds.vectors.values, dtype=float),
                    error_t=float(ds.attrs["error_t"]), error_s=float(ds.attrs["error_s"]),
                    blocks=int(ds.attrs["blocks"]), info=info, medium=medium)


def save_modal_fit(fit: ModalFit, path) -> Path:
    """Write a fit to netCDF (atomic, float64, with a checksum: :func:`hexbem.cache.write_checked`).

    Variables ``poles`` (pole), ``vectors`` (row, pole) and, on ``check_time``, the per-time error
    estimate ``error_t_history`` and ``beta_ddot_peak_history`` (what :meth:`ModalFit.error_t_within`
    needs); attributes N, zeta, t_window, tol, error_t, error_s, blocks, ``modal_hash`` and ``info`` (JSON).
    """
    return cache.write_checked(_modal_dataset(fit), path)


def load_modal_fit(path) -> ModalFit:
    """Read a fit written by :func:`save_modal_fit`; raises :class:`hexbem.cache.DamagedEntry` (a ValueError)
    if its checksum does not match (files written before checksums are read unverified)."""
    return _fit_from_dataset(cache.read_checked(path, require=False), path)


def _case_request(case, t_end):
    """(N, ζ, window, tol, key) of a case's modal fit."""
    N = case.lattice.N
    zeta = float(case.medium.damping_ratio)
    t_win = float(case.time.end if t_end is None else t_end)
    tol = float(case.boundary.kernel_tolerance)
    return N, zeta, t_win, tol, modal_hash(N, zeta, tol, medium=case.layering)


def modal_store_path(case, t_end: float | None = None, store=None) -> Path | None:
    """The store file that :func:`modal_fit_for_case` would try first for ``case`` (window ``t_end``, default
    ``case.time.end``), or None if no stored fit is long enough (the next call fits).

    By name only (:func:`hexbem.cache.serving_entry`); the file is verified when it is used.
    """
    N, _, t_win, _, key = _case_request(case, t_end)
    return cache.serving_entry("modal", N, key, t_win, store)


def modal_fit_for_case(case, t_end: float | None = None, progress=None, store=None) -> ModalFit:
    """The modal fit of a ``bem`` case's far field (the half-plane, or its proportionally damped layered medium),
    from the far-field store or fitted and stored.

    N = ``case.lattice.N``, ζ = ``case.medium.damping_ratio``, window = ``t_end`` (default
    ``case.time.end``), tol = ``case.boundary.kernel_tolerance``. The store (:mod:`hexbem.cache`; root
    ``store``, default ``$HEXBEM_CACHE_DIR`` or the user cache directory) is shared by every case: the
    shortest stored fit of the same :func:`~hexbem.modal.modal_hash` whose window is ≥ the requested one and that
    :meth:`~ModalFit.serves` it is reused; otherwise a fit for exactly this window is computed
    (``progress`` as in :func:`modal_fit`) and stored — only if its estimate meets the tolerance — and
    the shorter fits of the key are deleted. A fit found damaged is removed with a warning and replaced.

    The returned fit keeps its own window (``t_window`` ≥ the request); ``info`` adds ``origin``
    ("reused" or "computed"), ``path`` (the store file), ``t_requested`` and ``error_t_requested``
    (:meth:`~ModalFit.error_t_within` the request).

    Raises ``ValueError`` ("requested accuracy not reached …") when the fit does not meet the tolerance.
    """
    N, zeta, t_win, tol, key = _case_request(case, t_end)

    def load(path):
        fit = _fit_from_dataset(cache.read_checked(path), path)
        cache.check_key(path, fit.info["hash"], key)
        return fit

    def compute():
        fit = modal_fit(N, zeta, t_win, tol, progress=progress, medium=case.layering)
        if not fit.reached:
            raise ValueError(f"requested accuracy not reached: modal fit estimate {fit.error_t:.2e} > tolerance "
                             f"{tol:.2e} (N = {N}, t_window = {t_win:g}, {fit.blocks} blocks); raise "
                             "[boundary] kernel_tolerance")
        return fit

    fit, path, origin = cache.fetch("modal", N, key, t_win, load=load, compute=compute, save=save_modal_fit,
                                    accept=lambda f: f.serves(t_win), store=store)
    info = dict(fit.info)
    info.update(origin=origin, path=str(path), t_requested=t_win, error_t_requested=fit.error_t_within(t_win))
    return replace(fit, info=info)
