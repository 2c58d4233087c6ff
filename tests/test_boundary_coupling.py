"""The time-domain boundary equation (Eqs. 44–46) against the lattice it stands for.

A near field of dimension 4 with the *finite* far field out to a fixed edge at dimension 8 (exact
modal kernel, hexbem.farfield) is the same mechanical system as the plain N = 8 lattice with that
edge fixed. The two runs share nothing but the near-field model: one carries the far field through
the history convolution on Γ, the other carries every far-field particle.
"""

import numpy as np
import pytest

from hexbem.case import load_case
from hexbem.convolution import HistoryConvolution, SampledKernel
from hexbem.farfield import finite_far_field_kernel
from hexbem.simulation import energy_balance, simulate

BASE = """
[lattice]
N = 4
{lattice}
[nonlinearity]
{nonlinearity}
[load]
amplitude = {amplitude}
[time]
end = {end}
output_interval = 0.25
[boundary]
{boundary}
kernel_dt = 0.02
[solver]
rtol = 1e-9
atol = 1e-13
[output]
receivers = [[0, 0]]
"""

FIXED = 'kind = "fixed"\nfixed_N = 8'
BEM = 'kind = "bem"\nfar_field = "finite"\nfar_field_N = 8'


def _run(tmp_path, name, boundary, lattice="", nonlinearity='enabled = false\ngeometry = "linear"',
         amplitude="1.0e6", end=15.0):
    d = tmp_path / name
    d.mkdir()
    (d / "case.toml").write_text(BASE.format(boundary=boundary, lattice=lattice, nonlinearity=nonlinearity,
                                             amplitude=amplitude, end=end))
    ds, hist = simulate(load_case(d))
    assert hist.complete, hist.message
    return ds


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_kernel_limits():
    # β(0) = 0 and β̇(0) = M_F⁻¹ (hexbem.conventions §4): the modal sum's completeness, independent of the time grid.
    k = finite_far_field_kernel(4, 8, 0.2, 0.05, 1.0)
    from hexbem.lattice import build_lattice

    mf = np.repeat(build_lattice(4).far_mass_gamma, 2)
    np.testing.assert_allclose(k.beta[0], 0, atol=1e-14)
    np.testing.assert_allclose(k.beta_dot[0], np.diag(1 / mf), atol=1e-12)
    np.testing.assert_allclose(k.beta[3], k.beta[3].T, atol=1e-15)


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_product_integration_is_exact_for_linear_g(alpha):
    # For g linear in time the product rule is exact whatever the steps; compare with a fine quadrature
    # of ∫ (β̈ + 2αβ̇ + α²β)(t − τ) g(τ) dτ (the stabilised boundary equation's three levels) using the
    # closed-form kernel on a 1e-4 grid (Simpson, error ~1e-13).
    dt_fine = 1e-4
    k_fine = finite_far_field_kernel(2, 4, 0.2, dt_fine, 3.0)
    k = SampledKernel(dt=0.01, beta=k_fine.beta[::100], beta_dot=k_fine.beta_dot[::100],
                      beta_ddot=k_fine.beta_ddot[::100])
    n = k.n
    rng = np.random.default_rng(1)
    slope = rng.standard_normal(n)
    conv = HistoryConvolution(k, stabilization=alpha)
    times = np.concatenate([[0.0], np.sort(rng.uniform(0, 2.5, 30))])
    for t in times:
        conv.accept(t, slope * t)
    t = 2.73
    known, Q = conv.split(t)
    H = known + Q @ (slope * t)
    tau = np.arange(0, t + dt_fine / 2, dt_fine)
    j = np.round((t - tau) / dt_fine).astype(int)
    kern = k_fine.beta_ddot[j] + 2 * alpha * k_fine.beta_dot[j] + alpha**2 * k_fine.beta[j]
    f = np.einsum("kij,kj->ki", kern, slope[None] * tau[:, None])
    from scipy.integrate import simpson

    ref = simpson(f, x=tau, axis=0)
    # Cubic-Hermite interpolation of β at dt = 0.01 errs by ~dt⁴|β⁗|/384 ≈ 1e-10 relative.
    assert np.abs(H - ref).max() < 1e-8 * np.abs(ref).max()


