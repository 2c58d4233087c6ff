"""The modal (recursive) half-plane far field, hexbem.modal, against independent references.

References: the Laplace-domain compliance of hexbem.boundary (θ-quadrature of the chain, shares
nothing with the Lanczos recurrence but the lattice), the direct time-domain kernel of hexbem.kernel
(de Hoog inverse transform of that compliance), the finite far field's exact modes (dense eigh of the
patch, exact before its edge's reflection returns) and the exact moments of hexbem.kernel.MomentSeries.
All with N = 2 and short windows so that the file runs in ~20 s.
"""

import numpy as np
import pytest

from hexbem import boundary as bd
from hexbem.case import load_case
from hexbem.kernel import MomentSeries, compute_kernel, inverse_far_mass
from hexbem.modal import ModalFit, check_points, gauss_quadrature, lanczos_coefficients, modal_fit, modal_hash
from hexbem.modalstore import load_modal_fit, modal_fit_for_case, modal_store_path, save_modal_fit

ZETA = 0.2
WINDOW = 40.0


@pytest.fixture(scope="module")
def fit2():
    return modal_fit(2, ZETA, WINDOW, 1e-8)


@pytest.fixture(scope="module")
def direct2():
    return compute_kernel(2, ZETA, WINDOW, 0.05, 1e-8)


def test_poles_residues_and_sum_rule(fit2):
    assert isinstance(fit2, ModalFit) and fit2.reached
    n = 2 * (3 * 2 + 1)
    assert fit2.vectors.shape == (n, fit2.n_poles) and fit2.n_poles == fit2.blocks * n
    # Ritz values lie inside the spectrum's hull: the band [0, 2] and the Γ-localised modes below 2.05.
    assert fit2.poles.min() > 0 and fit2.poles.max() < 2.05
    assert np.all(np.diff(fit2.poles) >= 0)
    # Residues are rank one, W_q = v_q v_qᵀ, hence PSD; summed they give M_F⁻¹ (Y orthogonal): rounding.
    S = fit2.vectors @ fit2.vectors.T
    minv = inverse_far_mass(2)
    assert np.abs(S - np.diag(minv)).max() < 1e-14 * minv.max()
    W = np.einsum("iq,jq->qij", fit2.vectors[:, :5], fit2.vectors[:, :5])
    assert np.linalg.eigvalsh(W).min() > -1e-16


def test_moments_match_the_far_field(fit2):
    # The k-block Gauss quadrature reproduces m_j = [(M⁻¹K)^j M⁻¹]_ΓΓ for j ≤ 2k − 1. m_1 gives
    # β̈(0⁺) = −2ζ m_1. The moments grow like 2.05^j and the products add rounding of ≈ j ε each.
    ms = MomentSeries(2)
    lam, V = fit2.poles, fit2.vectors
    for j in range(1, 25):
        mj = np.einsum("iq,q,jq->ij", V, lam**j, V)
        assert np.abs(mj - ms.m[j]).max() < 1e-13 * j * np.abs(ms.m[j]).max(), j


def test_lanczos_prefix_reuse_and_parities():
    s, a = lanczos_coefficients(2, 6)
    s3, a3 = lanczos_coefficients(2, 3)
    np.testing.assert_array_equal(s3.diag, s.diag[:3])
    assert s.basis.shape == a.basis.shape == (14, 7)
    # Both parities together: the Gauss rule of β0 at a point off the spectrum, against the direct β0.
    lam, V = gauss_quadrature((s, a), 6)
    w = -1.0 + 0.5j
    approx = np.einsum("iq,q,jq->ij", V, 1 / (lam - w), V)
    exact = bd.compliance0(w, 2)
    # Gauss with 6 blocks at |w| ≈ 1 from the band: measured 1e-9; geometric convergence.
    assert np.abs(approx - exact).max() < 1e-7 * np.abs(exact).max()


