"""From a case to a time-domain run and its results Dataset (the *experiment* layer).

:func:`build_dae` turns a :class:`~hexbem.case.Case` into a :class:`~hexbem.model.LatticeDAE`,
:func:`simulate` integrates it with :func:`hexbem.solver.integrate` and returns an
:class:`xarray.Dataset` in the schema of :mod:`hexbem.results`.

Boundary kinds:

- ``fixed``: the case's near field embedded in a regular lattice of dimension ``fixed_N`` whose own Γ
  is held fixed. Inside the case's near field the elements are the case's (BKV elements away from
  its Γ, its perturbation and weak clusters); outside they are linear Kelvin–Voigt elements with
  frozen geometry, i.e. the far field. Until the first reflection from the fixed edge returns
  (about 2·(fixed_N √3/2)/c_P, c_P = 0.612) this is the exact half-plane (hexbem.conventions §5).
- ``bem``: the case's near field alone, with the far field through the boundary equation (Eqs. 44–46,
  :mod:`hexbem.convolution`, with drift feedback at rate ``boundary.stabilization``).
  ``far_field = "half-plane"`` takes the kernels of :mod:`hexbem.kernel` (``kernel = "direct"``) or
  the modal fit of :mod:`hexbem.modal` (``kernel = "recursive"``), each computed once per case and
  reused; ``far_field = "finite"`` uses the exact modal kernel of the regular lattice out to a fixed
  edge (:func:`hexbem.farfield.finite_far_field_kernel`, or its modes in recursive mode).
"""

from __future__ import annotations

import numpy as np

from . import boundary as bd
from . import diagnostics as diag, geometry as geo, rheology as rh
from .convolution import HistoryConvolution
from .modalconvolution import ModalConvolution
from .farfield import FarFieldInterface, finite_far_field_kernel, finite_far_field_modes
from .loads import stop_times
from .model import LatticeDAE, element_constants
from .results import ENERGY_NAMES, make_dataset
from .solver import QUADRATURES, integrate


class UnsupportedCase(ValueError):
    """The case asks for something this version cannot run; the message says what."""


def check_layered(case) -> None:
    """:class:`UnsupportedCase` for what a layered medium (``[[medium.layers]]``) cannot run yet, with the
    reason and what to set instead."""
    lay = case.layering
    if lay is None:
        return
    b = case.boundary
    if b.kind == "fixed":
        return
    if b.far_field == "finite":
        raise UnsupportedCase("[boundary] far_field = 'finite' is the regular half-plane lattice to a fixed edge; "
                              "with [[medium.layers]] use far_field = 'half-plane' (the layered medium)")
    if b.kernel == "recursive":
        from .modal import check_proportional

        try:
            check_proportional(lay)
        except ValueError as exc:
            raise UnsupportedCase(f"[boundary] kernel = 'recursive': {exc}; set [boundary] kernel = \"direct\" "
                                  "(or damping ratios that make it equal)") from None