def test_kernel_antiderivatives_against_closed_form():
    # B₁ = ∫β and B₂ = ∫B₁ of the finite far field have closed forms per mode (∫ e^{rt} = (e^{rt} − 1)/r).
    # The Hermite-consistent cumulative rule is 4th order: at dt = 0.05 the error is ~dt⁴ max|β⁗| t/720.
    from hexbem.farfield import finite_far_field_modes

    zeta, dt, T = 0.2, 0.05, 20.0
    k = finite_far_field_kernel(2, 4, zeta, dt, T)
    B1, B2 = k.antiderivatives()
    lam, V = finite_far_field_modes(2, 4)
    disc = np.sqrt((zeta * lam) ** 2 - lam + 0j)
    r1, r2 = -zeta * lam + disc, -zeta * lam - disc
    t = np.arange(len(k.beta))[:, None] * dt
    i1 = lambda r: (np.exp(r * t) - 1) / r
    i2 = lambda r: (i1(r) - t) / r
    series = lambda w: np.einsum("iq,tq,jq->tij", V, np.real(w), V)
    ref1 = series((i1(r1) - i1(r2)) / (r1 - r2))
    ref2 = series((i2(r1) - i2(r2)) / (r1 - r2))
    assert np.abs(B1 - ref1).max() < 1e-7 * np.abs(ref1).max()
    assert np.abs(B2 - ref2).max() < 1e-7 * np.abs(ref2).max()


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_graded_kernel_grid_against_the_fine_grid(halfplane_N2_kernel, alpha):
    # The graded grid (spacing dt·2^ℓ where the kernel is smooth enough) against the single fine grid
    # (grading_tolerance = 0): levels are chosen so that C's Hermite interpolation errs ≤ tol·max|β| at
    # every fine grid point, so a history sum over unit weights errs by at most about that (× the number
    # of lags for adversarial signs; random weights give far less).
    k = halfplane_N2_kernel
    graded = HistoryConvolution(k, stabilization=alpha, grading_tolerance=1e-9)
    fine = HistoryConvolution(k, stabilization=alpha, grading_tolerance=0.0)
    assert len(fine.levels) == 1 and len(graded.levels) > 2
    assert sum(lv.nodes for lv in graded.levels) < 0.6 * fine.levels[0].nodes
    rng = np.random.default_rng(5)
    lags = np.concatenate([[0.0, k.t_max], rng.uniform(0, k.t_max, 2000)])
    x = rng.standard_normal((len(lags), k.n))
    a, b = graded._beta_sum(lags, x), fine._beta_sum(lags, x)
    assert np.abs(a - b).max() < 1e-9 * np.abs(k.beta).max() * np.sqrt(len(lags)) * 5
    for h in (1e-3, 0.05, 0.7):
        np.testing.assert_allclose(graded._matrix_at(h), fine._matrix_at(h), rtol=0, atol=1e-15)


@pytest.fixture(scope="module")
def halfplane_N2_kernel():
    from hexbem.kernel import compute_kernel

    return compute_kernel(2, 0.2, 60.0, 0.05, 1e-8).kernel


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_stabilised_boundary_equation_does_not_drift(tmp_path, halfplane_N2_kernel, alpha):
    # The boundary equation is enforced at the level of accelerations (Eq. 46), so a uniform translation
    # of the near field is a null mode of its error: without feedback (α = 0) IDA's and the product rule's
    # errors integrate into a rigid drift that grows linearly in t (measured at t = 60: 7e-4 relative L2,
    # late error 4e-4 of the peak). With α = 1 the constraint u_Γ + β*g = 0 is restored at rate 1 and the
    # error stays at the solver's level, against the half-plane response by inverse Laplace (independent of the
    # time-domain machinery). At the default rtol 1e-8, measured 3.3e-6 and 1.0e-7 (1.7e-5 and 1.4e-6 at 1e-7,
    # 1.3e-6 and 6.6e-8 at 1e-9: IDA's error, since outputs no longer cut its steps).
    from hexbem.halfplane import time_response
    from hexbem.simulation import build_dae
    from hexbem.solver import integrate

    d = tmp_path / "c"
    d.mkdir()
    (d / "case.toml").write_text(f"""[lattice]\nN = 2\n[nonlinearity]\nenabled = false\ngeometry = "linear"
[load]\namplitude = 1.0e5\n[time]\nend = 60.0\noutput_interval = 0.25\n[boundary]\nstabilization = {alpha}\n[output]\nreceivers = [[0, 0]]\n""")
    case = load_case(d)
    dae, lat, _, _ = build_dae(case, kernel=halfplane_N2_kernel)
    t = np.arange(1, 241) * 0.25
    hist = integrate(dae, t, rtol=1e-8, atol=1e-12, stops=(case.pulse().duration,))
    assert hist.complete, hist.message
    u = np.array(hist.y)[:, : 2 * lat.n_particles].reshape(len(t), -1, 2)[:, lat.index(0, 0)]
    ref = time_response((0, 0), case.load.direction, case.pulse(), [(0, 0)], t, zeta=0.2).values[:, 0]
    late = np.abs(u - ref)[-20:].max() / np.abs(ref).max()
    if alpha:
        assert _rel(u, ref) < 3e-5 and late < 1e-6
    else:
        assert late > 1e-5          # the drift this feedback removes is real


