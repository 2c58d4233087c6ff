"""Time-domain runs on IDA: events, energy balance and the physical invariants (tests/invariants.py) of the
nonlinear runs, fixed and bem; a modal reference; results files; the refusals (max_events, event storm, an
IDA failure), each leaving a partial result marked incomplete."""

import collections
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.linalg as sla
import xarray as xr
from scipy.integrate import solve_ivp

from hexbem import assembly
from hexbem.case import load_case
from hexbem.model import LatticeDAE
from hexbem.simulation import build_dae, energy_balance, simulate
from hexbem.solver import integrate

from invariants import (check_energy_balance, check_events_match_states, check_inversions_reported,
                        check_locks_hold, check_radiated_energy)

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
def nonlinear_case(tmp_path_factory):
    return _case(tmp_path_factory.mktemp("nl"), NONLINEAR.format(rtol=1e-7))


@pytest.fixture(scope="module")
def nonlinear_run(nonlinear_case):
    return simulate(nonlinear_case)


def _check_physics(case, ds, hist, factor):
    """The physical invariants of a complete nonlinear run (tests/invariants.py)."""
    assert hist.complete, hist.message
    check_events_match_states(ds)
    check_locks_hold(ds, case)
    check_inversions_reported(ds)
    check_energy_balance(ds, case.solver.rtol, factor=factor)
    check_radiated_energy(ds)


def test_nonlinear_run_physics(nonlinear_case, nonlinear_run):
    ds, hist = nonlinear_run
    # Measured residual 8.5e-7 = 8.5 rtol at rtol 1e-7: 100 rtol leaves a margin of 12.
    _check_physics(nonlinear_case, ds, hist, factor=100)
    assert ds.attrs["inverted_triangles"] == 0 and float(ds.energy_radiated.values.max()) == 0.0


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
    fine_case = _case(tmp_path, NONLINEAR.format(rtol=1e-9), "fine")
    fine_ds, fine_hist = simulate(fine_case)
    fine = energy_balance(fine_ds)
    # Measured 1.5e-8 = 15 rtol at rtol 1e-9: 100 rtol leaves a margin of 7.
    _check_physics(fine_case, fine_ds, fine_hist, factor=100)
    # The balance holds to integration error: it must shrink as rtol does (measured 8.5e-7 at 1e-7,
    # 1.5e-8 at 1e-9), and at rtol = 1e-9 be small in absolute terms.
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


# --- a nonlinear bem run: the same invariants, and a passive far field ---------------------------------

BEM_NONLINEAR = NONLINEAR.replace('[boundary]\nkind = "fixed"\nfixed_N = 6\n', "").format(rtol=1e-8)


def test_bem_nonlinear_run_physics(tmp_path):
    # The far field through the boundary equation (default: the recursive modal fit of the half-plane),
    # N = 4, 2 MN into the ground, to t = 20 (measured 4–16 s on a busy 2-core machine, the fit included).
    case = _case(tmp_path, BEM_NONLINEAR, "bem")
    assert case.boundary.kind == "bem" and case.boundary.kernel == "recursive"
    ds, hist = simulate(case)
    # Measured residual 1.0e-7 to 2.2e-7 (10–22 rtol; it varies with the BLAS threading of the modal fit):
    # 100 rtol leaves a margin of 4.5.
    _check_physics(case, ds, hist, factor=100)
    # Not vacuous: events, locks, and a real flux into the far field (measured 15 % of max W by t = 20).
    assert (ds.event_to.values == 2).sum() > 0
    assert ds.energy_radiated.values[-1] > 0.05 * np.abs(ds.work_input.values).max()


# --- refusals: each stops the run, keeps what it computed and says why ---------------------------------

def _nonlinear_short(tmp_path, name, extra_solver=""):
    """The nonlinear fixed case to t = 6 (events from t = 1.54 on), rtol 1e-7."""
    text = NONLINEAR.format(rtol=1e-7).replace("end = 20.0", "end = 6.0")
    return _case(tmp_path, text.replace("[solver]\n", "[solver]\n" + extra_solver), name)


def _integrate(case, **kwargs):
    dae, lat, particles, elements = build_dae(case)
    t_out = np.arange(1, int(round(case.time.end / case.time.output_interval)) + 1) * case.time.output_interval
    return integrate(dae, t_out, rtol=case.solver.rtol, atol=case.solver.atol, stops=(case.pulse().duration,),
                     **kwargs)


def _cli(args, cwd, code=None):
    """``hexbem ARGS`` in a subprocess; with ``code``, that Python runs first (a monkeypatch)."""
    prog = textwrap.dedent(code or "") + "\nimport sys\nfrom hexbem.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    return subprocess.run([sys.executable, "-c", prog, *map(str, args)], capture_output=True, text=True, cwd=cwd)


def _assert_partial_file(path, message):
    with xr.open_dataset(path) as back:
        assert back.attrs["complete"] == 0 and message in back.attrs["status"]
        assert np.isfinite(back.displacement.values).all()
        return back.time.values.copy()


