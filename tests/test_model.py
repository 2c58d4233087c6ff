"""The lattice DAE: analytic Jacobian against finite differences, and the linear limit against assembly."""

import numpy as np
import pytest
import scipy.sparse as sp

from hexbem import assembly, model, rheology as rh
from hexbem.lattice import build_lattice
from hexbem.loads import Pulse
from hexbem.model import LatticeDAE, element_constants


def _dae(geometric, nonlinear=True, lock="rigid"):
    lat = build_lattice(4, sigma=0.1, seed=1)
    K_e, C_e = element_constants(lat, 0.2)
    nl = ~lat.touches_gamma if nonlinear else np.zeros(lat.n_bonds, bool)
    params = rh.ElementParams.from_rest_lengths(lat.rest_length[nl], K_e[nl], C_e[nl], C_e[nl],
                                                0.01 * lat.factor[nl], 5 * K_e[nl], lock=lock)
    free = np.flatnonzero(~lat.on_gamma)
    dae = LatticeDAE(lat.position, lat.bonds, lat.mass, free, K_e, C_e, nl, params,
                     np.full(lat.n_bonds, geometric), lat.index(0, 0), np.array([0, 1.0]), Pulse(0.01))
    return lat, dae


def _point(dae, rng, v_scale):
    """A random (y, ẏ, modes): u, ε_B, λ and ẏ of size 0.05, velocities v of size v_scale, a mix of stick,
    slip and lock, and lock lengths d_lock within 0.01 of the current lengths (so the drift term acts)."""
    F2, B = 2 * dae.n_free, dae.n_nonlinear
    y = 0.05 * rng.standard_normal(dae.size)
    y[F2:2 * F2] *= v_scale / 0.05
    yp = 0.05 * rng.standard_normal(dae.size)
    state = rng.integers(0, 3, B).astype(np.int8)
    state[:3] = rh.LOCK                                # at least a few locked elements
    sigma = np.where(state == rh.SLIP, rng.choice([-1, 1], B), 0).astype(np.int8)
    d = dae.element_kinematics(y)[3]
    modes = rh.Modes(state, sigma, d + 0.01 * rng.standard_normal(B))
    return y, yp, modes


def _fd_jacobian(dae, t, y, yp, cj, modes, h=1e-6):
    """Central differences of the residual along (δy, c_j δy), column by column."""
    fd = np.empty((dae.size, dae.size))
    for k in range(dae.size):
        dy = np.zeros(dae.size)
        dy[k] = h
        fd[:, k] = (dae.residual(t, y + dy, yp + cj * dy, modes)
                    - dae.residual(t, y - dy, yp - cj * dy, modes)) / (2 * h)
    return fd


def _check_fill(dae, t, y, yp, cj, modes, J):
    # The CSC fill used by IDA places every entry where the sparse matrix has it.
    pat = dae.sparsity()
    out = np.zeros(pat.nnz)
    dae.jacobian_values(t, y, yp, cj, modes, out)
    filled = sp.csc_matrix((out, pat.indices, pat.indptr), shape=pat.shape).toarray()
    assert np.abs(filled - J).max() < 1e-14 * np.abs(J).max()


# Central differences err by O(h²·|F'''|) + O(eps·|F|/h) ≈ 1e-10 here; 1e-8 of max|J| leaves room.
FD_TOL = 1e-8


