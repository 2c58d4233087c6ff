"""The reduced Newton solve (hexbem.linsolve) against a direct sparse solve of the full Jacobian, and the two
IDA linear solvers against each other on a nonlinear run."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from hexbem import rheology as rh
from hexbem.case import load_case
from hexbem.linsolve import Reduction
from hexbem.simulation import simulate
from hexbem.solver import integrate

from test_model import _dae, _point
from test_solver import NONLINEAR


def _solve_both(dae, y, yp, modes, cj, rng):
    J = dae.jacobian(0.3, y, yp, cj, modes)
    red = Reduction.from_pattern(dae.sparsity(), dae.n_free, dae.n_nonlinear)
    jy, jyp = dae.jacobian_parts(0.3, y, yp, modes)
    factor = red.factor(jy + cj * jyp, cj)
    r = rng.standard_normal(dae.size)
    return J, r, factor, factor.solve(r), spl.spsolve(J.tocsc(), r)


# The reduction is exact algebra; both solutions carry the LU's rounding, ~cond(J)·eps with cond(J) ≲ 1e5 at these
# states, so 1e-9 of the solution's size is far from any real difference (a wrong sign or a dropped coupling
# gives O(1) errors) and far above rounding.
SOLVE_TOL = 1e-9


@pytest.mark.parametrize("geometric", [False, True])
@pytest.mark.parametrize("lock", ["rigid", "spring"])
def test_reduced_solve_equals_the_full_solve(geometric, lock):
    rng = np.random.default_rng(3)
    lat, dae = _dae(geometric, lock=lock)
    for cj, v_scale in ((0.5, 0.05), (40.0, 1.0)):
        y, yp, modes = _point(dae, rng, v_scale)
        J, r, factor, x, x_ref = _solve_both(dae, y, yp, modes, cj, rng)
        assert np.abs(x - x_ref).max() <= SOLVE_TOL * np.abs(x_ref).max()
        assert np.abs(J @ x - r).max() <= SOLVE_TOL * np.abs(r).max()
        # Only the displacements and the rigid locks' contact forces (the multipliers, D = 0) are factorised.
        held = int(np.sum(modes.state == rh.LOCK)) if lock == "rigid" else 0
        assert factor.size == 2 * dae.n_free + held


def test_reduced_solve_of_a_linear_lattice_and_of_all_elements_sticking():
    rng = np.random.default_rng(4)
    _, lin = _dae(True, nonlinear=False)
    y = 0.05 * rng.standard_normal(lin.size)
    J, r, factor, x, x_ref = _solve_both(lin, y, y, rh.Modes.initial(lin.params), 7.0, rng)
    assert lin.n_nonlinear == 0 and factor.size == 2 * lin.n_free
    assert np.abs(x - x_ref).max() <= SOLVE_TOL * np.abs(x_ref).max()
    _, dae = _dae(True)
    y, yp, modes = _point(dae, rng, 0.05)
    modes.state[:] = rh.STICK
    J, r, factor, x, x_ref = _solve_both(dae, y, yp, modes, 7.0, rng)
    assert factor.size == 2 * dae.n_free
    assert np.abs(x - x_ref).max() <= SOLVE_TOL * np.abs(x_ref).max()


def test_a_pattern_without_the_lattice_structure_is_refused():
    _, dae = _dae(True)
    pat = dae.sparsity()
    with pytest.raises(ValueError, match="does not fit"):
        Reduction.from_pattern(pat, dae.n_free + 1, dae.n_nonlinear)
    coupled = (pat + sp.csc_matrix(([1.0], ([4 * dae.n_free + 1], [4 * dae.n_free + dae.n_nonlinear + 2])),
                                   shape=pat.shape)).tocsc()
    with pytest.raises(ValueError, match=r"J\[z, z\] is not a full diagonal"):
        Reduction.from_pattern(coupled, dae.n_free, dae.n_nonlinear)
    red = Reduction.from_pattern(pat, dae.n_free, dae.n_nonlinear)
    with pytest.raises(ValueError, match="data have 3 values"):
        red.factor(np.ones(3), 1.0)


def test_the_two_linear_solvers_give_the_same_run(tmp_path):
    # Same equations, same tolerances: the histories agree to the integration error (rtol 1e-8 per step gives
    # global errors ~1e-6 of the peak over this run), and the events are the same elements in the same order
    # at times that agree to that error.
    runs = {}
    for solver in ("reduced", "superlu"):
        d = tmp_path / solver
        d.mkdir()
        text = NONLINEAR.format(rtol=1e-8).replace("[solver]\n", f'[solver]\nlinear_solver = "{solver}"\n')
        (d / "case.toml").write_text(text)
        ds, hist = simulate(load_case(d))
        assert hist.complete
        runs[solver] = (ds, hist)
    (a, ha), (b, hb) = runs["reduced"], runs["superlu"]
    # Each run used its own solver: GMRES iterations with LUs no more often than Jacobians, or none.
    assert ha.stats["linear_iterations"] > 0 and 0 < ha.stats["factorizations"] <= ha.stats["jacobian_evaluations"]
    assert hb.stats["linear_iterations"] == 0
    u_a, u_b = a.receiver_displacement.values, b.receiver_displacement.values
    assert np.abs(u_a - u_b).max() <= 1e-5 * np.abs(u_b).max()
    assert ha.event_element == hb.event_element and len(ha.event_element) > 10
    assert np.abs(np.array(ha.event_time) - np.array(hb.event_time)).max() < 1e-4


def test_an_unknown_linear_solver_is_refused():
    _, dae = _dae(True)
    with pytest.raises(ValueError, match=r"linear_solver must be one of \('auto', 'reduced', 'superlu'\), got 'lu'"):
        integrate(dae, [1.0], linear_solver="lu")
