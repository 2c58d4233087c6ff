"""The lock rule on whole lattices (issue 12): an inelastic collision, the same at every restart.

Small near fields (N = 4) inside a big fixed lattice (N = 6), nonlinear, loaded at 1–4 MN in several
directions. Each run is checked against physics that does not depend on how hexbem integrates:

- no BKV element is shorter than its lock length allows (no particle passes through a particle it is
  bonded to); up to 2 MN no near-field triangle inverts, and any inversion is reported;
- the energy balance closes to the integration error (a tolerance tied to rtol);
- the state history and the event log agree: every change of state between two output times has a
  logged event, and the last one leads to the new state;
- restarting IDA at arbitrary times changes nothing but the integration error.
"""

import collections
import multiprocessing
import types
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from hexbem import rheology as rh
from hexbem.case import load_case
from hexbem.simulation import build_dae, simulate, to_dataset
from hexbem.solver import integrate

from invariants import (check_energy_balance, check_events_match_states, check_inversions_reported,
                        check_locks_hold, check_radiated_energy)

CASE = """
[lattice]
N = 4
perturbation = 0.16666666666666666
seed = 7
[nonlinearity]
enabled = true
lock = "{lock}"
[[nonlinearity.weak_clusters]]
center = [-1.0, 0.9]
radius = 1.0
[load]
amplitude = {amplitude}
direction = {direction}
[time]
end = {end}
output_interval = 0.5
[boundary]
kind = "fixed"
fixed_N = 6
[solver]
rtol = {rtol}
atol = {atol}
[output]
receivers = [[0, 0]]
"""


def _case(tmp_path, name="case", lock="rigid", amplitude=2.0e6, direction=(0.0, 1.0), end=20.0, rtol=1e-8,
          atol=1e-12):
    d = tmp_path / name
    d.mkdir()
    (d / "case.toml").write_text(CASE.format(lock=lock, amplitude=amplitude, direction=list(direction), end=end,
                                             rtol=rtol, atol=atol))
    return load_case(d)


AMPLITUDES = [1.0e6, 2.0e6, 3.0e6, 4.0e6]
# Into the ground, along the surface and obliquely into the ground: the loads that compress, where locks form.
DIRECTIONS = [(0.0, 1.0), (1.0, 0.0), (0.6, 0.8)]


def _simulated(directory):
    """(dataset, what of the history the tests read) of the case in ``directory``, in a worker process."""
    ds, hist = simulate(load_case(directory))
    return ds, types.SimpleNamespace(complete=hist.complete, message=hist.message)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    # The twelve runs are independent: two worker processes (the machine's two cores) halve the wall time.
    cases = {(amp, dr): _case(tmp_path_factory.mktemp("lock"), amplitude=amp, direction=dr)
             for amp in AMPLITUDES for dr in DIRECTIONS}
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        done = dict(zip(cases, pool.map(_simulated, [c.directory for c in cases.values()])))
    return {key: (cases[key], *done[key]) for key in cases}


# The twelve runs of the matrix take about a minute: behind the `slow` marker, which CI still runs.
@pytest.mark.slow
@pytest.mark.parametrize("amplitude", AMPLITUDES)
@pytest.mark.parametrize("direction", DIRECTIONS)
def test_physics_at_every_amplitude_and_direction(runs, amplitude, direction):
    case, ds, hist = runs[(amplitude, direction)]
    assert hist.complete, hist.message
    check_locks_hold(ds, case)
    check_inversions_reported(ds)
    if amplitude <= 2e6:
        # Up to the paper's 2 MN nothing folds. Above, the loaded particle can punch through between two
        # neighbours by stretching (slipping) the bond between them, at 3 MN obliquely: a tear, which the
        # BKV element (unbounded perfectly plastic slip) allows and the warning reports.
        assert ds.attrs["inverted_triangles"] == 0
    check_events_match_states(ds)
    # The balance closes to the integration error: measured ≤ 37 rtol over these twelve runs (4 MN into
    # the ground the largest; each event restarts IDA at first order); 100 rtol leaves a margin of 2.7.
    check_energy_balance(ds, case.solver.rtol, factor=100)
    assert "energy_warning" not in ds.attrs
    check_radiated_energy(ds)


