"""Sampled kernels on disk and in the far-field store: netCDF files, and the kernels of a case's far field.

:func:`save_kernel` writes netCDF (xarray, atomic, float64, no _FillValue): variables ``beta``,
``beta_dot``, ``beta_ddot`` on (time, row, col), their per-time error estimates ``*_error`` on
(time), the Γ dofs' particle (m, n) and component on ``row``/``col``, and attributes N, zeta, dt,
t_end, tol, method, ``method_params`` (JSON), the error estimates, ``hexbem_version``,
``kernel_hash`` and the checksum ``sha256`` (:func:`hexbem.cache.checksum`, verified on load).
Size: 3·(J+1)·n²·8 bytes, 526 MB for N = 12 to t = 200 at dt = 0.05.

``kernel_hash`` (:func:`kernel_hash`) is the SHA-256 of everything that determines the kernel's
values on its grid: N, ζ, dt, tol, method, options and :data:`KERNEL_CODE_VERSION` — but not its
length. It is the key of the far-field store (:mod:`hexbem.cache`, shared by every case); the
file's ``t_end`` attribute says how far it reaches, and a kernel that reaches at least as far as a
request, with the same hash, serves it by slicing (the first ceil(t_end/dt)+1 times) if its error
estimates over the slice meet ``tol``. A kernel computed to a longer t_end has other windows beyond
the common range, so its values differ from a shorter computation by no more than the two error
estimates; both meet ``tol``. A longer request computes a new kernel, which replaces the shorter one.
"""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from types import MappingProxyType
from typing import Callable

import numpy as np

from . import __version__
from . import cache
from .convolution import SampledKernel
from .kernel import (KERNEL_CODE_VERSION, KERNELS, KernelResult, _LONG_NAMES, _check_inputs, _grid_points,
                     compute_kernel, kernel_hash)

__all__ = ["save_kernel", "load_kernel", "kernel_store_path", "kernel_for_case"]


def save_kernel(result: KernelResult, path) -> Path:
    """Write ``result`` to netCDF at ``path`` (atomically, float64, no _FillValue, with a checksum:
    :func:`hexbem.cache.write_checked`); returns the path.

    Variables ``beta``, ``beta_dot``, ``beta_ddot`` (time, row, col) and ``beta_error``,
    ``beta_dot_error``, ``beta_ddot_error`` (time): the estimated abs error per time, max over
    entries. Coordinates ``time`` (dimensionless), ``row``/``col`` (Γ dof index, canonical order
    with x, z interleaved), and on ``row`` the dof's particle ``dof_m``, ``dof_n`` and
    ``dof_component`` (0 = x, 1 = z); ``col`` has the same order.
    """
    return cache.write_checked(_kernel_dataset(result), path)


def _kernel_dataset(result: KernelResult):
    import xarray as xr

    from .results import REFERENCE

    k = result.kernel
    N, n = result.N, k.n
    t = result.t
    data = {}
    for name in KERNELS:
        data[name] = xr.Variable(("time", "row", "col"), np.ascontiguousarray(getattr(k, name), dtype=np.float64),
                                 {"units": "1", "long_name": _LONG_NAMES[name]})
        data[f"{name}_error"] = xr.Variable(
            ("time",), np.asarray(result.error_history[name], dtype=np.float64),
            {"units": "1", "long_name": f"estimated absolute error of {name}, largest over the entries"})
    coords = {
        "time": ("time", t, {"units": "1", "long_name": "dimensionless time t omega0"}),
        **cache.gamma_dof_coords(N),
        "col": ("col", np.arange(n, dtype=np.int32), {"long_name": "interface dof (same order as row)"}),
    }
    p = dict(result.params)
    method_params = {key: p[key] for key in ("options", "windows", "M", "T", "refinements", "nodes", "nodes_direct",
                                             "nodes_series", "unresolved_resonance") if key in p}
    ds = xr.Dataset(data, coords={key: xr.Variable(*v) for key, v in coords.items()})
    ds.attrs.update({
        "Conventions": "CF-1.11",
        "title": f"hexbem far-field compliance kernels on Gamma, N = {N}, {p.get('medium', 'half-plane')}",
        "medium": str(p.get("medium", "half-plane")),
        "source": f"hexbem {__version__}",
        "history": f"{datetime.now(timezone.utc).isoformat(timespec='seconds')} created by hexbem {__version__}",
        "references": REFERENCE,
        "hexbem_version": __version__,
        "N": np.int32(N),
        "zeta": float(p["zeta"]),
        "dt": float(k.dt),
        "t_end": float(p["t_end"]),
        "tol": float(p["tol"]),
        "method": str(result.method),
        "method_params": cache.json_text(method_params),
        "error": float(result.error),
        **{f"error_{name}": float(result.errors[name]) for name in KERNELS},
        "kernel_hash": str(p["kernel_hash"]),
        "kernel_code_version": str(p.get("kernel_code_version", KERNEL_CODE_VERSION)),
        "checks": cache.json_text(p.get("checks", {})),
        "wall_time": float(p.get("wall_time_computed", result.wall_time)),
        "time_beta": float(p.get("time_beta", float("nan"))),
        "time_combine": float(p.get("time_combine", float("nan"))),
    })
    return ds