def test_linear_bem_equals_the_lattice_it_stands_for(tmp_path):
    fixed = _run(tmp_path, "fixed", FIXED)
    bem = _run(tmp_path, "bem", BEM)
    # IDA at rtol 1e-9 on both and the O(h²) product rule with IDA's steps: measured 5e-6 relative L2.
    assert _rel(bem.displacement.values, fixed.displacement.values) < 3e-5
    # The bem run's energy balance includes the energy radiated through Γ (18 % of the input by t = 15).
    assert energy_balance(bem) < 1e-7 and float(bem.energy_radiated[-1]) > 0.1 * float(bem.work_input[-1])


def test_nonlinear_bem_equals_the_lattice_it_stands_for(tmp_path):
    lattice = "perturbation = 0.16666666666666666\nseed = 7"
    nonlinearity = "enabled = true\n[[nonlinearity.weak_clusters]]\ncenter = [-1.0, 0.9]\nradius = 1.0"
    fixed = _run(tmp_path, "fixed", FIXED, lattice, nonlinearity, "2.0e6", end=12.0)
    bem = _run(tmp_path, "bem", BEM, lattice, nonlinearity, "2.0e6", end=12.0)
    assert bem.sizes["event"] > 5 and bem.sizes["event"] == fixed.sizes["event"]
    np.testing.assert_array_equal(bem.event_element.values, fixed.event_element.values)
    # Measured: event times within 2e-6 and 4e-7 to 1e-6 relative L2 (rtol 1e-10 to 1e-8); both are
    # integration and product-rule error, amplified by the non-smooth switches.
    assert np.abs(bem.event_time.values - fixed.event_time.values).max() < 5e-5
    assert _rel(bem.displacement.values, fixed.displacement.values) < 1e-5


@pytest.mark.parametrize("nonlinear", [False, True])
def test_recursive_modal_far_field_equals_direct_and_lattice(tmp_path, nonlinear):
    # The exact per-step recursion of the modal far field (hexbem.convolution.ModalConvolution) against the
    # direct product-integrated convolution and the big lattice: measured 3.6e-6 (linear) and 5.3e-7
    # (nonlinear) relative L2 against the lattice, the same as the direct mode.
    kw = {}
    if nonlinear:
        kw = dict(lattice="perturbation = 0.16666666666666666\nseed = 7",
                  nonlinearity="enabled = true\n[[nonlinearity.weak_clusters]]\ncenter = [-1.0, 0.9]\nradius = 1.0",
                  amplitude="2.0e6", end=12.0)
    fixed = _run(tmp_path, "fixed", FIXED, **kw)
    rec = _run(tmp_path, "rec", BEM + '\nkernel = "recursive"', **kw)
    assert _rel(rec.displacement.values, fixed.displacement.values) < (1e-5 if nonlinear else 3e-5)
    assert energy_balance(rec) < 1e-7


@pytest.mark.parametrize("alpha, zeta", [(0.0, 0.2), (1.0, 0.2), (1.0, 0.9)])
def test_modal_convolution_matches_history_convolution(alpha, zeta):
    # Same far field, two representations: for a random smooth g(t) sampled at irregular accepted times,
    # H(t) from the modal recursion equals the product-integrated sampled-kernel H(t). The sampled kernel's
    # cubic-Hermite interpolation at dt = 0.005 limits the agreement to ~1e-9 relative. At ζ = 0.9 the
    # modes with λ > 1/ζ² are overdamped (two real roots each, the rest carried by one complex root).
    from hexbem.modalconvolution import ModalConvolution
    from hexbem.farfield import finite_far_field_modes
    from hexbem.lattice import build_lattice

    lam, V = finite_far_field_modes(2, 4)
    assert (zeta * zeta * lam > 1).any() == (zeta > 0.5)
    mf = np.repeat(build_lattice(2).far_mass_gamma, 2)
    modal = ModalConvolution(lam, V, zeta, np.diag(1 / mf), stabilization=alpha)
    direct = HistoryConvolution(finite_far_field_kernel(2, 4, zeta, 0.005, 3.0), stabilization=alpha)
    rng = np.random.default_rng(3)
    a, w = rng.standard_normal((2, V.shape[0])), rng.uniform(0.5, 2.0, V.shape[0])
    g = lambda t: a[0] * np.sin(w * t) + a[1] * t * t
    for t in np.concatenate([[0.0], np.sort(rng.uniform(0, 2.5, 200))]):
        modal.accept(t, g(t) if t else np.zeros(V.shape[0]))
        direct.accept(t, g(t) if t else np.zeros(V.shape[0]))
    t = 2.6

    def H(conv):
        known, Q = conv.split(t)
        return known + Q @ g(t)

    assert np.abs(H(modal) - H(direct)).max() < 1e-8 * np.abs(H(direct)).max()


