"""The Python API of hexbem: run a case in memory, and solve its linear lattice in the Laplace domain.

Everything here is dimensionless (time in 1/ω0, displacement in ℓ, force in M ω0² ℓ); the SI scales of
a case are ``case.medium.scale(...)`` and :func:`hexbem.to_si` converts a results Dataset.

>>> import hexbem
>>> case = hexbem.load_case(hexbem.shipped_case_path("linear-N8"))
>>> small = case.replace({"lattice.N": 3, "boundary.kind": "fixed", "boundary.fixed_N": 5, "time.end": 2.0,
...                       "output.receivers": [[0, 0]]})
>>> ds = hexbem.simulate(small)
>>> ds.receiver_displacement.sel(receiver="(0, 0)", component="z").values[-1] > 0
np.True_
"""

from __future__ import annotations

import numpy as np

from .case import Case, CaseError

__all__ = ["simulate", "laplace_response"]


def _case(case) -> Case:
    if not isinstance(case, Case):
        raise CaseError(f"expected a hexbem.Case (from hexbem.load_case or hexbem.Case.from_dict), "
                        f"got {type(case).__name__}")
    return case


def simulate(case: Case, t_end: float | None = None, progress: bool = False):
    """Integrate ``case`` in time and return its results as an :class:`xarray.Dataset` (nothing written,
    except the far field's fit or kernel, which is cached for reuse, :mod:`hexbem.cache`).

    ``t_end`` (dimensionless, units of 1/ω0; default ``case.time.end``) ends the run early or late.
    ``progress`` shows progress on stderr (a bar on a terminal, plain lines otherwise).

    The Dataset's schema is that of :mod:`hexbem.results`: ``displacement(time, particle, component)``
    in ℓ, ``receiver_displacement(time, receiver, component)`` selectable by name
    (``ds.receiver_displacement.sel(receiver="(8, 4)")``), element ``state``, energies, the event log
    and diagnostics. ``ds.attrs["complete"]`` is 0 if the run stopped early (``ds.attrs["status"]``
    says why); the times computed until then are kept.

    Raises :class:`~hexbem.case.CaseError` for a bad argument and ``ValueError`` when the far field cannot
    reach its accuracy.

    >>> import hexbem
    >>> case = hexbem.Case.from_dict({"lattice": {"N": 2}, "boundary": {"kind": "fixed", "fixed_N": 4},
    ...                               "time": {"end": 1.0}})
    >>> ds = simulate(case)
    >>> ds.sizes["time"], ds.attrs["complete"], list(ds.receiver.values)
    (11, 1, ['(0, 0)', '(1, 1)'])
    """
    from .progress import FarFieldProgress, RunProgress, choose_mode
    from .simulation import simulate as run

    case = _case(case)
    if t_end is not None and not (isinstance(t_end, (int, float)) and np.isfinite(t_end) and t_end > 0):
        raise CaseError(f"t_end must be a number > 0 (dimensionless time), got {t_end!r}")
    if not isinstance(progress, bool):
        raise CaseError(f"progress must be True or False, got {progress!r}")
    mode = choose_mode(quiet=not progress)
    t_end = case.time.end if t_end is None else float(t_end)
    run_bar, far_bar = RunProgress(case.name, t_end, mode), FarFieldProgress(case, mode)
    try:
        ds, _ = run(case, t_end=t_end, progress=run_bar, kernel_progress=far_bar)
    finally:
        run_bar.close()
        far_bar.close()
    return ds


def laplace_response(case: Case, s, receivers=None) -> np.ndarray:
    """Laplace transform ũ(s) of the displacements at ``receivers`` of the case's *linear* lattice (every
    element in stick, Kelvin–Voigt with frozen geometry) under the case's load, closed by its boundary.

    - ``boundary.kind = "bem"`` with the half-plane far field: the near field with the boundary equation
      (Eq. 44), :func:`hexbem.laplace.bkv_response`;
    - ``boundary.kind = "fixed"``: the big lattice of dimension ``fixed_N`` with its Γ held fixed.

    ``s`` is dimensionless (units of ω0), a complex scalar or array with Re s > 0; ``receivers`` are (m, n)
    pairs (default ``case.output.receivers``). Returns ũ in ℓ/ω0 (the transform of the dimensionless
    displacement over dimensionless time), shape ``s.shape + (len(receivers), 2)``, components (x, z).
    Its inverse transform is the linear run's displacement history (:mod:`hexbem.ilt`).

    >>> import hexbem
    >>> case = hexbem.load_case(hexbem.shipped_case_path("linear-N8"))
    >>> case = case.replace({"lattice.N": 2, "output.receivers": [[0, 0]]})
    >>> u = laplace_response(case, [0.5 + 0.5j, 1.0], receivers=[(0, 0)])
    >>> u.shape
    (2, 1, 2)
    """
    from .laplace import bkv_response

    case = _case(case)
    receivers = case.output.receivers if receivers is None else receivers
    try:
        receivers = [tuple(int(v) for v in p) for p in receivers]
        assert all(len(p) == 2 for p in receivers)
    except (TypeError, ValueError, AssertionError):
        raise CaseError(f"receivers must be (m, n) pairs of integers, got {receivers!r}") from None
    s = np.asarray(s, dtype=complex)
    if not np.all(np.isfinite(s)) or np.any(s.real <= 0):
        raise CaseError("s must be finite with Re s > 0 (dimensionless, units of ω0)")
    b = case.boundary
    zeta = case.medium.damping_ratio
    loads = case.loads()
    out = np.zeros(s.shape + (len(receivers), 2), dtype=complex)
    try:
        if b.kind == "bem":
            if b.far_field != "half-plane":
                raise CaseError(f"laplace_response: [boundary] far_field = {b.far_field!r} is not supported; it "
                                "solves the half-plane far field (or kind = 'fixed')")
            lat = case.build_lattice()
            for load in loads:
                out += bkv_response(s, lat, load.particle, load.direction, load.laplace, receivers, zeta=zeta,
                                    medium=case.layering)
        else:
            out = _fixed_response(case, s, receivers, loads)
    except ValueError as exc:
        raise CaseError(f"laplace_response: {exc}") from None
    return out


def _fixed_response(case, s, receivers, loads) -> np.ndarray:
    """(M s² + C s + K) ũ = F̃ on the free particles of the case's ``fixed_N`` lattice (Γ held fixed)."""
    import scipy.sparse.linalg as spla

    from .assembly import lattice_matrices

    lat = case.reference_lattice()
    M, C, K = lattice_matrices(lat, case.medium.damping_ratio)
    free = np.flatnonzero(~lat.on_gamma)
    dofs = (2 * free[:, None] + np.arange(2)).ravel()
    M, C, K = (A.tocsr()[dofs][:, dofs].tocsc() for A in (M, C, K))
    position = {int(p): k for k, p in enumerate(free)}
    try:
        rec = [position[lat.index(*p)] for p in receivers]
    except KeyError as exc:
        raise ValueError(f"receiver {exc.args[0]} is not a free particle of the fixed lattice") from None
    out = np.empty(s.shape + (len(receivers), 2), dtype=complex)
    for idx in np.ndindex(s.shape):
        sk = complex(s[idx])
        f = np.zeros(len(dofs), dtype=complex)
        for load in loads:
            k = position[lat.index(*load.particle)]
            f[2 * k:2 * k + 2] += np.asarray(load.direction) * complex(load.laplace(sk))
        u = spla.spsolve((sk * sk * M + sk * C + K).tocsc(), f)
        out[idx] = u.reshape(-1, 2)[rec]
    return out
