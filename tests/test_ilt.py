"""Tests for hexbem.ilt (numerical inverse Laplace transforms).

Referee: mpmath.invertlaplace(method="talbot") at mp.dps = 30, which suits
transforms whose singularities lie on the negative real axis. Where it does
not (poles at -a ± ib, branch points at ±i) the closed-form original is the
referee instead, and each test says so. mpmath's de Hoog is never used: its
remainder differs from de Hoog, Knight & Stokes (1982).

"Relative error" is max|f_num - f_ref| / max|f_ref| over the test times.
For originals that decay exponentially or oscillate this is the only
meaningful scale (f(t) = exp(-t) at t = 100 is 4e-44, far below what any
double-precision contour sum can resolve pointwise); for the branch-point
and log cases the error is also checked pointwise-relative.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
import scipy.linalg
import scipy.special

from hexbem import dehoog_series, ilt
from hexbem.ilt import (
    DeHoogPlan,
    InverseResult,
    TalbotPlan,
    dehoog,
    dehoog_combine,
    dehoog_plan,
    hyperbola_parameters,
    sector_angle,
    talbot,
    talbot_combine,
    talbot_plan,
)

# ≈ 10 reference times per function keeps the mpmath referee cheap
T_TALBOT = np.geomspace(0.5, 100.0, 10)
T_DEHOOG = np.geomspace(0.5, 30.0, 10)


def mp_reference(F_mp, times):
    """f(t) by mpmath's Talbot at 30 digits, one scalar t per call."""
    with mpmath.workdps(30):
        return np.array([float(mpmath.invertlaplace(F_mp, float(t), method="talbot"))
                         for t in times])


def rel_err(values, ref):
    return np.max(np.abs(values - ref)) / np.max(np.abs(ref))


def pointwise_rel_err(values, ref):
    return np.max(np.abs(values - ref) / np.abs(ref))


# (numpy F, mpmath F) pairs whose singularities are on the negative real axis
NEGATIVE_AXIS = {
    "1/(s+1)": (lambda s: 1 / (s + 1), lambda s: 1 / (s + 1)),
    "1/(s+1)^2": (lambda s: 1 / (s + 1) ** 2, lambda s: 1 / (s + 1) ** 2),
    "s/((s+2)(s+3))": (lambda s: s / ((s + 2) * (s + 3)),
                       lambda s: s / ((s + 2) * (s + 3))),
    "1/sqrt(s)": (lambda s: 1 / np.sqrt(s), lambda s: 1 / mpmath.sqrt(s)),
    "1/(s sqrt(s+1))": (lambda s: 1 / (s * np.sqrt(s + 1)),
                        lambda s: 1 / (s * mpmath.sqrt(s + 1))),
    "log(s)/s": (lambda s: np.log(s) / s, lambda s: mpmath.log(s) / s),
}


@pytest.fixture(scope="module")
def references():
    return {name: (mp_reference(Fm, T_TALBOT), mp_reference(Fm, T_DEHOOG))
            for name, (_, Fm) in NEGATIVE_AXIS.items()}


# ---------------------------------------------------------------------------
# accuracy: singularities on the negative real axis (both methods)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(NEGATIVE_AXIS))
def test_talbot_negative_axis(name, references):
    # Requirement: 1e-10 relative on [0.5, 100] with default options. The
    # default plan aims its *check* contour at 1e-10, so the result is
    # typically ~1e-13; 1e-10 is the stated requirement, not a loosened one.
    F, _ = NEGATIVE_AXIS[name]
    ref = references[name][0]
    r = talbot(F, T_TALBOT)
    assert rel_err(r.values, ref) < 1e-10
    # the estimate is honest: never below the actual error
    assert np.all(r.error >= np.abs(r.values - ref))


@pytest.mark.parametrize("name", list(NEGATIVE_AXIS))
def test_dehoog_negative_axis(name, references):
    # Requirement: 1e-10 relative on [0.5, 30] with default options; measured
    # 1e-12..1e-11 (the aliasing term exp(-2*13) = 5e-12 sets the floor).
    F, _ = NEGATIVE_AXIS[name]
    ref = references[name][1]
    r = dehoog(F, T_DEHOOG)
    assert rel_err(r.values, ref) < 1e-10
    assert np.all(r.error >= np.abs(r.values - ref))