def load_kernel(path) -> KernelResult:
    """Read a kernel file written by :func:`save_kernel` (fully into memory); raises
    :class:`hexbem.cache.DamagedEntry` (a ValueError) if its checksum does not match (files written
    before checksums are read unverified)."""
    return _result_from_dataset(cache.read_checked(path, require=False), path)


def _result_from_dataset(ds, path) -> KernelResult:
    missing = [v for v in KERNELS if v not in ds]
    if missing or "kernel_hash" not in ds.attrs:
        raise ValueError(f"{path}: not a hexbem kernel file (missing {missing or 'kernel_hash'})")
    dt = float(ds.attrs["dt"])
    arrays = {name: np.ascontiguousarray(ds[name].values, dtype=np.float64) for name in KERNELS}
    hist = {name: np.asarray(ds[f"{name}_error"].values, dtype=np.float64) for name in KERNELS}
    kernel = SampledKernel(dt=dt, **arrays)
    errors = {name: float(ds.attrs[f"error_{name}"]) for name in KERNELS}
    params = json.loads(ds.attrs.get("method_params", "{}"))
    params.update({
        "N": int(ds.attrs["N"]), "zeta": float(ds.attrs["zeta"]), "t_end": float(ds.attrs["t_end"]),
        "dt": dt, "tol": float(ds.attrs["tol"]), "method": str(ds.attrs["method"]),
        "kernel_hash": str(ds.attrs["kernel_hash"]), "kernel_code_version": str(ds.attrs.get("kernel_code_version", "")),
        "checks": json.loads(ds.attrs.get("checks", "{}")), "hexbem_version": str(ds.attrs.get("hexbem_version", "")),
        "wall_time_computed": float(ds.attrs.get("wall_time", float("nan"))),
        "time_beta": float(ds.attrs.get("time_beta", float("nan"))),
        "time_combine": float(ds.attrs.get("time_combine", float("nan"))),
        "path": str(path),
    })
    return KernelResult(kernel=kernel, error=errors["beta_ddot"], errors=MappingProxyType(errors),
                        error_history=MappingProxyType(hist), method=str(ds.attrs["method"]),
                        params=MappingProxyType(params), wall_time=0.0)


def _refuse_if_inaccurate(result: KernelResult, tol: float, where: str):
    worst = max(KERNELS, key=lambda name: result.errors[name])
    err = result.errors[worst]
    if not err <= tol:
        raise ValueError(
            f"requested accuracy not reached: estimated {err:.2e} > tolerance {tol:.2e} "
            f"(kernel {worst}, max abs error relative to its max, N = {result.N}, {where}); the estimate "
            f"cannot go below about 1e-10 (aliasing and rounding of de Hoog's sums): raise "
            f"[boundary] kernel_tolerance")


