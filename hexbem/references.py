"""The validation report's references: the half-plane in the Laplace domain and, by inverse Laplace, in time.

:func:`laplace_comparison` solves the linear BKV near field with its boundary equation and the half-plane at
s = iΩ, and :func:`laplace_errors` measures their difference; :func:`halfplane_reference` is the half-plane's
time response by inverse Laplace transform (:mod:`hexbem.halfplane`), the exact answer a linear ``bem`` run is
compared with. :func:`probe_half_plane` says whether the half-plane far-field kernel works in this
installation and :func:`kernel_error` what a run's kernel error estimate is. A reference this installation
cannot compute raises :class:`Unavailable`. Caching them is :meth:`hexbem.runner.Runner.cached`'s job.
"""

from __future__ import annotations

import tempfile
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import simulation as sim
from .case import CASE_FILE, load_case
from .metrics import max_relative_difference
from .tomltext import dump_toml, merge

if TYPE_CHECKING:
    from .runner import RunResult


def laplace_comparison(case, N: int, receivers, omega, progress=None, sigma: float = 0.0) -> dict:
    """F̃(s), and ũ(s) at ``receivers`` of the medium (the half-plane, or the case's layered medium) and of the
    linear BKV near field of dimension ``N`` with the boundary equation (44), at s = σ + iΩ: arrays ``pulse``
    (n,), ``half`` and ``bkv`` (n, R, 2). A layered medium needs σ > 0 (its Green's function is computed on
    Re s > 0)."""
    from . import laplace
    from .lattice import build_lattice

    s = float(sigma) + 1j * np.asarray(omega, float)
    pulse = case.pulse()
    lay = case.layering
    far = dict(zeta=case.medium.damping_ratio) if lay is None else dict(medium=lay)
    lat = build_lattice(N)
    half = np.empty((len(s), len(receivers), 2), complex)
    bkv = np.empty_like(half)
    chunk = max(1, len(s) // 10)
    for k in range(0, len(s), chunk):
        sl = slice(k, k + chunk)
        half[sl] = laplace.halfplane_response(s[sl], case.load.particle, case.load.direction, pulse.laplace,
                                              receivers, **far)
        bkv[sl] = laplace.bkv_response(s[sl], lat, case.load.particle, case.load.direction, pulse.laplace,
                                       receivers, zeta=case.medium.damping_ratio, medium=lay)
        if progress:
            progress(min(k + chunk, len(s)), len(s))
    return {"omega": np.asarray(omega, float), "pulse": pulse.laplace(s), "half": half, "bkv": bkv}


def laplace_errors(bkv, half, receivers, negligible: float = 1e-10) -> dict:
    """Per receiver, [x, z] :func:`max_relative_difference` of the BKV against the half-plane response (arrays
    (n, R, 2)); None for a component that is negligible (below ``negligible`` of the largest) in the reference,
    such as u_x under a vertical load on the symmetry axis, where the ratio would only compare rounding.

    >>> h = np.zeros((3, 1, 2), complex); h[:, 0, 1] = [1, 2, 3]
    >>> laplace_errors(h * (1 + 1e-13), h, [(0, 0)])[(0, 0)][0] is None
    True
    """
    bkv, half = np.asarray(bkv), np.asarray(half)
    top = float(np.abs(half).max()) or 1.0
    out = {}
    for i, r in enumerate(receivers):
        out[tuple(r)] = [None if float(np.abs(half[:, i, c]).max()) < negligible * top else
                         max_relative_difference(bkv[:, i, c], half[:, i, c]) for c in range(2)]
    return out


class Unavailable(RuntimeError):
    """A reference that this installation cannot compute; the message says why."""


def halfplane_reference(case, t, receivers, tol: float = 1e-10, progress=None) -> dict:
    """The half-plane's (or the case's layered medium's) displacement at ``receivers`` for the case's load by
    inverse Laplace transform
    (:func:`hexbem.halfplane.time_response`, de Hoog), on the times ``t`` (t = 0 is set to rest): ``values``
    (len(t), R, 2) and ``error`` (its own estimate, max error / max|u|). Raises :class:`Unavailable`
    without the module."""
    try:
        from . import halfplane
    except ImportError as exc:
        raise Unavailable(f"hexbem.halfplane is not available ({exc})") from None
    fn = getattr(halfplane, "time_response", None)
    if fn is None:
        raise Unavailable("hexbem.halfplane has no time_response")
    t = np.asarray(t, float)
    pos = t > 0
    values = np.zeros((len(t), len(receivers), 2))
    kwargs = {"progress": progress} if progress else {}
    try:
        medium = dict(zeta=case.medium.damping_ratio) if case.layering is None else dict(medium=case.layering)
        res = fn(case.load.particle, case.load.direction, case.pulse(), [tuple(r) for r in receivers], t[pos],
                 tol=tol, method="dehoog", **medium, **kwargs)
    except (TypeError, NotImplementedError) as exc:
        raise Unavailable(f"hexbem.halfplane.time_response could not be used: {exc}") from None
    values[pos] = np.asarray(res.values, float)
    params = getattr(res, "params", {}) or {}
    est = params.get("estimate")
    if est is None:
        err = np.asarray(getattr(res, "error", np.nan), float)
        scale = float(np.abs(values).max()) or 1.0
        est = float(np.max(err)) / scale if err.size else float("nan")
    return {"values": values, "error": np.asarray(float(est)),
            "reached": np.asarray(bool(params.get("reached", True)))}


def probe_half_plane(cases_dir: Path) -> tuple[bool, str]:
    """Whether a ``bem`` half-plane run works in this installation (a tiny N = 1 run to t = 0.3)."""
    data = tomllib.loads((Path(cases_dir) / "linear-N8" / CASE_FILE).read_text())
    data = merge(data, {"lattice": {"N": 1}, "time": {"end": 0.3, "output_interval": 0.1},
                        "output": {"receivers": [[0, 0]]}, "boundary": {"kind": "bem", "far_field": "half-plane"}})
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / CASE_FILE).write_text(dump_toml(data))
        try:
            case = load_case(tmp)
            sim.simulate(case)
        except sim.UnsupportedCase as exc:
            return False, str(exc)
        except Exception as exc:  # noqa: BLE001 - any failure means: do not rely on it
            return False, f"{type(exc).__name__}: {exc}"
    return True, ""


def kernel_error(result: RunResult) -> tuple[float | None, str]:
    """The far-field kernel's error estimate of a ``bem`` run (relative to max|β̈|) and how it was found."""
    case = result.case
    b = case.boundary
    if b.kind != "bem":
        return None, "no kernel (fixed lattice)"
    for key in ("kernel_error", "kernel_error_estimate"):
        if key in result.ds.attrs:
            return float(result.ds.attrs[key]), f"results attribute {key}"
    if b.far_field == "finite":
        return 0.0, f"exact modal kernel of the finite far field (N_F = {b.far_field_N}); rounding only"
    try:
        from .kernelstore import kernel_for_case

        kr = kernel_for_case(case, t_end=float(result.ds.time.values[-1]))
        return float(kr.error), "hexbem.kernelstore.kernel_for_case(case).error"
    except Exception as exc:  # noqa: BLE001
        return None, f"not available ({type(exc).__name__}: {exc})"