def test_max_events_refusal(tmp_path):
    # max_events = 3: the 4th event (t = 3.32) stops the run; the 7 output times up to t = 3 are kept.
    case = _nonlinear_short(tmp_path, "maxev", "max_events = 3\n")
    assert case.solver.max_events == 3
    ds, hist = simulate(case)
    assert not hist.complete and "max_events = 3" in hist.message
    assert ds.attrs["complete"] == 0 and "max_events = 3" in ds.attrs["status"]
    assert len(ds.event) == 4 and float(ds.time[-1]) == pytest.approx(3.0)
    check_events_match_states(ds)
    # The CLI: non-zero exit, a partial file marked complete = 0, and stderr says so.
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = _cli(["run", case.directory, "--quiet"], elsewhere)
    assert proc.returncode == 1, proc.stderr
    assert proc.stdout == "" and "Traceback" not in proc.stderr
    assert "hexbem: run stopped: more than max_events = 3" in proc.stderr and "(marked incomplete)" in proc.stderr
    out = case.directory / "results" / "maxev.nc"
    assert str(out) in proc.stderr
    t = _assert_partial_file(out, "max_events = 3")
    assert t[-1] == pytest.approx(3.0) and not list(elsewhere.iterdir())


def test_event_storm_refusal(tmp_path):
    # More than 2 events within 10 time units is a "storm" here: the 3rd event (t = 2.94) stops the run.
    case = _nonlinear_short(tmp_path, "storm")
    hist = _integrate(case, storm_limit=2, storm_window=10.0)
    assert not hist.complete
    assert "event storm" in hist.message and "more than 2 events within 10" in hist.message
    assert len(hist.event_time) == 3 and hist.event_time[-1] == pytest.approx(2.9397, abs=1e-3)
    assert hist.time and hist.time[-1] == pytest.approx(2.5) and hist.stats["events"] == 3
    # The default window (200 events in 1e-6) lets the same case run through.
    assert _integrate(case).complete


# The residual turns NaN after t = 2: IDA's corrector cannot converge and IDA gives up.
NAN_AFTER_2 = """
import numpy as np
import hexbem.model
_residual = hexbem.model.LatticeDAE.residual_and_interface
def residual(self, t, *args, **kwargs):
    r, g = _residual(self, t, *args, **kwargs)
    return (r * np.nan if t > 2.0 else r), g
hexbem.model.LatticeDAE.residual_and_interface = residual
"""


def test_solver_failure_is_reported(tmp_path, monkeypatch):
    case = _nonlinear_short(tmp_path, "nan")
    real = LatticeDAE.residual_and_interface

    def residual(self, t, *args, **kwargs):
        r, g = real(self, t, *args, **kwargs)
        return (r * np.nan if t > 2.0 else r), g

    monkeypatch.setattr(LatticeDAE, "residual_and_interface", residual)
    hist = _integrate(case)
    assert not hist.complete and hist.message.startswith("IDA failed at t = 2")
    assert hist.time[-1] == pytest.approx(2.0) and np.isfinite(np.array(hist.y)).all()
    monkeypatch.undo()
    # The CLI: exit status 1, the partial file marked complete = 0, the reason on stderr.
    proc = _cli(["run", case.directory, "--quiet"], tmp_path, code=NAN_AFTER_2)
    assert proc.returncode == 1, proc.stderr
    # (SUNDIALS itself prints its "[IDAHandleFailure, Error: -4] ..." line on stdout; hexbem's report is on stderr.)
    assert proc.stdout.strip() == "" or proc.stdout.strip().startswith("[IDAHandleFailure")
    assert "Traceback" not in proc.stderr
    assert "hexbem: run stopped: IDA failed at t = 2" in proc.stderr and "(marked incomplete)" in proc.stderr
    t = _assert_partial_file(case.directory / "results" / "nan.nc", "IDA failed")
    assert t[-1] == pytest.approx(2.0)


def test_output_times_leave_the_integration_unchanged(tmp_path):
    # IDA stops only at the load's kinks and the end, and the outputs come from its interpolant (cubic Hermite
    # inside a step that ended at a root). Extra output times must therefore leave IDA's steps, its events and
    # the values at the common times exactly as they were: an output that cut a step would change all three.
    # (IDA's steps are capped at the largest output spacing, which the extra times here leave at 0.1.)
    case = _nonlinear_short(tmp_path, "grid")
    coarse = np.arange(1, 61) * 0.1
    fine = np.sort(np.concatenate([coarse, coarse[:40] - 0.0371, coarse[:40] - 0.0713]))
    runs = []
    for t_out in (coarse, fine):
        dae = build_dae(case)[0]
        runs.append(integrate(dae, t_out, rtol=case.solver.rtol, atol=case.solver.atol,
                              stops=(case.pulse().duration,)))
    a, b = runs
    assert a.complete and b.complete and a.event_time and len(b.time) == len(fine)
    for key in ("steps", "residual_evaluations", "jacobian_evaluations", "events"):
        assert a.stats[key] == b.stats[key], key
    assert a.event_time == b.event_time and a.event_element == b.event_element
    common = np.searchsorted(fine, coarse)
    assert np.array_equal(np.array(b.time)[common], coarse)
    assert np.array_equal(np.array(b.y)[common], np.array(a.y))


def test_hermite_output_is_exact_for_cubics():
    from hexbem.solver import _hermite

    c = np.array([[0.3, -1.2], [2.0, 0.5], [-0.7, 1.1], [0.25, -0.4]])     # y(t) = Σ c_m t^m, two components
    y = lambda t: sum(c[m] * t**m for m in range(4))
    yp = lambda t: sum(m * c[m] * t ** (m - 1) for m in range(1, 4))
    t0, t1 = 1.3, 1.9
    for t in (1.3, 1.45, 1.77, 1.9):
        np.testing.assert_allclose(_hermite(t0, y(t0), yp(t0), t1, y(t1), yp(t1), t), y(t), rtol=1e-13)