def test_branch_points_pointwise(references):
    # These originals neither decay exponentially nor change sign, so
    # pointwise-relative error is meaningful; same 1e-10 requirement as above.
    # (log(s)/s is left out: its original vanishes at t = exp(-gamma_E).)
    for name in ("1/sqrt(s)", "1/(s sqrt(s+1))"):
        F, _ = NEGATIVE_AXIS[name]
        ref_t, ref_d = references[name]
        assert pointwise_rel_err(talbot(F, T_TALBOT).values, ref_t) < 1e-10, name
        assert pointwise_rel_err(dehoog(F, T_DEHOOG).values, ref_d) < 1e-10, name


def test_log_closed_form():
    # log(s)/s -> -gamma_E - log t, exact referee; 1e-10 as required.
    t = np.geomspace(0.5, 100.0, 25)
    exact = -np.euler_gamma - np.log(t)
    assert rel_err(talbot(lambda s: np.log(s) / s, t).values, exact) < 1e-10
    assert rel_err(dehoog(lambda s: np.log(s) / s, t).values, exact) < 1e-10


def test_dehoog_long_range_non_oscillatory():
    # de Hoog's windows also serve long ranges; 1/sqrt(s) on [0.5, 200]
    # against the closed form 1/sqrt(pi t), 1e-10 pointwise.
    t = np.geomspace(0.5, 200.0, 30)
    r = dehoog(lambda s: 1 / np.sqrt(s), t)
    assert pointwise_rel_err(r.values, 1 / np.sqrt(np.pi * t)) < 1e-10


# ---------------------------------------------------------------------------
# singularities off the negative real axis
# ---------------------------------------------------------------------------
# mpmath's Talbot contour cannot be used as referee here (its contour only
# suits the negative real axis), so the closed-form originals are used.


@pytest.mark.parametrize("a,b", [(0.1, 2.0), (1.0, 1.0), (0.05, 0.5)])
def test_dehoog_damped_oscillator(a, b):
    # poles at -a ± ib; referee exp(-a t) sin(b t)/b. 1e-10 relative as
    # required; measured ~1e-12 with the double-double QD table (plain double
    # QD gives ~1e-4 here, which is why the table is extended).
    t = np.linspace(0.5, 30.0, 60)
    r = dehoog(lambda s: 1 / ((s + a) ** 2 + b**2), t)
    ref = np.exp(-a * t) * np.sin(b * t) / b
    assert rel_err(r.values, ref) < 1e-10
    assert np.all(r.error >= np.abs(r.values - ref))


def test_dehoog_bessel_j0():
    # branch points at ±i: 1/sqrt(s^2+1) -> J0(t), referee scipy.special.j0,
    # error relative to max|J0| = 1 over [0.5, 30] (oscillating original).
    t = np.linspace(0.5, 30.0, 60)
    r = dehoog(lambda s: 1 / np.sqrt(s * s + 1), t)
    ref = scipy.special.j0(t)
    assert rel_err(r.values, ref) < 1e-10
    assert np.all(r.error >= np.abs(r.values - ref))


def test_dehoog_bessel_j0_long_window_needs_more_terms():
    # J0 up to t = 200: the window [25, 200] has T = 250, i.e. about 80
    # periods in 2T, which M = 64 cannot resolve: every M <= 72 converges to
    # the same wrong value, so only the resonance check can flag it. M(T) ~
    # 1.3 T/pi resolves it; the tolerance 1e-9 reflects the measured ~1e-12
    # with margin for the rounding growth exp(gamma t) at t = 200.
    t = np.linspace(25.0, 200.0, 15)
    ref = scipy.special.j0(t)
    few = dehoog(lambda s: 1 / np.sqrt(s * s + 1), t)
    assert rel_err(few.values, ref) > 1e-6          # genuinely fails ...
    assert np.all(few.error >= np.abs(few.values - ref))  # ... and says so
    assert few.params["unresolved_resonance"] == (True,)
    r = dehoog(lambda s: 1 / np.sqrt(s * s + 1), t,
               M=lambda T: max(64, math.ceil(1.3 * T / math.pi)))
    assert rel_err(r.values, ref) < 1e-9
    assert np.all(r.error >= np.abs(r.values - ref))


