"""The layered far field in the time domain: its kernels β, β̇, β̈ (hexbem.layeredkernel) and a linear run.

References: the half-plane's own kernel (hexbem.kernel, a different series and sample path) for a one-layer
medium; the far field's lattice ODE integrated exactly in time (scipy's expm_multiply on the first-order
system of a brute-force strip, tests/bruteforce.py: no Laplace transform at all) until the strip's side
edges answer; and the inverse Laplace transform of the layered Green's function for a whole run.
"""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import expm_multiply

import bruteforce as bf
from hexbem import geometry as geo
from hexbem.assembly import mass_matrix, stiffness_matrix
from hexbem.kernel import compute_kernel
from hexbem.layeredkernel import PencilSeries, compute_layered_kernel
from hexbem.layers import Layer, Layering

TWO_LAYERS = Layering((Layer(8), Layer(8, stiffness=4.0)), base="rigid")


def test_one_layer_kernel_is_the_half_plane_kernel():
    # Same far field, two codes: the 1/s series and the layered Green's function against the w-moment
    # series and the half-plane Green's function. Both estimate ~1e-9; measured agreement 1.3e-11.
    one = Layering((Layer(None),))
    a = compute_layered_kernel(2, one, t_end=20.0, dt=0.05)
    b = compute_kernel(2, 0.2, t_end=20.0, dt=0.05)
    for name in ("beta", "beta_dot", "beta_ddot"):
        x, y = getattr(a.kernel, name), getattr(b.kernel, name)
        assert np.abs(x - y).max() <= 1e-9 * np.abs(y).max(), name


def _strip_far_field(layering, N, half_width):
    """K, C, M (sparse) of the strip's far-field triangles over its free dofs, and Γ's positions in them."""
    P = bf.strip(layering, half_width, 0)
    mn, tri = P["mn"], P["tri"]
    far = ~geo.in_near_field(mn, N)[tri].all(axis=1)
    pos = geo.regular_position(mn)
    K = C = M = 0
    for k, L in enumerate(layering.layers):
        sel = tri[far & (P["layer"] == k)]
        Kk = L.stiffness * stiffness_matrix(pos, sel, n_particles=len(mn))
        K = K + Kk
        C = C + 2 * L.damping_ratio * np.sqrt(L.density / L.stiffness) * Kk
        M = M + L.density * mass_matrix(sel, len(mn))
    keep = np.setdiff1d(P["free"], np.flatnonzero(geo.in_near_field(mn, N) & ~np.isin(
        np.arange(len(mn)), [P["lookup"][p] for p in geo.interface(N)])))
    d = bf._dofs(keep)
    where = {int(i): k for k, i in enumerate(keep)}
    gam = bf._dofs([where[P["lookup"][p]] for p in geo.interface(N)])
    return K.tocsr()[d][:, d], C.tocsr()[d][:, d], M.tocsr()[d][:, d], gam


def test_kernel_matches_the_far_field_lattice_integrated_in_time():
    # β(t) e_j is u(t) of the far field alone after a unit impulse at Γ dof j: x' = A x, x(0) = (0, M⁻¹e_j),
    # and β̈ = −M⁻¹(K u + C v) on Γ. A strip of half-width 20 ℓ: its side edges answer after
    # 2·18ℓ / c_P(layer 2) = 29, so t ≤ 20 is the layered medium (the P wave meets the rigid base and comes
    # back by t = 2·13.9/0.61 = 45 in layer 1 alone, sooner through the stiff layer). The kernel estimates
    # ~1e-9 and expm_multiply works to double precision; measured 5e-12; tolerance 1e-7 of max.
    N, t_end, dt = 2, 20.0, 0.05
    K, C, M, gam = _strip_far_field(TWO_LAYERS, N, 20)
    minv = 1.0 / M.diagonal()
    n = K.shape[0]
    A = sp.bmat([[None, sp.identity(n)], [-sp.diags(minv) @ K, -sp.diags(minv) @ C]]).tocsc()
    X0 = np.zeros((2 * n, len(gam)))
    X0[n + gam, np.arange(len(gam))] = minv[gam]
    steps = int(round(t_end / dt))
    X = expm_multiply(A, X0, start=0.0, stop=t_end, num=steps + 1, endpoint=True)   # (T, 2n, J)
    beta = X[:, gam, :]
    beta_ddot = -(minv[:, None] * (K @ X[:, :n, :].transpose(1, 0, 2).reshape(n, -1)
                                    + C @ X[:, n:, :].transpose(1, 0, 2).reshape(n, -1))).reshape(n, steps + 1, -1)
    beta_ddot = beta_ddot[gam].transpose(1, 0, 2)
    k = compute_layered_kernel(N, TWO_LAYERS, t_end=t_end, dt=dt).kernel
    assert np.abs(k.beta - beta).max() <= 1e-7 * np.abs(beta).max()
    assert np.abs(k.beta_ddot[1:] - beta_ddot[1:]).max() <= 1e-7 * np.abs(beta_ddot).max()