@pytest.mark.slow
def test_locks_happen_and_stay_bounded(runs):
    # Every amplitude locks somewhere (the test above is not vacuous), and no run chatters: measured at
    # most 129 events in these runs (20 time units), against 2486 at 3 MN with the one-sided impact.
    kinds = collections.Counter()
    for (amp, dr), (case, ds, hist) in runs.items():
        kinds.update(zip(ds.event_from.values.tolist(), ds.event_to.values.tolist()))
        assert len(ds.event) < 1000
        if amp >= 2e6 and dr == (0.0, 1.0):
            assert (ds.event_to.values == rh.LOCK).sum() > 0
    for pair in [(0, 1), (1, 0), (0, 2), (2, 0)]:
        assert kinds[pair] > 0, kinds


def test_a_tear_is_reported(tmp_path):
    # Pulled out of the ground obliquely at 2 MN, a weak bond slips without bound in tension (2.2 d0 by
    # t = 14.5) and its triangle folds over: no lock is involved, and the lattice tears, which the model
    # does not represent. The run must say so: a warning naming the triangle and the time.
    case = _case(tmp_path, amplitude=2.0e6, direction=(0.6, -0.8))
    ds, hist = simulate(case)
    assert hist.complete and ds.attrs["inverted_triangles"] >= 1 and ds.attrs["min_area_ratio"] < 0
    warning = ds.attrs["interpenetration_warning"]
    assert "(-2,0), (0,0), (-1,1)" in warning and "outside its validity" in warning
    k = int(ds.attrs["min_area_triangle"])
    i, j = ds.triangle_vertices.values[k][[0, 2]]
    el = np.flatnonzero(((ds.element_i == i) & (ds.element_j == j)) | ((ds.element_i == j) & (ds.element_j == i)))
    assert el.size == 1 and (ds.state.values[:, el[0]] == rh.SLIP).any()


def _integrate(case, extra_stops=()):
    dae, lat, particles, elements = build_dae(case)
    dt = case.time.output_interval
    t_out = np.arange(1, int(round(case.time.end / dt)) + 1) * dt
    hist = integrate(dae, t_out, rtol=case.solver.rtol, atol=case.solver.atol,
                     stops=(case.pulse().duration, *extra_stops))
    return to_dataset(case, dae, lat, particles, elements, hist), hist


def test_extra_restarts_change_nothing(tmp_path):
    # A restart applies only what the event functions make due, so restarting IDA at arbitrary times
    # (inside lock phases too) gives the same events and displacements, to the integration error:
    # at rtol 1e-11 the runs differ by 6.3e-11 of max|u| and 2.9e-10 in event times (measured, 30 events,
    # 13 of them locks), below the 1e-8 asked for.
    case = _case(tmp_path, end=12.0, rtol=1e-11, atol=1e-14)
    ds_a, h_a = _integrate(case)
    rng = np.random.default_rng(5)
    stops = np.sort(rng.uniform(0.5, 12.0, 25))
    ds_b, h_b = _integrate(case, stops)
    assert h_a.complete and h_b.complete
    assert h_b.stats["restarts"] == h_a.stats["restarts"] + len(stops)
    assert (ds_a.event_to.values == rh.LOCK).sum() >= 2          # the restarts fall among lock phases
    np.testing.assert_array_equal(ds_a.event_element.values, ds_b.event_element.values)
    np.testing.assert_array_equal(ds_a.event_to.values, ds_b.event_to.values)
    np.testing.assert_allclose(ds_a.event_time.values, ds_b.event_time.values, atol=1e-8)
    u_a, u_b = ds_a.displacement.values, ds_b.displacement.values
    assert np.abs(u_a - u_b).max() <= 1e-8 * np.abs(u_a).max()


def test_pulse_end_on_an_output_time_restarts(tmp_path):
    # frequency 2π/10 makes the pulse end at t = 10.0, an output time: IDA must still stop and restart
    # there (the load's derivative jumps), once.
    case = _case(tmp_path, end=12.0)
    text = (case.directory / "case.toml").read_text().replace("[load]", f"[load]\nfrequency = {2 * np.pi / 10!r}")
    (case.directory / "case.toml").write_text(text)
    case = load_case(case.directory)
    assert case.pulse().duration == pytest.approx(10.0, abs=1e-12)
    ds, hist = _integrate(case)
    assert hist.complete and hist.stats["restarts"] == 1


def test_spring_lock_keeps_the_balance(tmp_path):
    # The paper's finite lock spring, anchored where each lock begins: continuous force, so no energy is
    # created at a re-lock, and the released spring energy is booked as lock dissipation.
    case = _case(tmp_path, lock="spring", end=12.0)
    ds, hist = simulate(case)
    assert hist.complete, hist.message
    assert (ds.event_to.values == rh.LOCK).sum() > 0
    check_events_match_states(ds)
    check_energy_balance(ds, case.solver.rtol, factor=100)