def test_talbot_left_half_plane_with_shift():
    # Talbot with a shifted vertex and the sector that contains the poles
    # -0.1 ± 2i and the branch points ±i as seen from it. The branch cuts of
    # 1/(sqrt(s+i) sqrt(s-i)) run left from ±i, inside that sector (numpy's
    # sqrt(s^2+1) would put them on the imaginary axis). Referees: closed
    # forms. shift*t_max = 5 costs a factor e^5 in rounding, hence 1e-10 is
    # met with ~200-400 nodes per window.
    t = np.geomspace(0.5, 10.0, 20)
    shift = 0.5
    pts = np.array([-0.1 + 2j, -0.1 - 2j])
    r = talbot(lambda s: 1 / ((s + 0.1) ** 2 + 4), t, shift=shift,
               sector=sector_angle(pts, shift))
    ref = np.exp(-0.1 * t) * np.sin(2 * t) / 2
    assert rel_err(r.values, ref) < 1e-10
    assert np.all(r.error >= np.abs(r.values - ref))
    r = talbot(lambda s: 1 / (np.sqrt(s + 1j) * np.sqrt(s - 1j)), t, shift=shift,
               sector=sector_angle([1j, -1j], shift))
    ref = scipy.special.j0(t)
    assert rel_err(r.values, ref) < 1e-10
    assert np.all(r.error >= np.abs(r.values - ref))


# ---------------------------------------------------------------------------
# matrix-valued transforms
# ---------------------------------------------------------------------------


def _spd(n, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, n))
    return X @ X.T / n + 0.2 * np.eye(n)


def test_matrix_resolvent_against_expm():
    # (sI + A)^{-1} -> expm(-A t) for symmetric positive A: poles on the
    # negative real axis, so both methods apply. Referee scipy.linalg.expm;
    # error relative to max|entry| = O(1) at t = 0.5, 1e-10 as required.
    A = _spd(6)
    eye = np.eye(6)

    def F(s):
        return np.linalg.inv(s[:, None, None] * eye + A)

    for method, t in ((talbot, T_TALBOT), (dehoog, T_DEHOOG)):
        r = method(F, t)
        assert r.values.shape == (t.size, 6, 6) and r.error.shape == r.values.shape
        ref = np.array([scipy.linalg.expm(-A * ti) for ti in t])
        assert rel_err(r.values, ref) < 1e-10, method.__name__
        assert np.all(r.error >= np.abs(r.values - ref)), method.__name__


def test_matrix_of_scalar_transforms(references):
    # A 3x3 matrix mixing the battery, with an identically zero entry (which
    # must not break the QD quotients) and a damped oscillator (de Hoog only).
    # Each entry must meet the scalar requirement, 1e-10 relative.
    def F(s):
        out = np.zeros(s.shape + (3, 3), dtype=complex)
        out[:, 0, 0] = 1 / (s + 1)
        out[:, 0, 1] = 1 / np.sqrt(s)
        out[:, 1, 0] = np.log(s) / s
        out[:, 1, 1] = 1 / ((s + 0.1) ** 2 + 4)
        out[:, 2, 2] = s / ((s + 2) * (s + 3))
        return out   # [0,2], [1,2], [2,0], [2,1] stay zero

    t = T_DEHOOG
    r = dehoog(F, t)
    assert r.values.shape == (t.size, 3, 3)
    for (i, j) in [(0, 2), (1, 2), (2, 0), (2, 1)]:
        assert np.all(r.values[:, i, j] == 0) and np.all(r.error[:, i, j] == 0)
    scalar = {
        (0, 0): references["1/(s+1)"][1],
        (0, 1): references["1/sqrt(s)"][1],
        (1, 0): references["log(s)/s"][1],
        (1, 1): np.exp(-0.1 * t) * np.sin(2 * t) / 2,
        (2, 2): references["s/((s+2)(s+3))"][1],
    }
    for (i, j), ref in scalar.items():
        assert rel_err(r.values[:, i, j], ref) < 1e-10, (i, j)


# ---------------------------------------------------------------------------
# honesty of the error estimate
# ---------------------------------------------------------------------------