def _oscillator_reference(lam, V, zeta, alpha, minv, history, t, g_t):
    """H + 2α β̇*g + α² β*g at t for g piecewise linear through ``history`` [(t_k, g_k)] (a repeated time: the
    later g starts the next piece) and on to (t, g_t): each component z̈ + 2ζλż + λz = v_pᵀ g advanced over
    every piece by the matrix exponential of its augmented linear system, independent of the φ functions."""
    from scipy.linalg import expm

    pieces = list(zip(history[:-1], history[1:])) + [(history[-1], (t, g_t))]
    H = (V @ V.T - minv) @ g_t
    for p, lp in enumerate(lam):
        x = np.zeros(4)                                # (z, ż, f, ḟ), ḟ constant on a piece
        for (ta, ga), (tb, gb) in pieces:
            h = tb - ta
            if h <= 0:
                continue
            fa, fb = V[:, p] @ ga, V[:, p] @ gb
            x[2:] = fa, (fb - fa) / h
            M = np.zeros((4, 4))
            M[0, 1], M[1, 0], M[1, 1], M[1, 2], M[2, 3] = 1.0, -lp, -2 * zeta * lp, 1.0, 1.0
            x = expm(M * h) @ x
        H -= V[:, p] * ((2 * zeta * lp - 2 * alpha) * x[1] + (lp - alpha**2) * x[0])
    return H


@pytest.mark.parametrize("zeta", [0.2, 0.9])
def test_modal_convolution_against_matrix_exponential(zeta):
    # The exact oscillator update as hexbem runs it (accepts recorded and applied in the next split's pass over
    # V, a repeated accept at one time as after a state switch, several trial times between accepts, the
    # parity blocks), against the matrix exponential of each component's augmented system. ζ = 0.9 makes the
    # fast components overdamped (two real roots each). Both are exact for piecewise-linear g; 1e-11 is
    # rounding (the closed-form φ2 loses ~1e-16/|r h|).
    from hexbem.modalconvolution import ModalConvolution
    from hexbem.modal import inverse_far_mass, modal_fit, parity_bases

    fit = modal_fit(2, 0.2, t_window=10.0)
    lam, V, minv, alpha = fit.poles, fit.vectors, np.diag(inverse_far_mass(2)), 0.7
    assert (zeta * zeta * lam > 1).any() == (zeta > 0.5)
    conv = ModalConvolution(lam, V, zeta, minv, stabilization=alpha, subspaces=parity_bases(2))
    rng = np.random.default_rng(5)
    gs = rng.standard_normal((12, V.shape[0]))
    history = [(0.0, np.zeros(V.shape[0]))]
    conv.accept(0.0, history[0][1])
    script = [("trial", 0.05), ("trial", 0.1), ("accept", 0.1), ("accept", 0.1), ("trial", 0.4), ("accept", 0.3),
              ("trial", 0.3), ("accept", 1.7), ("trial", 1.75), ("trial", 1.72), ("accept", 1.72), ("trial", 6.0)]
    for k, (what, t) in enumerate(script):
        if what == "accept":
            conv.accept(t, gs[k])
            history.append((t, gs[k]))
            continue
        known, Q = conv.split(t)
        H = known + Q @ gs[k]
        ref = _oscillator_reference(lam, V, zeta, alpha, minv, history, t, gs[k])
        assert np.abs(H - ref).max() <= 1e-11 * np.abs(ref).max(), (k, t)