def build_dae(case, N_total: int | None = None, kernel=None):
    """The DAE of a case and the indices of the case's near-field particles and elements in it.

    ``kernel`` (a :class:`~hexbem.convolution.SampledKernel`) overrides the far field's kernel of a
    ``bem`` case. Returns ``(dae, lattice, particles, elements)``.
    """
    b = case.boundary
    N = case.lattice.N
    check_layered(case)
    if b.kind == "bem":
        lat = case.build_lattice()
        if kernel is None:
            kernel = far_field_kernel(case)
    else:
        lat = case.reference_lattice(N_total or b.fixed_N)
    zeta = case.medium.damping_ratio
    K_e, C_e = element_constants(lat, zeta)
    inside_p = geo.in_near_field(lat.mn, N)
    inside = inside_p[lat.bonds].all(axis=1)
    nlspec = case.nonlinearity
    # Elements touching Γ are Kelvin–Voigt with frozen geometry: the bonds along Γ are shared half and
    # half with the linear far field, so only this keeps the coupled system the one the far field assumes.
    # ``radius`` < N confines BKV and nonlinear geometry further, to the near field of that dimension away
    # from its interface: then a case of dimension N and one of dimension ``radius`` are the same system.
    # (The near field of dimension R ≤ N without its Γ lies inside that of N without its Γ.)
    R = nlspec.radius or N
    gamma_R = np.zeros(lat.n_particles, bool)
    gamma_R[[lat.index(*p) for p in geo.interface(R)]] = True
    active = geo.in_near_field(lat.mn, R)[lat.bonds].all(axis=1) & ~gamma_R[lat.bonds].any(axis=1)
    nonlinear = active & nlspec.enabled
    geometric = active & (nlspec.geometry == "nonlinear")
    F_hat = case.load_amplitude
    params = rh.ElementParams.from_rest_lengths(
        lat.rest_length[nonlinear], K_e[nonlinear], C_e[nonlinear],
        nlspec.bingham_damping_ratio * C_e[nonlinear],
        nlspec.friction_ratio * F_hat * (lat.fraction * lat.factor)[nonlinear],
        nlspec.lock_stiffness_ratio * K_e[nonlinear], d_min_ratio=nlspec.lock_distance, lock=nlspec.lock)
    if b.kind == "bem":
        free = np.arange(lat.n_particles)
        if isinstance(kernel, ModalConvolution):
            history = kernel
            history.stabilization = b.stabilization
        else:
            history = HistoryConvolution(kernel, stabilization=b.stabilization)
        far_mass = lat.far_mass_gamma if case.layering is None else bd.far_field_masses(N, case.layering)
        boundary = FarFieldInterface(gamma=lat.gamma, rows=lat.gamma, far_mass=far_mass,
                                     history=history)
    else:
        free = np.flatnonzero(~lat.on_gamma)
        boundary = None
    dae = LatticeDAE(position=lat.position, bonds=lat.bonds, mass=lat.mass, free=free, K_e=K_e, C_e=C_e,
                     nonlinear=nonlinear, params=params, geometric=geometric,
                     loads=tuple((lat.index(*load.particle), load.direction, load.signal) for load in case.loads()),
                     hysteresis=nlspec.hysteresis, impact_law=nlspec.impact,
                     boundary=boundary)
    return dae, lat, np.flatnonzero(inside_p), np.flatnonzero(inside)


def far_field_kernel(case, t_end: float | None = None, progress=None, store=None):
    """The far field of a ``bem`` case: a sampled kernel on [0, t_end] (``kernel = "direct"``), or its modal
    representation (``kernel = "recursive"``, a :class:`~hexbem.modalconvolution.ModalConvolution`). The half-plane's
    come from the far-field store ``store`` (default: :func:`hexbem.cache.store_root`)."""
    b = case.boundary
    t_end = case.time.end if t_end is None else t_end
    zeta = case.medium.damping_ratio
    check_layered(case)
    if b.far_field == "finite" and b.kernel == "recursive":
        lam, vectors = finite_far_field_modes(case.lattice.N, b.far_field_N)
        mf = np.repeat(case.build_lattice().far_mass_gamma, 2)
        return ModalConvolution(lam, vectors, zeta, np.diag(1.0 / mf))
    if b.far_field == "finite":
        return finite_far_field_kernel(case.lattice.N, b.far_field_N, zeta, b.kernel_dt, t_end)
    if b.kernel == "recursive":
        # The half-plane's compliance as damped oscillators (block Gauss quadrature of its Stieltjes
        # measure, hexbem.modal), accurate on the window (0, t_end]; fitted once per case and reused.
        from .modalstore import modal_fit_for_case

        return modal_fit_for_case(case, t_end=t_end, progress=progress, store=store).convolution()
    from .kernelstore import kernel_for_case

    return kernel_for_case(case, progress=progress, t_end=t_end, store=store).kernel