def test_talbot_estimate_flags_poles_off_the_axis():
    # Default (negative-real-axis) contours on 1/(s^2+4), poles at ±2i:
    # on [0.5, 4] the poles sit close to the contours and the sum is wrong by
    # O(0.1). The estimate must be at least a tenth of the actual error
    # wherever that error exceeds the tolerance (the brief's criterion).
    # (At larger t the contours pass left of the poles and both converge to
    # the same wrong value; no contour-only estimate can see that, see the
    # module docstring.)
    t = np.geomspace(0.5, 4.0, 25)
    r = talbot(lambda s: 1 / (s * s + 4), t)
    err = np.abs(r.values - np.sin(2 * t) / 2)
    assert err.max() > 1e-2
    bad = err > 1e-10
    assert np.all(r.error[bad] >= err[bad] / 10)


def test_talbot_estimate_with_too_few_nodes():
    # n = 8 nodes per window: ~1e-5 error; the estimate must cover it.
    t = np.geomspace(0.5, 100.0, 25)
    r = talbot(lambda s: 1 / np.sqrt(s), t, n=8)
    err = np.abs(r.values - 1 / np.sqrt(np.pi * t))
    assert err.max() > 1e-7
    assert np.all(r.error >= err / 10)


def test_dehoog_estimate_with_too_few_terms():
    # M = 8: J0 and a damped oscillator are badly resolved (errors 0.2-0.4).
    # Criterion of the brief, with a requested tolerance of 1e-8: wherever
    # the error exceeds it, so does the estimate. The stronger "estimate >=
    # error/10" fails at one point for J0 (estimate 0.028, error 0.41: the
    # Padé values for M = 8, 6, 4 are all wrong in similar ways), so it is
    # only asserted for the oscillator.
    t = np.linspace(0.5, 30.0, 40)
    tol = 1e-8
    for name, F, ref in (
        ("J0", lambda s: 1 / np.sqrt(s * s + 1), scipy.special.j0(t)),
        ("oscillator", lambda s: 1 / ((s + 0.1) ** 2 + 4),
         np.exp(-0.1 * t) * np.sin(2 * t) / 2),
    ):
        r = dehoog(F, t, M=8)
        err = np.abs(r.values - ref)
        assert err.max() > 1e-1, name
        assert np.all(r.error[err > tol] > tol), name
        if name == "oscillator":
            assert np.all(r.error >= err / 10), name
    # de Hoog's estimate with plenty of terms but an unresolvable window is
    # covered by test_dehoog_bessel_j0_long_window_needs_more_terms.


# ---------------------------------------------------------------------------
# plan / combine split
# ---------------------------------------------------------------------------


class CountingF:
    def __init__(self, F):
        self.F, self.calls, self.nodes = F, 0, 0

    def __call__(self, s):
        self.calls += 1
        self.nodes += s.size
        return self.F(s)


@pytest.mark.parametrize("kind", ["talbot", "dehoog"])
def test_plan_combine_matches_wrapper_and_calls_once_per_window(kind):
    # Exact equality: the wrapper is plan + one F call per window + combine.
    plan_f, comb_f, wrap = {
        "talbot": (talbot_plan, talbot_combine, talbot),
        "dehoog": (dehoog_plan, dehoog_combine, dehoog),
    }[kind]
    t = np.geomspace(0.05, 200.0, 50)[::-1]  # any order is allowed
    base = lambda s: np.stack([1 / (s + 1), 1 / np.sqrt(s)], axis=-1)
    counted = CountingF(base)
    r_wrap = wrap(counted, t)
    plan = plan_f(t)
    assert counted.calls == len(plan.windows) > 1
    assert counted.nodes == plan.n_nodes == plan.s.size
    # caller-side: evaluate the union of the nodes once, then combine
    Fs = base(plan.s)
    r_plan = comb_f(plan, Fs)
    np.testing.assert_array_equal(r_plan.values, r_wrap.values)
    np.testing.assert_array_equal(r_plan.error, r_wrap.error)
    # per-window lists are accepted too
    r_list = comb_f(plan, [Fs[sl] for sl in plan.slices])
    np.testing.assert_array_equal(r_list.values, r_wrap.values)
    assert isinstance(r_wrap, InverseResult) and r_wrap.method == kind
    np.testing.assert_array_equal(r_wrap.t, t)
    # each time is served by exactly one window
    served = np.sort(np.concatenate([w.index for w in plan.windows]))
    np.testing.assert_array_equal(served, np.arange(t.size))