def test_compliance_off_the_spectrum(fit2):
    # The check points are where a fit for the window can be accurate (hexbem.modal.check_points):
    # Re s ≥ 20/t_window, and the imaginary axis where ζΩ²t_window ≥ 20; the error there is about
    # e^{−20} of β. Measured ≤ 3e-10 relative; the estimate error_s (fit vs 4 blocks fewer) bounds it.
    pts = check_points(ZETA, WINDOW)
    exact = bd.compliance(pts, 2, ZETA)
    got = fit2.compliance(pts)
    err = np.abs(got - exact).max(axis=(1, 2)) / np.abs(exact).max(axis=(1, 2))
    assert err.max() < 1e-8
    assert fit2.error_s < 1e-6
    # At large |s| everything is the sum rule: s²β(s) → M_F⁻¹.
    s = 300.0
    assert np.abs(s * s * fit2.compliance(s) - np.diag(inverse_far_mass(2))).max() < 1e-2 * 3


def test_kernel_against_direct_inverse_transform(fit2, direct2):
    # β̈ of the fit (closed-form oscillator originals) against the de Hoog kernel on 0 < t ≤ 40. The direct
    # kernel's own estimate is ≈ 1e-9 (pessimistic); measured difference 4.7e-11, i.e. the direct kernel's
    # accuracy (the fit's estimate, k against k − 4 blocks, is 3e-13). So the difference must lie within
    # the two estimates together.
    t = direct2.t[1:]
    b, bd_, bdd = fit2.kernels(t)
    ref = direct2.kernel
    for got, want in ((b, ref.beta[1:]), (bd_, ref.beta_dot[1:]), (bdd, ref.beta_ddot[1:])):
        assert np.abs(got - want).max() < 1e-9 * np.abs(want).max()
    actual = np.abs(bdd - ref.beta_ddot[1:]).max() / np.abs(ref.beta_ddot).max()
    assert fit2.error_t <= 1e-8 and actual <= fit2.error_t + direct2.error


def test_too_few_blocks_are_detected(direct2):
    # 10 blocks reflect at t ≈ 2.4·10 − 17 ≈ 7 < 40: the estimate must flag it, and be pessimistic.
    small = modal_fit(2, ZETA, WINDOW, 1e-8, blocks=10)
    assert not small.reached
    (bdd,) = small.kernels(direct2.t[1:], (2,))
    actual = np.abs(bdd - direct2.kernel.beta_ddot[1:]).max() / np.abs(direct2.kernel.beta_ddot).max()
    assert actual > 1e-6 and small.error_t > 0.5 * actual


def test_early_times_against_finite_far_field(fit2):
    # The far field cut at L = 14 with a fixed edge (dense eigh, hexbem.farfield) is the half-plane until its
    # edge's reflection returns, t ≈ 2·(L − N)·(√3/2)/1.2 ≈ 17. Before that: agreement to rounding-level
    # (measured 1e-12; the precursor of the reflection is far below it at t ≤ 12).
    from hexbem.farfield import finite_far_field_kernel

    ref = finite_far_field_kernel(2, 14, ZETA, 0.05, 12.0)
    t = ref.dt * np.arange(1, len(ref.beta))
    b, bd_, bdd = fit2.kernels(t)
    for got, want in ((b, ref.beta[1:]), (bd_, ref.beta_dot[1:]), (bdd, ref.beta_ddot[1:])):
        assert np.abs(got - want).max() < 1e-10 * np.abs(want).max()