def simulate(case, t_end: float | None = None, progress=None, kernel_progress=None, store=None):
    """Run a case; returns ``(dataset, history)``. The dataset is marked ``complete = 0`` if the run stopped early.
    ``store`` is the far-field store (default: :func:`hexbem.cache.store_root`)."""
    t_end = case.time.end if t_end is None else t_end
    kernel = far_field_kernel(case, t_end, kernel_progress, store) if case.boundary.kind == "bem" else None
    if hasattr(kernel_progress, "close"):   # the far field is done: end its display before the run's starts
        kernel_progress.close()
    dae, lat, particles, elements = build_dae(case, kernel=kernel)
    dt = case.time.output_interval
    t_out = np.arange(1, int(np.floor(t_end / dt + 1e-9)) + 1) * dt
    hist = integrate(dae, t_out, rtol=case.solver.rtol, atol=case.solver.atol,
                     max_events=case.solver.max_events, stops=stop_times(case.loads()), progress=progress,
                     linear_solver=case.solver.linear_solver)
    return to_dataset(case, dae, lat, particles, elements, hist), hist


def energy_balance(ds) -> float:
    """max |W_in − (kinetic + stored + dissipated + radiated)| / max |W_in| over the run's output times: the
    largest absolute value of :func:`hexbem.diagnostics.balance_residual_series`."""
    return float(np.abs(diag.balance_residual_series(ds)).max())


