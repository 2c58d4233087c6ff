"""Time-domain runs on IDA with a fixed far edge: events, energy balance, a modal reference, results files."""

import collections
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg as sla
import xarray as xr
from scipy.integrate import solve_ivp

from hexbem import assembly
from hexbem.case import load_case
from hexbem.simulation import build_dae, energy_balance, simulate

NONLINEAR = """
[lattice]
N = 4
perturbation = 0.16666666666666666
seed = 7
[nonlinearity]
enabled = true
[[nonlinearity.weak_clusters]]
center = [-1.0, 0.9]
radius = 1.0
[load]
amplitude = 2.0e6
[time]
end = 20.0
output_interval = 0.5
[boundary]
kind = "fixed"
fixed_N = 6
[solver]
rtol = {rtol}
[output]
receivers = [[0, 0]]
"""

LINEAR = """
[lattice]
N = 4
[nonlinearity]
enabled = false
geometry = "linear"
[load]
amplitude = 1.0e6
[time]
end = 25.0
output_interval = 0.25
[boundary]
kind = "fixed"
fixed_N = 6
[solver]
rtol = 1e-9
atol = 1e-13
[output]
receivers = [[0, 0]]
"""


def _case(tmp_path, text, name="case"):
    d = tmp_path / name
    d.mkdir()
    (d / "case.toml").write_text(text)
    return load_case(d)


@pytest.fixture(scope="module")
def nonlinear_run(tmp_path_factory):
    case = _case(tmp_path_factory.mktemp("nl"), NONLINEAR.format(rtol=1e-7))
    return simulate(case)


def test_all_four_transitions_are_logged(nonlinear_run):
    ds, hist = nonlinear_run
    assert hist.complete
    kinds = collections.Counter(zip(ds.event_from.values.tolist(), ds.event_to.values.tolist()))
    # stick→slip, slip→stick, →lock (from stick), lock→stick: the paper's four transitions.
    for pair in [(0, 1), (1, 0), (0, 2), (2, 0)]:
        assert kinds[pair] > 0, kinds
    assert (np.diff(ds.event_time.values) >= 0).all()
    # Every logged transition is consistent with the sampled state history of its element.
    last = ds.state.isel(time=-1).values
    for el in np.unique(ds.event_element.values):
        final = ds.event_to.values[ds.event_element.values == el][-1]
        assert last[el] == final


def test_energy_balance_converges_with_tolerance(tmp_path, nonlinear_run):
    ds, _ = nonlinear_run
    coarse = energy_balance(ds)
    fine_ds, _ = simulate(_case(tmp_path, NONLINEAR.format(rtol=1e-9), "fine"))
    fine = energy_balance(fine_ds)
    # The balance holds to integration error: it must shrink as rtol does (measured 2.5e-6 at 1e-7),
    # and at rtol = 1e-9 be small in absolute terms.
    assert fine < 1e-6 and fine < 0.2 * coarse
    assert ds.energy_dissipated.values[-1] > 0.3 * ds.work_input.values[-1]   # the friction/lock runs dissipate


def _active_elements(case):
    """The BKV and the geometrically nonlinear elements of a case's DAE, as sets of particle-pair coordinates."""
    dae, lat, _, _ = build_dae(case)
    pairs = [tuple(sorted(map(tuple, lat.mn[b].tolist()))) for b in lat.bonds]
    return ({pairs[e] for e in np.flatnonzero(dae.nonlinear)}, {pairs[e] for e in np.flatnonzero(dae.geometric)})


def test_nonlinearity_radius_makes_a_bigger_lattice_the_same_system(tmp_path):
    # With radius = 4, an N = 6 lattice (perturbed inside N = 4) has BKV elements and nonlinear geometry
    # exactly where the N = 4 lattice has them: every element with both ends inside the N = 4 near field
    # and none on its Γ. Outside, elements are linear and frozen, as the far field of the N = 4 model is.
    small = NONLINEAR.format(rtol=1e-7)
    big = small.replace("N = 4\n", "N = 6\nmatch_N = 4\n", 1)
    nl4, geo4 = _active_elements(_case(tmp_path, small, "n4"))
    nl6, geo6 = _active_elements(_case(tmp_path, big, "n6"))
    nl6r, geo6r = _active_elements(_case(tmp_path, big.replace("enabled = true", "enabled = true\nradius = 4"), "n6r"))
    assert nl4 and nl4 == geo4
    assert nl6r == nl4 and geo6r == geo4
    assert nl4 < nl6 and len(nl6) > len(nl4) + 30      # without the radius the ring 4 < r < 6 is BKV too