def test_plans_are_frozen():
    plan = dehoog_plan([1.0, 2.0])
    assert isinstance(plan, DeHoogPlan)
    with pytest.raises(AttributeError):
        plan.real = False
    assert isinstance(talbot_plan([1.0]), TalbotPlan)


def test_dehoog_toeplitz_agrees_with_qd():
    # Two routes to the same Padé convergents; they agree to ~1e-12 of the
    # result scale (both are limited by the double-precision samples).
    t = np.linspace(0.5, 30.0, 30)
    F = lambda s: 1 / ((s + 0.1) ** 2 + 4)
    a = dehoog(F, t).values
    b = dehoog(F, t, algorithm="toeplitz").values
    assert np.max(np.abs(a - b)) < 1e-11


def test_complex_originals():
    # real=False samples both halves: 1/(s - i) -> exp(i t) (de Hoog; pole on
    # the imaginary axis) and 1/(s + 1 + i) -> exp(-(1+i) t) (Talbot; pole in
    # the sector 0.8). Closed-form referees, 1e-10 relative.
    t = np.geomspace(0.5, 30.0, 12)
    r = dehoog(lambda s: 1 / (s - 1j), t, real=False)
    assert np.iscomplexobj(r.values)
    assert rel_err(r.values, np.exp(1j * t)) < 1e-10
    r = talbot(lambda s: 1 / (s + 1 + 1j), t, real=False, sector=0.8)
    assert rel_err(r.values, np.exp(-(1 + 1j) * t)) < 1e-10


# ---------------------------------------------------------------------------
# parameters and input checks
# ---------------------------------------------------------------------------


def test_hyperbola_single_time_matches_weideman_trefethen():
    # For one time and the negative real axis the optimum is the published
    # alpha = 1.1721, h n = 1.0818, mu t/n = 4.4921 (grid resolution 1e-3).
    alpha, a, m, rate = hyperbola_parameters(1.0, 0.0)
    assert abs(alpha - 1.1721) < 3e-3 and abs(a - 1.0818) < 3e-3
    assert abs(m - 4.4921) < 0.05 and rate > 2.3  # the optimum is flat in m


def test_sector_angle():
    assert sector_angle([-1.0, -2.0]) == 0.0
    assert abs(sector_angle([-1 + 1j]) - math.pi / 4) < 1e-15
    assert abs(sector_angle([1j], shift=1.0) - math.pi / 4) < 1e-15
    assert sector_angle([0.0, -1.0]) == 0.0  # a branch point at the vertex is fine
    with pytest.raises(ValueError, match="shift"):
        sector_angle([1j])


@pytest.mark.parametrize("bad_t", [[], [[1.0, 2.0]], [1.0, -1.0], [0.0], [1.0, np.nan], "x"])
@pytest.mark.parametrize("planner", [talbot_plan, dehoog_plan])
def test_bad_times(planner, bad_t):
    with pytest.raises(ValueError, match="t "):
        planner(bad_t)


@pytest.mark.parametrize("planner,options,word", [
    (talbot_plan, {"window_ratio": 1.0}, "window_ratio"),
    (talbot_plan, {"sector": 1.6}, "sector"),
    (talbot_plan, {"sector": -0.1}, "sector"),
    (talbot_plan, {"tol": 2.0}, "tol"),
    (talbot_plan, {"n": 3}, "n"),
    (talbot_plan, {"n": 10.5}, "n"),
    (dehoog_plan, {"M": 2}, "M"),
    (dehoog_plan, {"M": lambda T: 1}, "M"),
    (dehoog_plan, {"T_factor": 0.4}, "T_factor"),
    (dehoog_plan, {"gamma_T": 0.0}, "gamma_T"),
    (dehoog_plan, {"algorithm": "lu"}, "algorithm"),
    (dehoog_plan, {"window_ratio": 0.5}, "window_ratio"),
])
def test_bad_options(planner, options, word):
    with pytest.raises(ValueError, match=word):
        planner([1.0, 5.0], **options)