@pytest.mark.parametrize("geometric", [False, True])
@pytest.mark.parametrize("lock", rh.LOCK_RULES)
def test_jacobian_against_central_differences(geometric, lock):
    """The full Jacobian, including the λ block, in a mix of stick, slip and lock.

    Rigid lock: the λ rows of locked elements are μ (ë + 2a ė + a² (d − d_lock)), with ë = n·Δv̇ + the
    curvature term Δvᵀ(I − n nᵀ)Δv / d; they carry c_j through v̇, and the momentum rows carry λ. The
    Jacobian leaves out the curvature term's derivative with respect to u, which is second order in the
    velocities (∼ μ |Δv|² / d²), so the check uses velocities of 1e-5: the omission is then ∼ 1e-10 · μ,
    far below FD_TOL · max|J| (measured max|J − FD| / max|J| = 1e-11 … 9e-11 in all four cases; at
    velocities 0.05 the rigid geometric case would differ by 2e-3, see
    test_rigid_lock_jacobian_omits_only_the_curvature_term). Spring lock: λ = 0 rows and the lock
    spring K_l in the force; exact at any velocity, so it is checked at velocities 0.05.
    """
    lat, dae = _dae(geometric, lock=lock)
    rng = np.random.default_rng(0)
    y, yp, modes = _point(dae, rng, v_scale=1e-5 if lock == "rigid" else 0.05)
    cj = 3.7
    J = dae.jacobian(0.3, y, yp, cj, modes).toarray()
    fd = _fd_jacobian(dae, 0.3, y, yp, cj, modes)
    assert np.abs(J - fd).max() < FD_TOL * np.abs(J).max()
    _check_fill(dae, 0.3, y, yp, cj, modes, J)
    # the λ block is exercised: locked rows depend on v̇ (c_j) and the contact forces act on the particles
    F2, B = 2 * dae.n_free, dae.n_nonlinear
    oL = 2 * F2 + B
    locked = np.flatnonzero(modes.state == rh.LOCK)
    rows_l, cols_l = oL + locked, oL + locked
    if lock == "rigid":
        assert np.abs(J[np.ix_(rows_l, np.arange(F2, 2 * F2))]).max() > cj * 0.01
        assert np.abs(J[F2:2 * F2][:, cols_l]).max() > 0.5            # ± n on the momentum rows
        np.testing.assert_array_equal(J[rows_l, cols_l], 0.0)          # λ has no row of its own in lock
    else:
        np.testing.assert_array_equal(J[oL:, oL:], np.eye(B))           # λ = 0 rows
        np.testing.assert_array_equal(J[:oL, oL:], 0.0)                 # λ acts on nothing
    free = np.flatnonzero(modes.state != rh.LOCK) if lock == "rigid" else np.arange(B)
    np.testing.assert_array_equal(J[oL + free, oL + free], 1.0)


def test_rigid_lock_jacobian_omits_only_the_curvature_term():
    """At finite velocities the analytic Jacobian differs from finite differences only in the λ rows of the
    rigidly locked elements and the u columns (the left-out derivative of the curvature term), by an amount
    quadratic in the velocities; with linear geometry (no curvature term) it is exact at any velocity."""
    _, dae = _dae(True, lock="rigid")
    F2, B = 2 * dae.n_free, dae.n_nonlinear
    oL = 2 * F2 + B
    errs = []
    for v_scale in (0.02, 0.04):
        y, yp, modes = _point(dae, np.random.default_rng(1), v_scale)
        J = dae.jacobian(0.3, y, yp, 3.7, modes).toarray()
        diff = np.abs(J - _fd_jacobian(dae, 0.3, y, yp, 3.7, modes))
        locked = oL + np.flatnonzero(modes.state == rh.LOCK)
        block = diff[np.ix_(locked, np.arange(F2))]
        rest = diff.copy()
        rest[np.ix_(locked, np.arange(F2))] = 0.0
        assert rest.max() < FD_TOL * np.abs(J).max()
        assert block.max() > 100 * FD_TOL * np.abs(J).max()          # really left out, not a rounding effect
        errs.append(block.max())
    # the same random directions scaled by 2: the omission grows by 4 (second order in the velocities)
    assert errs[1] / errs[0] == pytest.approx(4.0, rel=0.05)
    _, dae = _dae(False, lock="rigid")
    y, yp, modes = _point(dae, np.random.default_rng(1), 0.05)
    J = dae.jacobian(0.3, y, yp, 3.7, modes).toarray()
    assert np.abs(J - _fd_jacobian(dae, 0.3, y, yp, 3.7, modes)).max() < FD_TOL * np.abs(J).max()


@pytest.mark.parametrize("geometric", [False, True])
@pytest.mark.parametrize("lock", rh.LOCK_RULES)
def test_consistent_satisfies_the_residual(geometric, lock):
    """consistent(t, y, modes) returns (y, ẏ) with the contact forces λ in y: the residual vanishes, λ = 0
    outside a rigid lock, and u, v, ε_B are those given."""
    _, dae = _dae(geometric, lock=lock)
    y, _, modes = _point(dae, np.random.default_rng(2), 0.05)
    y_c, yp_c = dae.consistent(0.3, y, modes)
    B = dae.n_nonlinear
    np.testing.assert_array_equal(y_c[:-B], y[:-B])
    r = dae.residual(0.3, y_c, yp_c, modes)
    assert np.abs(r).max() < 1e-12 * max(1.0, np.abs(yp_c).max())
    lam = dae.contact_force(y_c)
    held = (modes.state == rh.LOCK) if lock == "rigid" else np.zeros(B, bool)
    np.testing.assert_array_equal(lam[~held], 0.0)
    if lock == "rigid":
        assert np.all(lam[held] != 0.0)