def to_dataset(case, dae, lat, particles, elements, hist):
    """The results Dataset (schema of :mod:`hexbem.results`) of a run, including t = 0 at rest.

    Besides the energies and events it records what the run did to the medium (:mod:`hexbem.diagnostics`),
    as minima over the output times (excursions between two output times are not seen): the variables
    ``triangle_min_area_ratio``/``triangle_min_area_time`` of the near-field triangles and
    ``element_min_length_ratio``, and the global attributes ``min_area_ratio``, ``min_area_triangle``,
    ``min_area_time``, ``min_length_ratio``, ``min_length_element``, ``min_length_time`` (times
    dimensionless), ``inverted_triangles``, ``energy_tolerance`` (``[solver] energy_tolerance``) and, when
    they apply, the one-line ``energy_warning`` (residual above that tolerance) and
    ``interpenetration_warning`` (a triangle inverted).
    """
    med = case.medium
    n_t = len(hist.time) + 1
    n_dae = dae.size
    time = np.concatenate([[0.0], hist.time])
    Y = np.vstack([np.zeros(n_dae + len(QUADRATURES))] + hist.y)
    u = np.zeros((n_t, lat.n_particles, 2))
    v = np.zeros((n_t, lat.n_particles, 2))
    kinetic, stored = np.zeros(n_t), np.zeros(n_t)
    B = int(dae.nonlinear.sum())
    states = [np.zeros(B, np.int8)] + hist.state
    d_locks = [dae.params.d_min] + hist.d_lock
    for k in range(n_t):
        uf, vf, _ = dae.split(Y[k, :n_dae])
        u[k, dae.free], v[k, dae.free] = uf, vf
        kinetic[k], stored[k] = dae.energy(Y[k, :n_dae], rh.Modes(states[k], np.zeros(B, np.int8), d_locks[k]))
    state_all = np.zeros((n_t, lat.n_bonds), np.int8)
    state_all[:, dae.nonlinear] = np.asarray(states)
    q = Y[:, n_dae:]
    lock = np.zeros(n_t)
    for t_ev, cum in hist.lock_dissipated_at:
        lock[time >= t_ev - 1e-12] = cum
    energies = {
        "energy_kinetic": kinetic,
        "energy_stored": stored,
        "energy_dissipated": q[:, 1] + q[:, 2] + q[:, 3] + lock,
        "energy_dissipated_viscous": q[:, 1],
        "energy_dissipated_bingham": q[:, 2],
        "energy_dissipated_friction": q[:, 3],
        "energy_dissipated_lock": lock,
        "energy_radiated": q[:, 4],
        "work_input": q[:, 0],
    }
    # Events refer to nonlinear elements by their index among them; report lattice element indices.
    nl_index = np.flatnonzero(dae.nonlinear)
    to_local = {int(g): k for k, g in enumerate(elements)}
    ev_el = [to_local[int(nl_index[e])] for e in hist.event_element]
    pmap = {int(g): k for k, g in enumerate(particles)}
    local_bonds = np.array([[pmap[int(i)], pmap[int(j)]] for i, j in lat.bonds[elements]]).reshape(-1, 2)
    attrs = {
        "case": case.name,
        "case_toml": case.to_toml(),
        "case_directory": str(case.directory.resolve()),
        "boundary_kind": case.boundary.kind,
        "complete": int(hist.complete),
        "status": hist.message,
        "energy_balance_residual": 0.0,
        "lattice_N": case.lattice.N,
        **{f"solver_{k}": v for k, v in hist.stats.items()},
        "solver_rtol": case.solver.rtol,
        "solver_atol": case.solver.atol,
    }
    if case.boundary.kind == "fixed":
        attrs["fixed_N"] = case.boundary.fixed_N
    else:
        attrs["far_field"] = case.boundary.far_field
        attrs["far_field_N"] = case.boundary.far_field_N
    # What the run did to the medium (hexbem.diagnostics), over the output times: the near-field triangles
    # (all three vertices among ``particles``) in the local particle numbering, and the elements' d/d0.
    local_of = np.full(lat.n_particles, -1)
    local_of[particles] = np.arange(len(particles))
    triangles = local_of[lat.triangles[(local_of[lat.triangles] >= 0).all(axis=1)]]
    pos, u_near = lat.position[particles], u[:, particles]
    area = diag.area_ratio(pos, triangles, u_near)
    area_min, area_time = diag.min_over_time(area, time)
    length_min, length_time = diag.min_over_time(diag.length_ratio(pos, local_bonds, u_near), time)
    ds = make_dataset(
        time=time, time_scale=med.scale("time"), mn=lat.mn[particles], bonds=local_bonds,
        displacement=u_near, velocity=v[:, particles], state=state_all[:, elements], energies=energies,
        events={"time": hist.event_time, "element": ev_el, "from": hist.event_from, "to": hist.event_to},
        length_scale=med.scale("length"), velocity_scale=med.scale("velocity"), energy_scale=med.scale("energy"),
        attrs=attrs, title=f"hexbem run of case {case.name}", triangles=triangles,
        triangle_min_area_ratio=area_min, triangle_min_area_time=area_time, element_min_length_ratio=length_min,
        receivers=case.output.receivers, loads=case.loads(), force_scale=med.scale("force"))
    ds.attrs["energy_balance_residual"] = energy_balance(ds)
    tolerance = case.solver.energy_tolerance
    ds.attrs["energy_tolerance"] = tolerance
    k_a = int(np.argmin(area_min))
    ds.attrs.update(min_area_ratio=float(area_min[k_a]), min_area_triangle=k_a, min_area_time=float(area_time[k_a]))
    if len(length_min):
        k_l = int(np.argmin(length_min))
        ds.attrs.update(min_length_ratio=float(length_min[k_l]), min_length_element=k_l,
                        min_length_time=float(length_time[k_l]))
    warning = diag.energy_warning(ds, tolerance)
    if warning:
        ds.attrs["energy_warning"] = warning
    ds.attrs["inverted_triangles"] = int((area_min < 0).sum())
    first = diag.first_inversion(area, time)
    if first is not None:
        ds.attrs["interpenetration_warning"] = diag.interpenetration_warning(ds, *first, ds.attrs["inverted_triangles"])
        ds.attrs["first_inversion_time"] = float(first[1])
    return select_variables(ds, case.output.variables)


#: The results variables each ``output.variables`` name stands for (the fields of every particle or element).
FIELD_VARIABLES = {
    "displacement": ("displacement",),
    "velocity": ("velocity", "receiver_velocity"),
    "state": ("state",),
    "energy": tuple(ENERGY_NAMES),
}


def select_variables(ds, variables):
    """``ds`` without the fields that ``variables`` (``output.variables``) leaves out. The receiver
    displacements, the event log and the diagnostics stay: they are small, and the attributes (energy
    balance, area ratios) were computed from the full fields before they were dropped.

    >>> import xarray as xr
    >>> ds = xr.Dataset({"displacement": ("t", [0.0]), "velocity": ("t", [0.0]), "state": ("t", [0])})
    >>> list(select_variables(ds, ["displacement"]).data_vars)
    ['displacement']
    """
    keep = set(variables)
    drop = [name for field, names in FIELD_VARIABLES.items() if field not in keep for name in names if name in ds]
    return ds.drop_vars(drop)
