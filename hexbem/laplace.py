"""Laplace-domain response of the linear BKV system (Section 4.3, Eq. 44) and of the plain half-plane.

Everything is dimensionless (hexbem.conventions §1); ζ is the damping ratio.

With no slip and no lock the near field is the linear Kelvin–Voigt lattice
(M s² + C s + K) ũ = F̃, assembled by the triangle rule
(:func:`hexbem.assembly.lattice_matrices`). Its Γ rows lack the far field; they
are closed by the boundary equation (44),

    ũ_Γ + β(s) (M s² + C s + K)[Γ, :] ũ = β(s) F̃_Γ,

i.e. ũ_Γ = −β(s) F with F = (Z_N ũ − F̃)_Γ the force the near field exerts on
the far field (Eq. 8). Multiplying by χ = β⁻¹ gives the equivalent form
(Z_N + χ(s) on the Γ block) ũ = F̃: the far field's dynamic stiffness simply
adds to the near field's, which is the triangle rule's statement that near
field plus far field is the half-plane (hexbem.conventions §3). The two forms have the
same solution wherever β is invertible; ``closure="eq44"`` (default, the
paper's) or ``"chi"`` selects one. On the regular lattice both reproduce the
half-plane Green's response :func:`halfplane_response` to rounding error
(Figs. 7–8).

>>> from hexbem.lattice import build_lattice
>>> from hexbem.loads import Pulse
>>> lat = build_lattice(2)
>>> pulse = Pulse(amplitude=1.0)
>>> u = bkv_response(0.5 + 0.5j, lat, (0, 0), (0.0, 1.0), pulse.laplace, [(0, 0), (1, 1)])
>>> v = halfplane_response(0.5 + 0.5j, (0, 0), (0.0, 1.0), pulse.laplace, [(0, 0), (1, 1)])
>>> bool(np.abs(u - v).max() < 1e-10 * np.abs(v).max())
True
"""

from __future__ import annotations

import numpy as np

from . import boundary as bd
from . import geometry as geo
from . import greens as gr
from .assembly import lattice_matrices

__all__ = ["bkv_response", "halfplane_response", "load_values"]


def load_values(s, load_transform) -> np.ndarray:
    """F̃(s) for ``load_transform``: None (unit impulse, F̃ = 1), a callable of s (e.g. ``Pulse.laplace``), or values.

    >>> load_values(np.array([1.0, 2.0]), None).tolist()
    [(1+0j), (1+0j)]
    """
    s = np.asarray(s, dtype=complex)
    if load_transform is None:
        return np.ones(s.shape, dtype=complex)
    if callable(load_transform):
        return np.broadcast_to(np.asarray(load_transform(s), dtype=complex), s.shape)
    vals = np.asarray(load_transform, dtype=complex)
    try:
        return np.broadcast_to(vals, s.shape)
    except ValueError:
        raise ValueError(f"load_transform values of shape {vals.shape} do not match s of shape {s.shape}") from None


def _direction(direction) -> np.ndarray:
    d = np.asarray(direction, dtype=float).reshape(-1)
    if d.shape != (2,) or not np.all(np.isfinite(d)):
        raise ValueError(f"load direction must be two finite numbers (x, z), got {direction!r}")
    return d


def halfplane_response(s, source, direction, load_transform, receivers, zeta: float | None = None,
                       tol: float = 1e-12, medium=None) -> np.ndarray:
    """Laplace-domain displacements of the half-plane at ``receivers`` for a load at ``source``.

    ũ(s) = g_u(s)[receiver, :, source] · direction · F̃(s), with the Green's
    displacements of :func:`hexbem.greens.displacement` (of a layered ``medium``
    if one is given; ζ then comes from it). Shape s.shape + (len(receivers), 2),
    components (x, z).

    >>> u = halfplane_response(1.0, (0, 0), (0.0, 1.0), None, [(0, 0)])
    >>> bool(u[0, 1].real > 0 and abs(u[0, 0]) < 1e-14)
    True
    """
    d = _direction(direction)
    s = np.asarray(s, dtype=complex)
    g = gr.displacement(s, source, receivers, zeta=zeta, tol=tol, medium=medium)
    return (g @ d) * load_values(s, load_transform)[..., None, None]