def test_series_and_short_time_checks():
    # The kernel's own checks: the 1/s series against the Green's function at |s| = 2ρ (measured 4e-16), the
    # inverse transforms against the entire short-time series on t ≤ 1 (measured ≤ 7e-12).
    r = compute_layered_kernel(2, TWO_LAYERS, t_end=8.0, dt=0.05)
    c = r.params["checks"]
    assert c["high_s_series"] < 1e-13
    assert max(c[f"short_time_series_{k}"] for k in ("beta", "beta_dot", "beta_ddot")) < 1e-9
    assert r.params["nodes_series"] > 0 and r.params["nodes_direct"] > 0
    # β̈(0⁺) = −M_F⁻¹ C_F,ΓΓ M_F⁻¹: negative on the diagonal (damping), c_1 of the series.
    assert np.all(np.diag(r.kernel.beta_ddot[0]) < 0)
    np.testing.assert_allclose(r.kernel.beta_ddot[0], PencilSeries(2, TWO_LAYERS).c[1], rtol=0, atol=1e-15)


def test_a_rigid_base_below_the_near_field_is_refused():
    with pytest.raises(ValueError, match="not above the rigid base"):
        compute_layered_kernel(4, Layering((Layer(4),), base="rigid"), t_end=1.0)


# The near field N = 3 reaches across the interface at row 2 into the stiff layer (its triangles weighted by
# their layers, hexbem.lattice.layered_near_field).
LINEAR = {"medium": {"base": "rigid", "layers": [{"rows": 2}, {"rows": 4, "youngs_modulus": 60e6}]},
          "lattice": {"N": 3}, "nonlinearity": {"enabled": False, "geometry": "linear"},
          "load": {"amplitude": 1e5, "frequency": 0.5}, "time": {"end": 45.0, "output_interval": 0.1},
          "boundary": {"kernel": "direct"}, "output": {"receivers": [[0, 0], [3, 1]]}}


@pytest.fixture(scope="module")
def linear_bem(tmp_path_factory):
    from hexbem.case import from_dict
    from hexbem.simulation import simulate

    case = from_dict(LINEAR, directory=tmp_path_factory.mktemp("layered"))
    return case, *simulate(case)


def test_linear_run_on_a_layer_against_the_inverse_laplace_reference(linear_bem):
    # The whole chain: a linear N = 3 near field across two layers (2 rows, then 4 rows at 3E) over a rigid base
    # at row 6, the layered kernel in the boundary equation, IDA — against the inverse Laplace transform of
    # the layered Green's function times the load (a different path: no kernel, no convolution, no IDA).
    # The P wave returns from the base within 2·5.2/0.61 = 17, so t ≤ 45 holds at least two reflections.
    # Measured 2.2e-6 (IDA's rtol 1e-8 dominates, as for the half-plane; N = 4 on 16 rows to t = 120:
    # 1.3e-6); the target is 1e-5. The same run with the near field's triangles unweighted (all
    # in the top layer) is off by 0.35.
    from hexbem.halfplane import time_response_for_case
    from hexbem.metrics import relative_l2

    case, ds, hist = linear_bem
    assert hist.complete
    ref = time_response_for_case(case)
    assert ref.params["estimate"] < 1e-8
    assert relative_l2(ds.receiver_displacement.values[1:], ref.values) <= 1e-5
    # and the energy balances with the layered far field's radiated (here: absorbed below) energy
    assert ds.attrs["energy_balance_residual"] < 1e-6


def test_the_wide_fixed_reference_on_the_same_base(linear_bem):
    # boundary.kind = "fixed": the same layers out to a fixed edge Γ_20, on the same rigid base (the lattice
    # of hexbem.lattice.build_layered_reference, its triangles weighted by their layers). It is the layered
    # medium until its side edges answer: 2·(17 − 1.5)ℓ / c_P(3E layer, 1.06) = 29, so t ≤ 25.
    # Measured 1.1e-6 (IDA's tolerance on both runs); target 1e-5.
    from hexbem.metrics import relative_l2
    from hexbem.simulation import simulate

    case, ds, _ = linear_bem
    fixed = case.replace(boundary={"kind": "fixed", "fixed_N": 20}, time={"end": 25.0, "output_interval": 0.1})
    lat = fixed.reference_lattice()
    assert lat.mn[:, 1].max() == 6 and np.all(lat.on_gamma[lat.mn[:, 1] == 6])     # the base row is held
    ref, hist = simulate(fixed)
    assert hist.complete
    n = ref.sizes["time"]
    assert relative_l2(ds.receiver_displacement.values[:n], ref.receiver_displacement.values) <= 1e-5
