"""hexbem.bandeig: eigenvalues and first eigenvector rows of banded matrices against dense LAPACK.

The reference is ``numpy.linalg.eigh`` of the dense matrix (an independent algorithm: Householder
tridiagonalisation of the full matrix, D&C). Individual eigenvectors are defined only up to sign (and, for
repeated eigenvalues, up to a rotation in the eigenspace), so the comparison is on what a quadrature uses:
the eigenvalues and Σ_i u_i u_iᵀ f(θ_i) for several f (the resolvent at points off the spectrum and the
identity). Tolerance 1e-12 of the largest entry: both algorithms are backward stable, the differences are
rounding times a modest n (measured 1e-14 for n ≤ 7081).
"""


import numpy as np
import pytest

from hexbem import bandeig, modal


def _banded(n, b, rng, deflate_every=0):
    A = rng.standard_normal((n, n))
    A = A + A.T
    A[np.abs(np.subtract.outer(np.arange(n), np.arange(n))) > b] = 0.0
    if deflate_every:                       # zero band entries: the reduction meets exact zeros
        for j in range(0, n, deflate_every):
            A[j + 1:j + b + 1, j] = A[j, j + 1:j + b + 1] = 0.0
    return A


def _quadrature_agree(theta, U, A, m):
    w, Y = np.linalg.eigh(A)
    assert np.abs(theta - w).max() <= 1e-12 * np.abs(w).max()
    U0 = Y[:m]
    scale = np.abs(w).max()
    for z in (1j * scale, -2 * scale, scale * (0.3 + 0.2j)):
        R, R0 = (U / (theta - z)) @ U.T, (U0 / (w - z)) @ U0.T
        assert np.abs(R - R0).max() <= 1e-12 * np.abs(R0).max()
    assert np.abs(U @ U.T - np.eye(m)).max() <= 1e-12


@pytest.mark.parametrize("n, b, m", [(1, 0, 1), (2, 1, 2), (5, 4, 2), (40, 1, 3), (60, 5, 5), (120, 12, 12),
                                     (97, 7, 1)])
def test_random_banded_against_dense(n, b, m):
    rng = np.random.default_rng(n * 100 + b)
    A = _banded(n, b, rng)
    theta, U = bandeig.first_rows_eigh(bandeig.band_storage(A, b), m)
    _quadrature_agree(theta, U, A, m)


def test_exact_zeros_and_repeated_eigenvalues():
    rng = np.random.default_rng(3)
    A = _banded(80, 6, rng, deflate_every=9)
    theta, U = bandeig.first_rows_eigh(bandeig.band_storage(A, 6), 6)
    _quadrature_agree(theta, U, A, 6)
    # A direct sum of two equal blocks: every eigenvalue double; the first rows see only the first copy.
    B = _banded(20, 3, rng)
    D = np.zeros((40, 40))
    D[:20, :20] = D[20:, 20:] = B
    theta, U = bandeig.first_rows_eigh(bandeig.band_storage(D, 3), 3)
    _quadrature_agree(theta, U, D, 3)


def test_block_band_storage_and_the_lanczos_jacobi_matrix():
    """The block Jacobi matrix of the half-plane's recurrence (N = 2, 12 blocks) as the fit uses it."""
    c = modal.lanczos_coefficients(2, 12)[0]
    sizes = np.cumsum([0] + [d.shape[0] for d in c.diag])
    T = np.zeros((sizes[-1], sizes[-1]))
    for j, d in enumerate(c.diag):
        T[sizes[j]:sizes[j + 1], sizes[j]:sizes[j + 1]] = d
    for j, s in enumerate(c.sub):
        T[sizes[j + 1]:sizes[j + 2], sizes[j]:sizes[j + 1]] = s
        T[sizes[j]:sizes[j + 1], sizes[j + 1]:sizes[j + 2]] = s.T
    a, b = bandeig.block_band_storage(c.diag, c.sub)
    assert b == c.diag[0].shape[0]                     # B_j upper triangular: the band is one block wide
    assert np.array_equal(a, bandeig.band_storage(T, b))
    m = c.diag[0].shape[0]
    theta, U = bandeig.first_rows_eigh(a, m)
    _quadrature_agree(theta, U, T, m)