def test_linear_run_against_modal_superposition(tmp_path):
    # Independent reference: with C = 2ζK the fixed-edge lattice decouples into damped modes,
    # q̈ + 2ζω² q̇ + ω² q = φᵀ f(t), integrated here with DOP853 at rtol 1e-12.
    case = _case(tmp_path, LINEAR)
    ds, hist = simulate(case)
    dae, lat, particles, _ = build_dae(case)
    M, C, K = assembly.lattice_matrices(lat, case.medium.damping_ratio)
    fd = (2 * dae.free[:, None] + np.arange(2)).ravel()
    Kf, Mf = K.toarray()[np.ix_(fd, fd)], M.toarray()[np.ix_(fd, fd)]
    w2, phi = sla.eigh(Kf, Mf)
    load = np.zeros(len(fd))
    k = list(dae.free).index(dae.load_particle)
    load[2 * k:2 * k + 2] = dae.load_direction
    b = phi.T @ load
    zeta = case.medium.damping_ratio
    pulse = case.pulse()

    def rhs(t, x):
        q, p = x[:len(b)], x[len(b):]
        return np.concatenate([p, b * pulse.value(t) - 2 * zeta * w2 * p - w2 * q])

    t_eval = ds.time.values
    sol = solve_ivp(rhs, (0, t_eval[-1]), np.zeros(2 * len(b)), method="DOP853", rtol=1e-12, atol=1e-15,
                    t_eval=t_eval, max_step=0.05)
    u_ref = (phi @ sol.y[:len(b)]).T.reshape(len(t_eval), -1, 2)
    i0 = list(dae.free).index(lat.index(0, 0))
    u_ida = ds.displacement.sel(particle=ds.particle[(ds.m == 0) & (ds.n == 0)]).values[:, 0, :]
    err = np.linalg.norm(u_ida - u_ref[:, i0]) / np.linalg.norm(u_ref[:, i0])
    # IDA at rtol 1e-9 (BDF, variable order) against an explicit 8th-order reference: ≤ 1e-6 relative L2.
    assert err < 1e-6, err
    assert energy_balance(ds) < 1e-6


def test_results_file_round_trip(tmp_path, nonlinear_run):
    from hexbem.results import write_dataset

    ds, _ = nonlinear_run
    path = write_dataset(ds, tmp_path / "results" / "r.nc")
    with xr.open_dataset(path) as back:
        assert back.attrs["complete"] == 1 and back.attrs["boundary_kind"] == "fixed"
        np.testing.assert_array_equal(back.displacement.values, ds.displacement.values)
        np.testing.assert_array_equal(back.event_element.values, ds.event_element.values)
        assert back.state.attrs["flag_meanings"] == "stick slip lock"
        assert back.time_s.attrs["units"] == "s"
        assert "case_toml" in back.attrs and "[lattice]" in back.attrs["case_toml"]


def test_cli_run_and_refusals(tmp_path):
    d = tmp_path / "cli"
    d.mkdir()
    (d / "case.toml").write_text(LINEAR)
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "run", str(d), "--t-end", "2", "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (d / "results" / "cli.nc").exists()
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "run", str(d), "--t-end", "-1"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "--t-end must be > 0" in proc.stderr and "Traceback" not in proc.stderr


def test_interrupted_run_keeps_what_it_computed(tmp_path):
    # Ctrl-C arrives as KeyboardInterrupt somewhere in the loop; emulate it from the progress callback.
    case = _case(tmp_path, LINEAR)

    def progress(t, n_events):
        if t >= 2.0:
            raise KeyboardInterrupt

    ds, hist = simulate(case, progress=progress)
    assert not hist.complete and "interrupted" in hist.message
    assert ds.attrs["complete"] == 0 and float(ds.time[-1]) == pytest.approx(2.0)
    assert np.isfinite(ds.displacement.values).all()