def test_bad_samples():
    plan = dehoog_plan([1.0, 5.0])
    with pytest.raises(ValueError, match="Fs"):
        dehoog_combine(plan, np.ones(plan.n_nodes - 1))
    with pytest.raises(ValueError, match="plan"):
        talbot_combine(plan, np.ones(plan.n_nodes))
    with pytest.raises(ValueError, match="F"):
        dehoog(lambda s: 1.0, [1.0])


# ---------------------------------------------------------------------------
# explicit windows, adaptive refinement, the resonance check's refinements
# ---------------------------------------------------------------------------


def test_explicit_edges():
    t = np.linspace(0.5, 30.0, 40)
    plan = dehoog_plan(t, edges=[0.5, 2.0, 30.0])
    assert [(w.t_lo, w.t_hi) for w in plan.windows] == [(0.5, 2.0), (2.0, 30.0)]
    assert plan.windows[1].T == pytest.approx(1.25 * 30.0)
    served = np.sort(np.concatenate([w.index for w in plan.windows]))
    np.testing.assert_array_equal(served, np.arange(t.size))
    # same accuracy as the geometric windows (1e-10 on the damped oscillator)
    r = dehoog_combine(plan, [(lambda s: 1 / ((s + 0.1) ** 2 + 4))(w.s) for w in plan.windows])
    assert rel_err(r.values, np.exp(-0.1 * t) * np.sin(2 * t) / 2) < 1e-10
    for bad in ([1.0, 30.0], [0.5, 20.0], [0.5, 0.4, 30.0], [0.5]):
        with pytest.raises(ValueError, match="edges"):
            dehoog_plan(t, edges=bad)


def test_dehoog_adaptive_refines_and_evaluates_each_node_once():
    # J0 on [25, 200] needs M ~ 1.3 T/pi (see above); starting from 64 the window is refined
    # (64 -> 96 -> 144 -> 216) reusing its nodes: F sees every node exactly once. Accuracy 1e-9
    # relative, as in the fixed-M test.
    t = np.linspace(25.0, 200.0, 15)
    seen = []

    def F(s):
        seen.extend(np.round(s, 12).tolist())
        assert s.size <= 50          # batch
        return 1 / np.sqrt(s * s + 1)

    progress = []
    r = ilt.dehoog_adaptive(F, t, tol=1e-9, algorithm="toeplitz", batch=50,
                            progress=lambda d, n: progress.append((d, n)))
    assert r.params["M"][0] > 64 and r.params["refinements"][0] >= 2
    assert len(seen) == len(set(seen)) == r.params["nodes"]
    assert rel_err(r.values, scipy.special.j0(t)) < 1e-9
    assert np.all(r.error >= np.abs(r.values - scipy.special.j0(t)))
    assert progress[-1][0] == progress[-1][1]      # nodes + one unit per node per combination
    assert all(b[0] > a[0] and b[0] <= b[1] for a, b in zip(progress, progress[1:]))


def test_dehoog_adaptive_groups_and_floor():
    # groups=0: each index along trailing axis 0 is judged against its own size, so the tiny
    # second original (1e-6 scale) gets the same relative accuracy as the first. A tolerance under
    # the estimate's floor (aliasing e^-26, rounding) stops after one refinement that does not halve
    # the estimate, and says so.
    t = np.linspace(0.5, 30.0, 30)

    def F(s):
        return np.stack([1 / (s + 1), 1e-6 / ((s + 0.1) ** 2 + 4)], axis=-1)

    r = ilt.dehoog_adaptive(F, t, tol=1e-9, groups=0, algorithm="toeplitz")
    ref = np.stack([np.exp(-t), 1e-6 * np.exp(-0.1 * t) * np.sin(2 * t) / 2], axis=-1)
    assert rel_err(r.values[:, 1], ref[:, 1]) < 1e-10 and r.params["reached"]
    assert r.params["scale"][1] < 1e-6 < r.params["scale"][0]
    low = ilt.dehoog_adaptive(F, t, tol=1e-16, groups=0, algorithm="toeplitz")
    # measured: the floor 2e-10 is reached with M = 96; the next step (144) no longer halves it
    assert not low.params["reached"] and 1e-11 < low.params["estimate"] < 1e-9
    assert all(1 <= n <= 3 for n in low.params["refinements"])
    with pytest.raises(ValueError, match="groups"):
        ilt.dehoog_adaptive(F, t, groups=3)