def test_modal_weight_series_and_parity_blocks():
    # The implicit weight Q(h) from its power series in h against the same weight from the closed-form φ2
    # in low-rank form (the closed form loses ~1e-16/|r h| to cancellation, hence 1e-11 at h ≥ 1e-4), and
    # the passes over V on the two mirror-parity blocks against the pass over V itself (rounding only).
    from hexbem.modalconvolution import ModalConvolution, _LowRankUpdate
    from hexbem.modal import inverse_far_mass, modal_fit, parity_bases

    fit = modal_fit(2, 0.2, t_window=10.0)
    minv = np.diag(inverse_far_mass(2))
    plain = ModalConvolution(fit.poles, fit.vectors, 0.2, minv, stabilization=1.0)
    blocks = ModalConvolution(fit.poles, fit.vectors, 0.2, minv, stabilization=1.0, subspaces=parity_bases(2))
    assert plain._blocks[0][0] is None and len(blocks._blocks) == 2
    assert sorted(len(cols) for _, _, cols in blocks._blocks) == [len(fit.poles) // 2] * 2
    radius = np.abs(plain.r).max()
    for h in (1e-4, 1e-2, 0.3, 1.0, plain.SERIES_RANGE / radius):
        _, _, B = plain._step(h)
        low_rank = _LowRankUpdate(plain.correction, plain.V, plain._per_component(plain.kappa * B)).toarray()
        series = blocks._weight_matrix(h)
        assert np.abs(series - low_rank).max() <= 1e-11 * np.abs(low_rank).max(), h
        # The terms a step needs (_series_terms) against all of them: the dropped ones are below 1e-17.
        full = blocks.correction - np.tensordot(h ** np.arange(1, blocks.SERIES_TERMS + 1), blocks._series, axes=1)
        assert np.abs(series - full).max() <= 1e-15 * np.abs(full).max(), h
    g = np.random.default_rng(1).standard_normal(fit.vectors.shape[0])
    # A whole history: both give the same H to rounding, also past the series' range (low-rank there).
    for conv in (plain, blocks):
        conv.accept(0.0, np.zeros(len(g)))
        for t in (0.1, 0.35, 1.0, 2.5, 6.0):
            conv.accept(t, np.sin(t) * g)
    for t in (6.2, 6.0 + 3 * plain.SERIES_RANGE / radius):
        (k1, Q1), (k2, Q2) = plain.split(t), blocks.split(t)
        h1, h2 = k1 + Q1 @ g, k2 + Q2 @ g
        assert np.abs(h1 - h2).max() <= 1e-11 * np.abs(h1).max()
    with pytest.raises(ValueError, match="do not lie in one of the given subspaces"):
        ModalConvolution(fit.poles, fit.vectors, 0.2, minv, subspaces=[np.eye(len(g))[:, :7], np.eye(len(g))[:, 7:]])


def test_oscillator_factors_against_mpmath():
    # e^x, φ1 − φ2 and φ2 of the exact oscillator update (c = h = 1, so A = φ1 − φ2 and B = φ2), over |x|
    # from 1e-8 to 10 in every direction of the complex plane, against 40-digit mpmath. The closed forms lose
    # ~1e-16/|x| to cancellation just above the series threshold |x| = 1e-2, hence 1e-13; and c h scales both.
    import mpmath as mp

    from hexbem.modalconvolution import _oscillator_factors

    rng = np.random.default_rng(0)
    x = 10 ** rng.uniform(-8, 1, 300) * np.exp(1j * rng.uniform(0, 2 * np.pi, 300))
    x[:4] = [1e-2 * (1 - 1e-12), 1e-2 * (1 + 1e-12), 1e-2j, -1e-2]        # either side of the threshold
    e, A, B = _oscillator_factors(x, np.ones(len(x), complex), 1.0)
    with mp.workdps(40):
        for xi, a, b in zip(x, A, B):
            z = mp.mpc(xi.real, xi.imag)
            phi2 = (mp.exp(z) - 1 - z) / z**2
            phi12 = (mp.exp(z) - 1) / z - phi2
            assert abs(complex(phi12) - a) <= 1e-13 * abs(a)
            assert abs(complex(phi2) - b) <= 1e-13 * abs(b)
    # e = (e^x − 1) + 1 carries an absolute rounding of ~1e-16, which is all the update ξ ← e ξ sees.
    np.testing.assert_allclose(e, np.exp(x), rtol=4e-15, atol=3e-16)
    c, h = rng.normal(size=len(x)) + 1j * rng.normal(size=len(x)), 0.37
    e2, A2, B2 = _oscillator_factors(x / h, c, h)
    np.testing.assert_allclose(A2, c * h * A, rtol=1e-14)
    np.testing.assert_allclose(B2, c * h * B, rtol=1e-14)