def _case_request(case, t_end):
    """(N, ζ, dt, tol, method, t_end, key) of a case's kernel request (checked); a layered medium's key is
    :func:`hexbem.layeredkernel.layered_kernel_hash`."""
    N = case.lattice.N
    zeta = float(case.medium.damping_ratio)
    dt = float(case.boundary.kernel_dt)
    tol = float(case.boundary.kernel_tolerance)
    method = str(case.boundary.ilt)
    t_req = float(case.time.end if t_end is None else t_end)
    _check_inputs(N, zeta, t_req, dt, tol, method)
    if case.layering is not None:
        from .layeredkernel import layered_kernel_hash

        return N, zeta, dt, tol, method, t_req, layered_kernel_hash(N, case.layering, dt, tol)
    return N, zeta, dt, tol, method, t_req, kernel_hash(N, zeta, dt, tol, method)


def kernel_store_path(case, t_end: float | None = None, store=None) -> Path | None:
    """The store file that :func:`kernel_for_case` would try first for ``case`` (up to ``t_end``, default
    ``case.time.end``), or None if no stored kernel reaches that far (the next call computes).

    By name only (:func:`hexbem.cache.serving_entry`); the file is verified when it is used.
    """
    N, *_, t_req, key = _case_request(case, t_end)
    return cache.serving_entry("kernel", N, key, t_req, store)


def kernel_for_case(case, progress: Callable[[int, int], None] | None = None,
                    t_end: float | None = None, store=None) -> KernelResult:
    """The kernels for ``case``, from the far-field store or computed and stored.

    A layered medium (``case.layering``) has its kernels from
    :func:`hexbem.layeredkernel.compute_layered_kernel`, stored under their own hash.

    Parameters: N = ``case.lattice.N``, ζ = ``case.medium.damping_ratio``, dt =
    ``case.boundary.kernel_dt``, tol = ``case.boundary.kernel_tolerance``, method =
    ``case.boundary.ilt``, up to ``t_end`` (default ``case.time.end``); ``store`` is the store root
    (:mod:`hexbem.cache`; default ``$HEXBEM_CACHE_DIR`` or the user cache directory), shared by
    every case.

    The shortest stored kernel with the same :func:`kernel_hash` that reaches ``t_end`` and meets the
    tolerance there is reused, sliced to ceil(t_end/dt) + 1 times. Otherwise the kernels are computed
    (``progress(done, total)`` per batch of nodes) and stored — only if they meet the tolerance — and
    the shorter kernels of the same hash are deleted. A stored kernel found damaged is removed with a
    warning and replaced.

    ``params["origin"]`` of the result is "reused" or "computed" and ``params["path"]`` the store file.

    Raises
    ------
    ValueError
        "requested accuracy not reached: estimated … > tolerance …" when the error estimate of any
        of the three kernels exceeds ``kernel_tolerance`` (nothing is written then), or when the
        method cannot deliver the kernels (``ilt = "talbot"``).
    """
    N, zeta, dt, tol, method, t_req, key = _case_request(case, t_end)
    need = _grid_points(t_req, dt) + 1
    where = f"t_end = {t_req:g}"

    def load(path):
        result = _result_from_dataset(cache.read_checked(path), path)
        cache.check_key(path, result.kernel_hash, key)
        return result

    def accept(result):
        if len(result.kernel.beta) < need:
            return False
        part = result.sliced(t_req) if len(result.kernel.beta) > need else result
        return max(part.errors.values()) <= tol

    def compute():
        if case.layering is not None:
            from .layeredkernel import compute_layered_kernel

            result = compute_layered_kernel(N, case.layering, t_req, dt, tol, progress=progress)
        else:
            result = compute_kernel(N, zeta, t_req, dt, tol, method, progress=progress)
        _refuse_if_inaccurate(result, tol, where)
        return result

    result, path, origin = cache.fetch("kernel", N, key, t_req, load=load, compute=compute, save=save_kernel,
                                       accept=accept, store=store)
    if len(result.kernel.beta) > need:
        result = result.sliced(t_req)
    _refuse_if_inaccurate(result, tol, where)
    params = dict(result.params)
    params.update(origin=origin, path=str(path))
    return KernelResult(kernel=result.kernel, error=result.error, errors=result.errors,
                        error_history=result.error_history, method=result.method,
                        params=MappingProxyType(params), wall_time=result.wall_time)
