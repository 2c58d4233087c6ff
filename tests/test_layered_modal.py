"""The modal (recursive) far field of a layered medium, hexbem.modal with ``medium=``, against independent references.

References: the layered direct kernel (hexbem.layeredkernel: de Hoog inverse transform of the layered Green's
function per θ; itself checked against the far field's lattice ODE integrated by expm_multiply in
tests/test_layered_kernel.py), the layered compliance β(s) of hexbem.boundary (θ-quadrature of the chain,
shares nothing with the Lanczos recurrence but the lattice), the far-field masses of the layered patch (sum
rule) and, for a whole run, the inverse Laplace transform of the layered Green's function.

PROP: the near field N = 3 reaches across an interface at row 2 into a layer twice as dense and four times as
stiff, on a rigid base at row 6. Its damping ratio 0.2·√2 makes ζ√(ρ/E) equal in both layers (proportional
damping, the modal fit's condition). The thin strip under Γ (rows 4 and 5 free) makes the Krylov space from
Γ grow by fewer directions than the block size: block Lanczos deflates.
"""

import math

import numpy as np
import pytest

from hexbem import boundary as bd
from hexbem.layeredkernel import compute_layered_kernel
from hexbem.layers import Layer, Layering
from hexbem.modal import check_points, inverse_far_mass, modal_fit, modal_hash
from hexbem.modalstore import load_modal_fit, save_modal_fit

PROP = Layering((Layer(2), Layer(4, density=2.0, stiffness=4.0, damping_ratio=0.2 * math.sqrt(2.0))), base="rigid")
WINDOW = 30.0


@pytest.fixture(scope="module")
def fit3():
    return modal_fit(3, t_window=WINDOW, medium=PROP)


@pytest.fixture(scope="module")
def direct3():
    return compute_layered_kernel(3, PROP, t_end=WINDOW, dt=0.05)


def test_kernels_match_the_layered_direct_kernel(fit3, direct3):
    # Two codes for one far field: Gauss quadrature of the undamped layered patch from Γ, and the inverse
    # Laplace transform of the layered Green's function. Measured 2.7e-11 (β̈; β 4.8e-12: the direct kernel's level);
    # the fit's target is 1e-8 of max over the window.
    assert fit3.reached and fit3.info["deflated_directions"] > 0
    t = direct3.t[1:]
    for got, name in zip(fit3.kernels(t), ("beta", "beta_dot", "beta_ddot")):
        want = getattr(direct3.kernel, name)[1:]
        assert np.abs(got - want).max() <= 1e-8 * np.abs(want).max(), name


def test_sum_rule_and_passivity(fit3):
    # Residues v_q v_qᵀ sum to the layered far field's M_F⁻¹ (the dense layer under Γ's lower part makes it
    # half the half-plane's there); poles inside the spectrum's hull, 0 < λ ≤ 2.05·max(e/r).
    minv = inverse_far_mass(3, PROP)
    assert np.abs(minv / inverse_far_mass(3) - 1).max() >= 0.5 - 1e-12
    # The sum rule holds to the orthogonality of the eigenvectors' first rows, which products of plane rotations
    # (band reduction and implicit QL, hexbem.bandeig) keep to O(n u) for the order n of each parity's Jacobi
    # matrix: here P/2 = 269, 6e-14 (measured 7.4e-16; with MRRR, which this replaced, 7e-15 and 1.1e-14 for two
    # Lanczos matrices of this medium that differ by rounding; an error in the rule would be O(1e-3)).
    S = fit3.vectors @ fit3.vectors.T
    assert np.abs(S - np.diag(minv)).max() < fit3.n_poles / 2 * np.finfo(float).eps * minv.max()
    assert fit3.poles.min() > 0 and fit3.poles.max() < 2.05 * 2.0
    # below the layer's first cut-off nothing radiates: no pole under it
    assert math.sqrt(fit3.poles.min()) >= PROP.cutoffs(1)[0] * (1 - 1e-6)


def test_compliance_in_s_matches_the_layered_green_function(fit3):
    # At the fit's check points in the right half-plane the fit's error is about e^{−σ t_window}; measured
    # 8e-16 at every point here (σ = 0.67, e^{−20} = 2e-9 would be the bound). Tolerance 1e-8 of max|β|.
    for s in check_points(fit3.zeta, WINDOW):
        if s.real <= 0:
            continue
        ref = bd.compliance(s, 3, medium=PROP)
        assert np.abs(fit3.compliance(s) - ref).max() <= 1e-8 * np.abs(ref).max(), s


def test_non_proportional_layers_are_refused():
    two = Layering((Layer(8), Layer(8, stiffness=4.0)), base="rigid")
    with pytest.raises(ValueError, match="not proportionally damped"):
        modal_fit(4, t_window=10.0, medium=two)
    with pytest.raises(ValueError, match="conflicts with the medium's top layer"):
        modal_fit(3, 0.1, t_window=10.0, medium=PROP)


def test_hash_and_file_round_trip(fit3, tmp_path):
    keys = {modal_hash(3, 0.2, 1e-8), modal_hash(3, 0.2, 1e-8, medium=PROP),
            modal_hash(3, 0.2, 1e-8, medium=Layering((Layer(2), Layer(5, density=2.0, stiffness=4.0,
                                                                          damping_ratio=0.2 * math.sqrt(2.0))),
                                                     base="rigid"))}
    assert len(keys) == 3
    back = load_modal_fit(save_modal_fit(fit3, tmp_path / "m.nc"))
    assert back.medium == PROP and back.info["hash"] == fit3.info["hash"]
    np.testing.assert_array_equal(back.vectors, fit3.vectors)
    # the convolution takes the layered M_F⁻¹: its correction Σ v_q v_qᵀ − M_F⁻¹ is rounding only (O(n u), as
    # in test_sum_rule_and_passivity)
    bound = back.n_poles / 2 * np.finfo(float).eps
    assert np.abs(back.convolution().correction).max() < bound * inverse_far_mass(3, PROP).max()


LINEAR = {"medium": {"base": "rigid", "layers": [{"rows": 2},
                                                 {"rows": 4, "density": 4000.0, "youngs_modulus": 80e6,
                                                  "damping_ratio": 0.2 * math.sqrt(2.0)}]},
          "lattice": {"N": 3}, "nonlinearity": {"enabled": False, "geometry": "linear"},
          "load": {"amplitude": 1e5, "frequency": 0.5}, "time": {"end": 45.0, "output_interval": 0.1},
          "boundary": {"kernel": "recursive"}, "output": {"receivers": [[0, 0], [3, 1]]}}


def test_linear_recursive_run_against_the_inverse_laplace_reference(tmp_path):
    # The whole chain with the modal far field: the PROP medium in a case file (SI: 2000 then 4000 kg/m³,
    # 20 then 80 MPa), the fit from the far-field store, ModalConvolution in the boundary equation, IDA —
    # against the inverse Laplace transform of the layered Green's function times the load. The base's
    # reflections return within t ≈ 17; the window holds two. Measured 2e-6 (IDA's rtol 1e-8); target 1e-5.
    from hexbem.case import from_dict
    from hexbem.halfplane import time_response_for_case
    from hexbem.metrics import relative_l2
    from hexbem.simulation import simulate

    case = from_dict(LINEAR, directory=tmp_path)
    assert case.layering == PROP
    ds, hist = simulate(case)
    assert hist.complete
    ref = time_response_for_case(case)
    assert relative_l2(ds.receiver_displacement.values[1:], ref.values) <= 1e-5
    assert ds.attrs["energy_balance_residual"] < 1e-6