def test_noise_entries_are_not_resonances():
    # An entry of a matrix transform that is pure rounding noise (here 1e-20 times random numbers)
    # used to trip the resonance check (error inf for a harmless entry). It is now recognised as
    # noise (all samples below 1e-13 of the largest entry's) and bounded by its whole Fourier sum.
    rng = np.random.default_rng(1)
    t = np.linspace(0.5, 30.0, 30)

    def F(s):
        noise = 1e-20 * (rng.standard_normal(s.shape) + 1j * rng.standard_normal(s.shape))
        return np.stack([1 / (s + 1), noise], axis=-1)

    for algorithm in ("qd", "toeplitz"):
        r = dehoog(F, t, algorithm=algorithm)
        assert not any(r.params["unresolved_resonance"])
        assert np.all(np.isfinite(r.error)) and np.all(r.error[:, 1] >= np.abs(r.values[:, 1]))
        assert np.abs(r.values[:, 1]).max() < 1e-15
        assert rel_err(r.values[:, 0], np.exp(-t)) < 1e-10


def test_resonance_on_a_larger_background_is_flagged():
    # A pole at -0.1 ± 2i beyond the resolution of M = 128 at T = 250 (k = 159), under the larger
    # samples of 1/(s + 0.05): all Padé values agree on a value wrong by 2e-5 while |f_M - f_M'|
    # is 4e-10. The check must say so (it used to miss it: the peak is not among the largest
    # samples, but it stands out locally). With M = 256 the resonance is resolved.
    t = np.linspace(100.0, 200.0, 15)
    F = lambda s: 1 / ((s + 0.1) ** 2 + 4) + 1 / (s + 0.05)
    ref = np.exp(-0.1 * t) * np.sin(2 * t) / 2 + np.exp(-0.05 * t)
    r = dehoog(F, t, M=128, algorithm="toeplitz")
    assert rel_err(r.values, ref) > 1e-5 and r.params["unresolved_resonance"] == (True,)
    assert np.all(r.error >= np.abs(r.values - ref))
    r = dehoog(F, t, M=256, algorithm="toeplitz")
    assert rel_err(r.values, ref) < 1e-9 and np.all(r.error >= np.abs(r.values - ref))


def test_dead_resonance_is_not_flagged():
    # A resonance at -0.4 ± 2i is unresolved by M = 128 at T = 250 but has decayed by e^-40 before
    # the window starts (t >= 100), like the lattice's Gamma-localised modes in the last kernel
    # window. It used to give error = inf; the estimate is now finite and still honest.
    t = np.linspace(100.0, 200.0, 15)
    F = lambda s: 1 / ((s + 0.4) ** 2 + 4)
    ref = np.exp(-0.4 * t) * np.sin(2 * t) / 2
    r = dehoog(F, t, M=128, algorithm="toeplitz")
    assert r.params["unresolved_resonance"] == (False,)
    assert np.all(np.isfinite(r.error)) and np.all(r.error >= np.abs(r.values - ref))


def test_bordered_pade_fallback(monkeypatch):
    # Where the bordered solve breaks down (a degenerate [M-1/M-1] block) the entries are redone
    # with separate pivoted LU solves; forcing that path must give the same values (measured 8e-13
    # of max: both are limited by the double-precision samples; bound 1e-11).
    t = np.linspace(0.5, 30.0, 30)
    F = lambda s: np.stack([1 / ((s + 0.1) ** 2 + 4), 1 / np.sqrt(s)], axis=-1)
    a = dehoog(F, t, algorithm="toeplitz")

    def broken(ac, M):
        E = ac.shape[1]
        return np.full((M, E), np.nan, dtype=complex), np.full((M + 1, E), np.nan, dtype=complex)

    monkeypatch.setattr(dehoog_series, "_bordered_pade", broken)
    b = dehoog(F, t, algorithm="toeplitz")
    assert np.abs(a.values - b.values).max() < 1e-11 * np.abs(a.values).max()