def bkv_response(s, lattice, load_particle, load_direction, load_transform, receivers, zeta: float = 0.2,
                 tol: float = 1e-12, closure: str = "eq44", medium=None) -> np.ndarray:
    """Laplace-domain displacements of the linear BKV near field with the boundary equation (44).

    Parameters
    ----------
    s : complex scalar or array (off the spectral arcs, see :mod:`hexbem.boundary`).
    lattice : :class:`hexbem.lattice.Lattice` (regular or perturbed, weak clusters allowed: it is linear).
    load_particle : (m, n) of the loaded particle (any near-field particle, Γ included).
    load_direction : (x, z) components of the load.
    load_transform : F̃(s): None (1), a callable such as ``Pulse.laplace``, or values broadcastable to s.
    receivers : near-field particles (m, n) whose displacement is returned.
    zeta : damping ratio of near and far field.
    tol : accuracy of β(s) (see :func:`hexbem.boundary.compliance`).
    closure : "eq44" (Γ rows ũ_Γ + β Z_N[Γ, :] ũ = β F̃_Γ) or "chi" (χ(s) added on the Γ block).
    medium : a layered far field (:class:`hexbem.layers.Layering`, Re s > 0; its top layer's damping ratio
        must be ``zeta``), or None for the half-plane. A near field across layer interfaces must carry its
        triangles' layers (:func:`hexbem.lattice.layered_near_field`).

    Returns shape s.shape + (len(receivers), 2).

    >>> from hexbem.lattice import build_lattice
    >>> lat = build_lattice(1)
    >>> a = bkv_response(1.0, lat, (0, 0), (0, 1), None, [(0, 0)])
    >>> b = bkv_response(1.0, lat, (0, 0), (0, 1), None, [(0, 0)], closure="chi")
    >>> bool(np.abs(a - b).max() < 1e-12 * np.abs(a).max())
    True
    """
    if closure not in ("eq44", "chi"):
        raise ValueError(f"closure must be 'eq44' or 'chi', got {closure!r}")
    z = gr.check_zeta(zeta)
    s = np.asarray(s, dtype=complex)
    if medium is None:
        gr.check_laplace_parameter(s, z, w_max=gr.W_MAX_INTERFACE)
        far = dict(zeta=z, tol=tol)
    else:
        gr.check_medium(medium, z)
        far = dict(tol=tol, medium=medium)
    d = _direction(load_direction)
    geo.check_particle(*load_particle, what="load particle")
    try:
        iload = lattice.index(*load_particle)
        irec = [lattice.index(*geo_p) for geo_p in [tuple(int(v) for v in p) for p in receivers]]
    except KeyError as err:
        raise ValueError(str(err.args[0])) from None
    M, C, K = lattice_matrices(lattice, z)
    M, C, K = M.toarray(), C.toarray(), K.toarray()
    ndof = M.shape[0]
    gdofs = np.ravel(np.stack([2 * lattice.gamma, 2 * lattice.gamma + 1], axis=1))
    F = load_values(s, load_transform)
    out = np.empty(s.shape + (len(irec), 2), dtype=complex)
    for idx in np.ndindex(s.shape):
        sk = s[idx]
        Z = sk * sk * M + sk * C + K
        f = np.zeros(ndof, dtype=complex)
        f[2 * iload:2 * iload + 2] = d * F[idx]
        if closure == "chi":
            A = Z.copy()
            A[np.ix_(gdofs, gdofs)] += bd.stiffness(sk, lattice.N, **far)
            rhs = f
        else:
            beta = bd.compliance(sk, lattice.N, **far)
            A = Z.copy()
            A[gdofs] = beta @ Z[gdofs]
            A[gdofs, gdofs] += 1.0
            rhs = f.copy()
            rhs[gdofs] = beta @ f[gdofs]
        u = np.linalg.solve(A, rhs)
        out[idx] = u.reshape(-1, 2)[irec]
    return out