def test_bad_storage_is_refused():
    with pytest.raises(ValueError, match=r"shape \(n, b \+ 1\)"):
        bandeig.tridiagonalize(np.zeros((5, 3)), 3, 1)
    with pytest.raises(ValueError, match="tracked rows"):
        bandeig.tridiagonalize(np.zeros((5, 4)), 3, 6)


def _tridiagonal_cases():
    rng = np.random.default_rng(7)
    n = 200
    yield "random", rng.standard_normal(n), rng.standard_normal(n - 1)
    # graded over 30 decades (QL's convergence test is relative to the neighbouring diagonal)
    g = 10.0 ** np.linspace(0, -30, n)
    yield "graded", g * rng.standard_normal(n), np.sqrt(g[:-1] * g[1:]) * rng.standard_normal(n - 1)
    # exact zeros: the matrix splits into independent blocks
    e = rng.standard_normal(n - 1)
    e[::17] = 0.0
    yield "split", rng.standard_normal(n), e
    # Wilkinson's W21+: pairs of eigenvalues equal to ~1e-14 and more
    yield "wilkinson", np.abs(np.arange(-10, 11)).astype(float), np.ones(20)
    yield "constant", np.full(50, 2.0), np.full(49, -1.0)          # the discrete Laplacian: known spectrum
    yield "order 2", np.array([1.0, 3.0]), np.array([0.5])


@pytest.mark.parametrize("name, d, e", list(_tridiagonal_cases()), ids=lambda v: v if isinstance(v, str) else "")
def test_implicit_ql_first_rows_against_dense(name, d, e):
    """QL with tracked rows against numpy's dense eigh of the tridiagonal (Householder + D&C): eigenvalues
    to 1e-13 of the spectral radius, and the quadrature Σ u_i u_iᵀ f(θ_i) of a dense H (n × 3) to 1e-12 of
    its largest entry (rounding times a modest n: both are backward stable)."""
    n = d.size
    T = np.diag(d) + np.diag(e, -1) + np.diag(e, 1)
    rng = np.random.default_rng(n)
    H, _ = np.linalg.qr(rng.standard_normal((n, min(3, n))))
    d0, e0, H0 = d.copy(), e.copy(), H.copy()
    theta, U = bandeig.tridiagonal_first_rows(d, e, H)
    assert np.array_equal(d, d0) and np.array_equal(e, e0) and np.array_equal(H, H0)     # inputs kept
    w, Z = np.linalg.eigh(T)
    scale = max(np.abs(w).max(), np.abs(e).max(initial=0.0))
    assert np.all(np.diff(theta) >= 0)
    assert np.abs(theta - w).max() <= 1e-13 * scale
    U0 = H.T @ Z
    for z in (1j * scale, -2 * scale - 1, scale * (0.3 + 0.2j)):
        R, R0 = (U / (theta - z)) @ U.T, (U0 / (w - z)) @ U0.T
        assert np.abs(R - R0).max() <= 1e-12 * np.abs(R0).max()
    assert np.abs(U @ U.T - np.eye(H.shape[1])).max() <= 1e-13
    if name == "constant":                    # 2 − 2 cos(jπ/(n + 1)), first-row weights 2/(n+1) sin²(jπ/(n+1))
        j = np.arange(1, n + 1)
        assert np.abs(theta - (2 - 2 * np.cos(j * np.pi / (n + 1)))).max() <= 1e-13
        theta1, U1 = bandeig.tridiagonal_first_rows(d, e, np.eye(n)[:, :1])
        assert np.abs(U1[0] ** 2 - 2 / (n + 1) * np.sin(j * np.pi / (n + 1)) ** 2).max() <= 1e-14


def test_implicit_ql_refuses_bad_shapes_and_reports_non_convergence(monkeypatch):
    with pytest.raises(ValueError, match=r"expected e of shape \(4,\)"):
        bandeig.tridiagonal_first_rows(np.ones(5), np.ones(5), np.eye(5))
    monkeypatch.setattr(bandeig, "QL_MAX_SWEEPS", 0)
    with pytest.raises(RuntimeError, match="did not converge within 0 sweeps"):
        bandeig.tridiagonal_first_rows(np.ones(5), np.ones(4), np.eye(5))