@pytest.mark.parametrize("geometric", [False, True])
def test_impact_is_an_inelastic_collision(geometric):
    """impact(y, modes): after it no rigidly locked element approaches (ė⁺ ≥ 0); those that keep their
    lock end at ė⁺ = 0 and those released separate; only velocities change; the energy lost is the kinetic
    energy lost, > 0 here. Spring locks have no impact."""
    _, dae = _dae(geometric, lock="rigid")
    y, yp, modes = _point(dae, np.random.default_rng(3), 0.05)
    F2 = 2 * dae.n_free
    locked = np.flatnonzero(modes.state == rh.LOCK)
    ed0 = dae.element_kinematics(y)[1]
    assert ed0[locked].min() < -0.05                    # some locked elements approach fast
    y1, lost, released = dae.impact(y, modes)
    ed1 = dae.element_kinematics(y1)[1]
    scale = np.abs(ed0[locked]).max()
    assert ed1[locked].min() > -1e-12 * scale
    assert set(released) <= set(locked) and np.all(ed1[released] > 0)
    kept = np.setdiff1d(locked, released)
    assert kept.size and np.abs(ed1[kept]).max() <= model.IMPACT_SEPARATION_TOLERANCE * scale
    np.testing.assert_array_equal(np.delete(y1, np.s_[F2:2 * F2]), np.delete(y, np.s_[F2:2 * F2]))
    K0, K1 = dae.energy(y, modes)[0], dae.energy(y1, modes)[0]
    assert lost > 0 and lost == pytest.approx(K0 - K1, rel=1e-12)
    _, dae = _dae(geometric, lock="spring")
    y3, lost3, released3 = dae.impact(y, modes)
    np.testing.assert_array_equal(y3, y)
    assert lost3 == 0.0 and released3.size == 0


def test_linear_limit_is_the_assembled_lattice():
    # With frozen geometry and no BKV elements, ∂f_int/∂u and ∂f_int/∂v are the triangle-rule K and 2ζK.
    lat, dae = _dae(False, nonlinear=False)
    M, C, K = assembly.lattice_matrices(lat, 0.2)
    assert dae.size == 4 * dae.n_free                  # no ε_B or λ block
    z = np.zeros(dae.size)
    J = dae.jacobian(0.0, z, z, 0.0, rh.Modes.initial(dae.params)).toarray()
    fd = (2 * dae.free[:, None] + np.arange(2)).ravel()
    F2 = 2 * dae.n_free
    np.testing.assert_allclose(J[F2:2 * F2, :F2], K.toarray()[np.ix_(fd, fd)], atol=1e-15)
    np.testing.assert_allclose(J[F2:2 * F2, F2:2 * F2], C.toarray()[np.ix_(fd, fd)], atol=1e-15)


def test_rigid_rotation_is_force_free():
    # Exact kinematics: a small rigid rotation of the whole lattice stretches no element.
    lat, dae = _dae(True, nonlinear=False)
    th = 1e-3
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    u_all = lat.position @ R.T - lat.position
    n, d, e, edot, _ = dae.kinematics(u_all, np.zeros_like(u_all))
    assert np.abs(e).max() < 1e-15


class _NoHistory:
    """A far field with no history (H = 0): the residual's interface force g does not depend on it."""

    stabilization = 0.0

    def __init__(self, n):
        self.n = n

    def split(self, t):
        return np.zeros(self.n), np.zeros((self.n, self.n))


@pytest.mark.parametrize("nonlinear_on_gamma", [False, True])
def test_interface_force_from_the_elements_on_gamma(nonlinear_on_gamma):
    # interface_force evaluates only the elements with an end on Γ when they are all linear (else all of
    # them); both must give the g that the residual forms from the whole lattice's internal force.
    from hexbem.farfield import FarFieldInterface

    lat = build_lattice(4, sigma=0.1, seed=1)
    K_e, C_e = element_constants(lat, 0.2)
    nl = np.ones(lat.n_bonds, bool) if nonlinear_on_gamma else ~lat.touches_gamma
    params = rh.ElementParams.from_rest_lengths(lat.rest_length[nl], K_e[nl], C_e[nl], C_e[nl],
                                                0.01 * lat.factor[nl], 5 * K_e[nl])
    boundary = FarFieldInterface(gamma=lat.gamma, rows=lat.gamma, far_mass=lat.far_mass_gamma,
                                 history=_NoHistory(2 * len(lat.gamma)))
    dae = LatticeDAE(lat.position, lat.bonds, lat.mass, np.arange(lat.n_particles), K_e, C_e, nl, params,
                     nl.copy(), lat.index(0, 0), np.array([0, 1.0]), Pulse(0.01), boundary=boundary)
    assert (dae._interface_elements() is None) == nonlinear_on_gamma
    rng = np.random.default_rng(4)
    for _ in range(3):
        y, yp, modes = _point(dae, rng, 1.0)
        _, g = dae.residual_and_interface(0.3, y, yp, modes)
        assert np.abs(dae.interface_force(0.3, y, yp, modes) - g).max() <= 1e-14 * np.abs(g).max()