def test_fit_file_round_trip_and_case_reuse(tmp_path, fit2, monkeypatch, private_store):
    path = save_modal_fit(fit2, tmp_path / "m.nc")
    back = load_modal_fit(path)
    np.testing.assert_array_equal(back.poles, fit2.poles)
    np.testing.assert_array_equal(back.vectors, fit2.vectors)
    assert back.info["hash"] == fit2.info["hash"] == modal_hash(2, ZETA, 1e-8)
    assert (back.blocks, back.error_t, back.error_s) == (fit2.blocks, fit2.error_t, fit2.error_s)
    # the per-time estimate comes back, so a loaded fit judges shorter windows as the fit itself does
    for t_window in (0.35, 5.0, WINDOW):
        assert back.error_t_within(t_window) == fit2.error_t_within(t_window)
    assert fit2.error_t_within(WINDOW) == pytest.approx(fit2.error_t, rel=1e-12)
    assert fit2.error_t_within(2 * WINDOW) == np.inf and fit2.serves(10.0) and not fit2.serves(2 * WINDOW)

    d = tmp_path / "case"
    d.mkdir()
    (d / "case.toml").write_text('[lattice]\nN = 2\n[time]\nend = 12.0\n[boundary]\nkind = "bem"\n'
                                 'kernel = "recursive"\n[output]\nreceivers = [[0, 0]]\n')
    case = load_case(d)
    import hexbem.modalstore as hm

    calls = []
    real = hm.modal_fit
    monkeypatch.setattr(hm, "modal_fit", lambda *a, **k: calls.append(a) or real(*a, **k))
    assert modal_store_path(case) is None
    first = modal_fit_for_case(case)
    entry = modal_store_path(case)
    assert first.info["origin"] == "computed" and first.info["path"] == str(entry) and len(calls) == 1
    assert entry.is_file() and entry.parent.parent == private_store and not (d / "kernels").exists()
    again = modal_fit_for_case(case)
    assert again.info["origin"] == "reused" and len(calls) == 1
    np.testing.assert_array_equal(again.vectors, first.vectors)
    longer = modal_fit_for_case(case, t_end=20.0)           # a longer window: refitted, replacing the shorter
    assert len(calls) == 2 and longer.info["origin"] == "computed" and not entry.exists()
    shorter = modal_fit_for_case(case)                      # ... which now serves the case's own window
    assert shorter.info["origin"] == "reused" and shorter.t_window == 20.0 and len(calls) == 2
    assert shorter.info["t_requested"] == 12.0 and shorter.info["error_t_requested"] <= 1e-8


def test_bad_inputs():
    with pytest.raises(ValueError):
        modal_fit(2, -0.1, 10.0)
    with pytest.raises(ValueError):
        modal_fit(2, 0.2, 0.0)
    with pytest.raises(ValueError):
        modal_fit(2, 0.2, 10.0, tol=2.0)
    with pytest.raises(ValueError, match="critically damped"):
        modal_fit(2, 0.9, 10.0)


CASE = """[lattice]
N = 2
[nonlinearity]
enabled = false
geometry = "linear"
[load]
amplitude = 1.0e5
[time]
end = 20.0
output_interval = 0.25
[boundary]
kind = "bem"
kernel = "{mode}"
[solver]
rtol = 1e-9
atol = 1e-13
[output]
receivers = [[0, 0], [2, 2]]
"""


def test_recursive_half_plane_run_equals_direct(tmp_path):
    # A linear bem run with the half-plane far field: recursive (this fit, exact per-step oscillators) against
    # direct (sampled de Hoog kernel, product integration). Both carry IDA's error and the direct one the
    # product rule's: measured 2.4e-7 and 5.2e-7 relative L2 at rtol 1e-9 (2.7e-6, 6.5e-6 at rtol 1e-7, so
    # the difference is the time integration's, not the fit's 1e-10).
    from hexbem.simulation import simulate

    out = {}
    for mode in ("direct", "recursive"):
        d = tmp_path / mode
        d.mkdir()
        (d / "case.toml").write_text(CASE.format(mode=mode))
        ds, hist = simulate(load_case(d))
        assert hist.complete, hist.message
        out[mode] = ds
    for m, n in ((0, 0), (2, 2)):
        i = int(np.flatnonzero((out["direct"].m.values == m) & (out["direct"].n.values == n))[0])
        a = out["recursive"].displacement.values[:, i]
        b = out["direct"].displacement.values[:, i]
        assert np.linalg.norm(a - b) / np.linalg.norm(b) < 3e-6
