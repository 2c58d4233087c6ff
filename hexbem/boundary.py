"""The interface Γ and the far field's Laplace-domain stiffness χ(s) and compliance β(s) on it.

See :func:`hexbem.geometry.interface` for the canonical order (hexbem.conventions §2):
every matrix here is (2(3N+1), 2(3N+1)) with dofs interleaved [x0, z0, x1, z1, …].
Everything is dimensionless (hexbem.conventions §1); ζ is the damping ratio.

Method (Eqs. 3–8 with the triangle rule of hexbem.conventions §3)
---------------------------------------------------------
For unit loads P at the Γ particles of the *whole* half-plane, u = g_u P with
g_u from :mod:`hexbem.greens`. The far-field reaction on Γ is the far-field
triangles' dynamic stiffness acting on u, (Z_F u)_Γ. Since the half-plane is
near field plus far field, Z_F = Z_H − Z_N, and Z_H u = P, so

    g_R = I − Z_N[Γ, near] g_u[near, Γ],        Z_N = K0_N − w M_N,

with Z_N assembled by :func:`hexbem.assembly.lattice_matrices` from the regular
near field :func:`hexbem.lattice.build_lattice`. Then (Eq. 7 with g's indexed
[receiver, source]) χ = g_R g_u⁻¹ and β = χ⁻¹ = g_u g_R⁻¹. Equivalently
χ = g_u⁻¹ − S_N, S_N the near field's Schur complement onto Γ: χ is the
Schur complement of the far-field triangles onto Γ.

All of it is computed for the undamped lattice at w = −s²/(1 + 2ζs)
(correspondence principle, hexbem.conventions §4): g_R(s) = R0(w),
χ(s) = (1 + 2ζs) χ0(w), β(s) = β0(w)/(1 + 2ζs). The ``*0`` functions take w
directly so that a kernel code can cache them per node and reuse them for any ζ.

Analytic region. χ, β are analytic in s off the two spectral arcs
s = −ζw ± i√(w − ζ²w²), w ∈ [0, 2] (:func:`hexbem.greens.spectral_arc`),
except for a few poles just beyond the arcs' ends: the far field with its
cavity has eigenvalues of Γ-localised modes at real w slightly above the band
(N = 8: w ≈ 2.00079, 2.022452, 2.022453, i.e. s ≈ −0.4045 ± 1.3634i for
ζ = 0.2). They are returned on that principal branch for any s off the arcs
extended to w = 2.05 (:data:`hexbem.greens.W_MAX_INTERFACE`), Re s < 0
included; s on them (or s = 0) raises ``ValueError``. The cost grows as s
approaches the arcs, i.e. only near s = 0 for Re s ≥ 0 and ζ > 0.

>>> beta = compliance(1.0, 2)
>>> beta.shape
(14, 14)
>>> bool(np.abs(beta - beta.T).max() < 1e-12 * np.abs(beta).max())
True
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import geometry as geo
from . import greens as gr
from .assembly import lattice_matrices, mass_matrix, stiffness_matrix
from .geometry import interface
from .lattice import build_lattice

__all__ = [
    "interface", "far_field_masses", "InterfaceSolution", "interface_solution",
    "interface_greens", "reaction_greens", "stiffness", "compliance", "layered_interface_solution",
    "stiffness0", "compliance0", "far_field_matrices",
]


@lru_cache(maxsize=64)
def _setup(N: int, layering=None):
    """Per-N constant data: the regular near field, index maps for gathering g_u, and Z_N's Γ rows.

    ``K_GR``/``M_GR`` are lists with one entry per layer of a :class:`~hexbem.layers.Layering` (the
    near-field triangles of that layer's bands, by the triangle rule); one entry for the half-plane.
    """
    lat = build_lattice(N)
    gdofs = np.ravel(np.stack([2 * lat.gamma, 2 * lat.gamma + 1], axis=1))
    if layering is None:
        M, _, K = lattice_matrices(lat, 0.0)
        parts_K, parts_M = [K], [M]
    else:
        layering.check_row(N, "the near field's bottom row (Γ)")
        of = layering.triangle_layer(lat.mn, lat.triangles)
        parts_K = [stiffness_matrix(lat.position, lat.triangles[of == k], n_particles=lat.n_particles)
                   for k in range(len(layering.layers))]
        parts_M = [mass_matrix(lat.triangles[of == k], lat.n_particles) for k in range(len(layering.layers))]
    K_G = [K[gdofs].tocsc() for K in parts_K]
    M_G = [M[gdofs].tocsc() for M in parts_M]
    # Near-field particles coupled to Γ by Z_N (Γ itself and the next layer in).
    cols = np.unique(np.concatenate([A.nonzero()[1] for A in K_G + M_G]))
    parts = np.unique(cols // 2)
    # Γ particles first in canonical order, then the others: g_u[Γ, Γ] is the leading block.
    others = np.setdiff1d(parts, lat.gamma)
    recv = np.concatenate([lat.gamma, others])
    rdofs = np.ravel(np.stack([2 * recv, 2 * recv + 1], axis=1))
    K_GR = [A[:, rdofs].toarray() for A in K_G]
    M_GR = [A[:, rdofs].toarray() for A in M_G]
    mn = lat.mn
    p = (mn[:, 0] - mn[:, 1]) // 2
    n = mn[:, 1]
    src = lat.gamma
    dp = p[recv][:, None] - p[src][None, :]
    dps = np.arange(dp.min(), dp.max() + 1)
    return dict(lattice=lat, recv=recv, rrow=n[recv], srow=n[src], dpk=dp - dps[0], dps=dps,
                K_GR=K_GR, M_GR=M_GR, J=len(src))


def _check_N(N) -> int:
    return geo._check_dimension(N)


def far_field_masses(N: int, medium=None) -> np.ndarray:
    """Far-field masses M_F of the Γ particles, canonical order: 1/3 at (±2N, 0), 2/3 at the corners, 1/2 elsewhere.

    s²β(s) → diag(M_F)⁻¹ (per dof) as s → ∞ (hexbem.conventions §4). For a layered ``medium``
    (:class:`hexbem.layers.Layering`) each far-field triangle weighs its layer's density ratio.

    >>> far_field_masses(2).round(4).tolist()
    [0.3333, 0.5, 0.6667, 0.5, 0.6667, 0.5, 0.3333]
    """
    if medium is not None:
        from .farfield import layered_far_field_patch

        m, n = layered_far_field_patch(_check_N(N), N + 2, medium)[2:]
        return m[:n:2].copy()
    return build_lattice(_check_N(N)).far_mass_gamma


def inverse_far_mass(N: int, medium=None) -> np.ndarray:
    """M_F⁻¹ per Γ dof (1/far-field mass, interleaved x, z; of a layered ``medium`` its layers' far-field masses):
    β̇(0) = diag of it (hexbem.conventions §4), the total mass of the far field's spectral measure.

    >>> inverse_far_mass(1).round(12).tolist()
    [3.0, 3.0, 1.5, 1.5, 1.5, 1.5, 3.0, 3.0]
    """
    return np.repeat(1.0 / far_field_masses(N, medium), 2)


@dataclass
class InterfaceSolution:
    """Undamped Γ quantities at one w: g_u0 = G0(w) on Γ, g_R0 = R0(w), χ0, β0, and the quadrature used."""

    w: complex
    N: int
    g_u: np.ndarray
    g_R: np.ndarray
    chi: np.ndarray
    beta: np.ndarray
    points: int
    error: float


def _gamma_quantities(table: gr.FourierTable, setup, w, coef=None):
    """g_u0[Γ, Γ] and g_R0 from one Fourier table, with Z_N = Σ_k a_k K_k − m_k M_k over the layers of
    ``coef`` (:class:`hexbem.layers.BandCoefficients`), or K − wM for the half-plane (``coef`` None)."""
    J = setup["J"]
    # values[n_r, c(n_s), dp] with source column index = row (all rows are sources, in order).
    G = table.values[setup["rrow"][:, None], setup["srow"][None, :], setup["dpk"]]    # (R, J, 2, 2)
    R = G.shape[0]
    G = G.transpose(0, 2, 1, 3).reshape(2 * R, 2 * J)
    a, m = ((1.0,), (w,)) if coef is None else (coef.a, coef.m)
    Z = sum(ak * K - mk * M for ak, mk, K, M in zip(a, m, setup["K_GR"], setup["M_GR"]))
    g_u = G[: 2 * J]
    g_R = np.eye(2 * J) - Z @ G
    return g_u, g_R


def interface_solution(w, N: int, tol: float = 1e-12, target: str = "beta") -> InterfaceSolution:
    """g_u0, g_R0, χ0 = g_R0 g_u0⁻¹ and β0 = g_u0 g_R0⁻¹ of the undamped lattice at frequency squared w (scalar).

    The trapezoid rule over θ is refined until ``target`` ("beta", "chi", "g_u"
    or "g_R") changes by ≤ tol relative to its largest entry between two levels.

    >>> sol = interface_solution(-1.0, 1)
    >>> sol.beta.shape, bool(sol.error < 1e-12)
    ((8, 8), True)
    """
    N, tol = _check_N(N), gr.check_tol(tol)
    w = complex(w)
    _check_target(target)
    # χ0, g_u0 and g_R0 are singular only on the band; β0 also at the Γ-localised modes just above it.
    gr.check_frequency_squared(w, w_max=gr.W_MAX_INTERFACE if target == "beta" else gr.W_MAX)
    setup = _setup(N)
    return _solve(gr.TrapezoidLevels(w, N, range(N + 1), setup["dps"]), setup, w, None, 1.0, N, tol, target)


def layered_interface_solution(s, N: int, layering, tol: float = 1e-12, target: str = "beta") -> InterfaceSolution:
    """g_u, g_R, χ and β of a layered medium (:class:`hexbem.layers.Layering`) at one s with Re s > 0.

    Unlike :func:`interface_solution` these are the damped quantities at s (``w`` of the result holds s):
    on the medium's "w" path the table is the undamped one at w and g_u is divided by 1 + 2ζ′s, on its
    "s" path everything is computed at s (:meth:`~hexbem.layers.Layering.coefficients`). The near field's
    Z_N takes each near-field triangle's layer, so near field plus far field is the layered medium.

    >>> from hexbem.layers import Layer, Layering
    >>> sol = layered_interface_solution(0.5, 1, Layering((Layer(4),), base="rigid"))
    >>> sol.beta.shape, bool(sol.error < 1e-12)
    ((8, 8), True)
    """
    N, tol = _check_N(N), gr.check_tol(tol)
    _check_target(target)
    setup = _setup(N, layering)
    coef = layering.coefficients(s)
    levels = gr.layered_levels(s, layering, coef, N, range(N + 1), setup["dps"])
    return _solve(levels, setup, complex(s), coef, coef.factor, N, tol, target)


def _check_target(target):
    if target not in ("beta", "chi", "g_u", "g_R"):
        raise ValueError(f"target must be one of 'beta', 'chi', 'g_u', 'g_R', got {target!r}")


def _solve(levels, setup, w, coef, factor, N, tol, target) -> InterfaceSolution:
    """Refine ``levels`` until ``target`` converges; g_u is the table's values divided by ``factor``."""
    cache = {}

    def quantity(table):
        g_u, g_R = _gamma_quantities(table, setup, w, coef)
        g_u = g_u / factor
        chi = np.linalg.solve(g_u.T, g_R.T).T
        beta = np.linalg.solve(g_R.T, g_u.T).T
        cache[table.L] = (g_u, g_R, chi, beta)
        return {"beta": beta, "chi": chi, "g_u": g_u, "g_R": g_R}[target]

    _, table, err = gr.converge(levels, quantity, tol)
    g_u, g_R, chi, beta = cache[table.L]
    return InterfaceSolution(w, N, g_u, g_R, chi, beta, table.L, err)


def _map_w(w, N, tol, attr, target):
    w = np.asarray(w, dtype=complex)
    J2 = 2 * (3 * _check_N(N) + 1)
    out = np.empty(w.shape + (J2, J2), dtype=complex)
    for idx in np.ndindex(w.shape):
        out[idx] = getattr(interface_solution(w[idx], N, tol, target), attr)
    return out


def compliance0(w, N: int, tol: float = 1e-12) -> np.ndarray:
    """β0(w) of the undamped lattice, shape w.shape + (2(3N+1), 2(3N+1)); β(s) = β0(w)/(1 + 2ζs).

    A matrix Stieltjes function of w: real and symmetric for real w < 0.

    >>> b = compliance0(-2.0, 1)
    >>> bool(np.abs(b.imag).max() < 1e-14 and np.all(np.linalg.eigvalsh(b.real) > 0))
    True
    """
    return _map_w(w, N, tol, "beta", "beta")


def stiffness0(w, N: int, tol: float = 1e-12) -> np.ndarray:
    """χ0(w) of the undamped lattice (far-field Schur complement onto Γ at K0 − wM); χ(s) = (1 + 2ζs)χ0(w).

    >>> c = stiffness0(-2.0, 1)
    >>> bool(np.allclose(c @ compliance0(-2.0, 1), np.eye(8)))
    True
    """
    return _map_w(w, N, tol, "chi", "chi")


def _map_s(s, N, zeta, tol, attr, target, power, medium=None):
    layering, z = gr.check_medium(medium, zeta)
    s = np.asarray(s, dtype=complex)
    if layering is not None:
        J2 = 2 * (3 * _check_N(N) + 1)
        out = np.empty(s.shape + (J2, J2), dtype=complex)
        for idx in np.ndindex(s.shape):
            out[idx] = getattr(layered_interface_solution(s[idx], N, layering, tol, target), attr)
        return out
    w = gr.check_laplace_parameter(s, z, w_max=gr.W_MAX_INTERFACE if target == "beta" else gr.W_MAX)
    out = _map_w(w, N, tol, attr, target)
    return out * ((1.0 + 2.0 * z * s) ** power)[..., None, None]


def stiffness(s, N: int, zeta: float | None = None, tol: float = 1e-12, medium=None) -> np.ndarray:
    """Far-field dynamic stiffness χ(s) on Γ (Eq. 7): F = −χ u_Γ, shape s.shape + (2(3N+1), 2(3N+1)).

    ``medium=None``: the half-plane with damping ratio ``zeta`` (default 0.2), as (1 + 2ζs)χ0(w). A
    :class:`hexbem.layers.Layering` instead: the layered far field (Re s > 0, ``zeta`` left out), by
    :func:`layered_interface_solution`. The same holds for :func:`compliance`, :func:`reaction_greens` and
    :func:`interface_greens`.

    >>> chi = stiffness(np.array([1.0, 2.0 + 1.0j]), 1)
    >>> chi.shape
    (2, 8, 8)
    """
    return _map_s(s, N, zeta, tol, "chi", "chi", 1, medium)


def compliance(s, N: int, zeta: float | None = None, tol: float = 1e-12, medium=None) -> np.ndarray:
    """Far-field dynamic compliance β(s) = χ(s)⁻¹ on Γ (Eq. 8): u_Γ = −β F, same layout as :func:`stiffness`.

    s²β(s) → diag(M_F)⁻¹ as s → ∞ (see :func:`far_field_masses`).

    >>> b = compliance(20.0, 1)
    >>> (400 * np.diag(b).real).round(1).tolist()
    [2.9, 2.9, 1.5, 1.5, 1.5, 1.5, 2.9, 2.9]
    """
    return _map_s(s, N, zeta, tol, "beta", "beta", -1, medium)


def reaction_greens(s, N: int, zeta: float | None = None, tol: float = 1e-12, medium=None) -> np.ndarray:
    """Green's reactions g_R(s) on Γ (Eq. 4): far-field reaction at Γ dof i due to a unit load at Γ dof j.

    g_R(s) = R0(w) = I − Z_N[Γ, near] g_u0[near, Γ] (triangle rule); layout as :func:`stiffness`.

    >>> gR = reaction_greens(1.0, 1)
    >>> bool(np.allclose(gR, stiffness(1.0, 1) @ interface_greens(1.0, 1)))
    True
    """
    return _map_s(s, N, zeta, tol, "g_R", "g_R", 0, medium)


def interface_greens(s, N: int, zeta: float | None = None, tol: float = 1e-12, medium=None) -> np.ndarray:
    """Green's displacements g_u(s) between Γ particles (Eq. 3), [receiver dof, source dof]; layout as :func:`stiffness`.

    >>> g = interface_greens(1.0, 1)
    >>> bool(np.allclose(g, g.T))
    True
    """
    return _map_s(s, N, zeta, tol, "g_u", "g_u", -1, medium)


# ---------------------------------------------------------------------------------------------
# Far-field triangles near Γ (the triangle rule's Z_F rows; used to check g_R and the Appendix)
# ---------------------------------------------------------------------------------------------

def far_field_matrices(N: int, margin: int = 1):
    """Far-field triangles touching Γ, assembled by the triangle rule: ``(particles, K_F, M_F, gamma_rows)``.

    ``particles`` (P, 2) are Γ and the far-field particles of rows ≤ N + margin
    next to it; K_F, M_F (sparse, 2P × 2P, undamped: bond 1/3) are assembled
    from the triangles of the half-plane that touch Γ but are not near-field
    triangles, so their Γ rows are exactly the far field's rows of the Γ
    particles (far-field mass shares and bond halves); ``gamma_rows`` indexes Γ
    in ``particles``. The far-field reaction on Γ is (K_F − wM_F) u, so
    g_R = (K_F − wM_F)[Γ, :] g_u[:, Γ].

    >>> mn, K, M, rows = far_field_matrices(2)
    >>> (M.diagonal()[2 * rows] * 6).round().astype(int).tolist()
    [2, 3, 4, 3, 4, 3, 2]
    """
    N = _check_N(N)
    lo = [(m, n) for n in range(N + margin + 1) for m in range(-(2 * N + n + 2 * margin + 2),
                                                                 2 * N + n + 2 * margin + 3) if (m + n) % 2 == 0]
    mn = np.asarray(lo, dtype=np.int64)
    tri = geo.triangles_within(mn)
    gam = set(interface(N))
    in_near = geo.in_near_field(mn, N)
    on_g = np.array([tuple(p) in gam for p in mn.tolist()])
    keep = (~in_near[tri].all(axis=1)) & on_g[tri].any(axis=1)
    tri = tri[keep]
    used = np.unique(tri)
    remap = -np.ones(len(mn), dtype=np.int64)
    remap[used] = np.arange(len(used))
    mn, tri = mn[used], remap[tri]
    K = stiffness_matrix(geo.regular_position(mn), tri)
    M = mass_matrix(tri, len(mn))
    lookup = {tuple(p): i for i, p in enumerate(mn.tolist())}
    rows = np.asarray([lookup[p] for p in interface(N)], dtype=np.int64)
    return mn, K, M, rows
