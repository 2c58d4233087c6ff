"""Physical invariants of a hexbem run, checked on its results Dataset (shared by the test modules).

Each check relies on physics, not on how hexbem integrates: the event log and the sampled states agree,
no bonded particle passes through another, inversions are reported, the energy balance closes to the
integration error, and the far field is passive.
"""

import numpy as np
import pytest

from hexbem import rheology as rh


def check_events_match_states(ds):
    """Every change of an element's state between consecutive output times has logged events in that
    interval, the first leaving the old state and the last arriving in the new one."""
    state = ds.state.values
    t = ds.time.values
    ev_t, ev_el = ds.event_time.values, ds.event_element.values
    ev_from, ev_to = ds.event_from.values, ds.event_to.values
    for k in range(1, len(t)):
        for el in np.flatnonzero(state[k] != state[k - 1]):
            sel = (ev_el == el) & (ev_t > t[k - 1] - 1e-12) & (ev_t <= t[k] + 1e-12)
            assert sel.any(), f"element {el} changed {state[k - 1, el]} → {state[k, el]} in ({t[k - 1]}, {t[k]}] " \
                              f"with no event"
            assert ev_from[sel][0] == state[k - 1, el] and ev_to[sel][-1] == state[k, el]
    # Conversely, every logged event chain of an element is continuous: each starts where the last ended.
    for el in np.unique(ev_el):
        f, to = ev_from[ev_el == el], ev_to[ev_el == el]
        assert f[0] == rh.STICK and np.all(f[1:] == to[:-1])


def check_locks_hold(ds, case, n_relock_bound=1000):
    """No BKV element is shorter than d_min (1 − h)^n, n the number of its re-locks (each lock may begin
    up to h d_lock inside the last one), here bounded by ``n_relock_bound``: no particle passes through
    a particle it is bonded to."""
    d_min = case.nonlinearity.lock_distance
    h = case.nonlinearity.hysteresis
    nonlinear = np.flatnonzero((ds.state.values != 0).any(axis=0))
    if nonlinear.size:
        shortest = float(ds.element_min_length_ratio.values[nonlinear].min())
        # 1e-6: IDA's tolerance on the constraint d = d_lock (rtol 1e-8 of d, with margin).
        assert shortest >= d_min * (1 - h) ** n_relock_bound - 1e-6, shortest


def check_inversions_reported(ds):
    """A run with an inverted triangle says so (with the triangle and the time); one without, does not."""
    inverted = ds.attrs["inverted_triangles"]
    assert (inverted > 0) == (ds.attrs["min_area_ratio"] < 0) == ("interpenetration_warning" in ds.attrs)


def check_energy_balance(ds, rtol, factor=100):
    """W_in = E_kin + E_stored + dissipated + radiated at every output time, to ``factor`` × ``rtol`` of
    max |W_in| (the integration error; each event restarts IDA at first order). The residual is recomputed
    here from the energy variables, and the file's ``energy_balance_residual`` must be that number; the
    ``energy_warning`` is there exactly when the residual exceeds the run's ``energy_tolerance``."""
    w = ds.work_input.values
    total = ds.energy_kinetic.values + ds.energy_stored.values + ds.energy_dissipated.values \
        + ds.energy_radiated.values
    residual = float(np.abs(w - total).max() / np.abs(w).max())
    assert ds.attrs["energy_balance_residual"] == pytest.approx(residual, rel=1e-12, abs=1e-300)
    assert residual <= factor * rtol, f"energy-balance residual {residual:.3e} > {factor} × rtol = {factor * rtol:g}"
    assert ("energy_warning" in ds.attrs) == (residual > ds.attrs["energy_tolerance"])
    # Dissipation only ever removes energy: the dissipated total never decreases.
    dissipated = ds.energy_dissipated.values
    assert np.diff(dissipated).min() >= -rtol * np.abs(w).max()


def check_radiated_energy(ds):
    """The far field is passive: the energy transferred into it through Γ starts at 0 and never decreases,
    to the integration error (rtol × max |W_in|, rtol the run's ``solver_rtol``).

    Measured (issue 17): ``energy_radiated`` of bem runs, N = 4 nonlinear, 2 MN into the ground, along the
    surface and obliquely out of it, end 20, default recursive far field, rtol 1e-8, sampled every 0.5 and
    every 0.1: it never decreased (0 decreases in 3 × 200 intervals; the smallest increment after the wave
    reaches Γ, t > 5, is 2.2e-4 max W per 0.1). Passivity alone would only require ≥ 0: the damped half-plane
    (ζ = 0.2) could return some energy, but here it does not, so monotonicity is asserted. For a fixed
    boundary the far field is part of the lattice and nothing is radiated: the variable is 0.
    """
    radiated = ds.energy_radiated.values
    scale = float(np.abs(ds.work_input.values).max())
    tol = ds.attrs["solver_rtol"] * scale
    assert radiated[0] == 0.0
    assert radiated.min() >= -tol
    assert np.diff(radiated).min() >= -tol, f"energy_radiated decreases by {-np.diff(radiated).min():.3e} > {tol:.3e}"
    if ds.attrs["boundary_kind"] == "fixed":
        assert np.all(radiated == 0.0)
