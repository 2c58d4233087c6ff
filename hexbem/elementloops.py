"""The lattice DAE's per-element loops, compiled: kinematics, nodal forces and the Jacobian's entries.

:class:`hexbem.model.LatticeDAE` states the equations; these loops evaluate its per-element parts over all
elements in one pass each (numba, cached on disk). They are plain functions of arrays: the bonds (E, 2), the
reference geometry, the particles' u and v (P, 2), the element forces. The Jacobian's entries are checked
against central differences of the residual in tests/test_model.py, the kinematics and forces against the
assembled linear lattice (the same file).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["element_kinematics", "nodal_forces", "jacobian_entries"]


@njit(cache=True)
def element_kinematics(bonds, rest, d0, n0, geometric, u, v):    # pragma: no cover (compiled)
    # Per element: the unit direction n, the length d, the elongation e, its rate ė = n·Δv, and Δv. Geometric
    # elements use the current length and direction; the others the reference direction n0 (e = n0·Δu, d =
    # d0 + e). One pass over the elements: the numpy form took ~0.4 ms at N = 24 (2 800 elements), most of
    # it in temporaries, and was called ~2.5 times per step.
    E = bonds.shape[0]
    n = np.empty((E, 2))
    d = np.empty(E)
    e = np.empty(E)
    edot = np.empty(E)
    dv = np.empty((E, 2))
    for k in range(E):
        a, b = bonds[k, 0], bonds[k, 1]
        dux, duz = u[b, 0] - u[a, 0], u[b, 1] - u[a, 1]
        dvx, dvz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1]
        if geometric[k]:
            cx, cz = rest[k, 0] + dux, rest[k, 1] + duz
            dc = np.sqrt(cx * cx + cz * cz)
            nx, nz = cx / dc, cz / dc
            e[k] = dc - d0[k]
            d[k] = dc
        else:
            nx, nz = n0[k, 0], n0[k, 1]
            el = nx * dux + nz * duz
            e[k] = el
            d[k] = d0[k] + el
        n[k, 0], n[k, 1] = nx, nz
        edot[k] = nx * dvx + nz * dvz
        dv[k, 0], dv[k, 1] = dvx, dvz
    return n, d, e, edot, dv


@njit(cache=True)
def nodal_forces(bonds, F, n, P):    # pragma: no cover (compiled)
    # −F n on each element's first end and +F n on its second, summed per particle (P, 2)
    out = np.zeros((P, 2))
    for k in range(bonds.shape[0]):
        a, b = bonds[k, 0], bonds[k, 1]
        fx, fz = F[k] * n[k, 0], F[k] * n[k, 1]
        out[b, 0] += fx
        out[b, 1] += fz
        out[a, 0] -= fx
        out[a, 1] -= fz
    return out


@njit(cache=True, inline="always")
def _transverse(nx, nz, x, z, d, geometric):    # pragma: no cover (compiled)
    # (I − n nᵀ) (x, z) / d for a geometric element, 0 for the others
    inv_d = 1.0 / d if geometric else 0.0
    p00, p01, p11 = 1.0 - nx * nx, -nx * nz, 1.0 - nz * nz
    return (p00 * x + p01 * z) * inv_d, (p01 * x + p11 * z) * inv_d


@njit(cache=True, inline="always")
def _emit(k, v, vp, slot, vals, vals_p):    # pragma: no cover (compiled)
    if slot.shape[0] == 0:
        vals[k], vals_p[k] = v, vp
    else:
        vals[slot[k]] += v
        vals_p[slot[k]] += vp


@njit(cache=True)
def jacobian_entries(bonds, dof, geometric, n, d, dv, Fe, Fed, F, nl_index, F_epsB, F_epsBd, F_lam,
                      dr_de, dr_dedot, dr_depsB, dr_depsBdot, held, mu, a_s, dvp_nl, mom2, gdof, mf, alpha,
                      rows, cols, slot, vals, vals_p):    # pragma: no cover (compiled; checked against
    # finite differences in tests/test_model.py)
    # The Jacobian's COO entries, in this order (the layout is fixed: the pattern is built from it once):
    #   1. momentum rows of end a from u of end b, per (element, a, b, p, q): s_a s_b G_pq with
    #      G = ∂(F n)/∂u_j = F_e n nᵀ + F_ė n (∂ė/∂u_j)ᵀ + (F/d)(I − n nᵀ), ∂ė/∂u_j = (I − n nᵀ)Δv/d (geometric);
    #   2. the same from v: s_a s_b H_pq, H = F_ė n nᵀ;
    #   3., 4. momentum rows of end a from each nonlinear element's ε_B and λ, per (element, a, p);
    #   5.–7. the kinematic rows u̇ − v (c_j on u, −1 on v) and the mass (c_j M on v̇);
    #   8. the stabilisation's M_F (α² u_Γ + 2α v_Γ) on the Γ momentum rows (kept at α = 0 for the pattern);
    #   9. the ε_B and λ rows from u and v of end b, per (element, b, q): the flow rule's partials, and the
    #      rigid lock's μ (ë + 2a ė + a² (d − d_lock)) to first order in the velocities (no curvature term);
    #  10. the diagonals of the ε_B and λ rows.
    # With an empty ``slot`` the entries are written in COO order, with their rows and columns (an entry on a
    # fixed particle gets row −1); else each value is added to its CSC slot ``slot[k]`` (nnz: dropped).
    index = slot.shape[0] == 0
    E, B, F2, nG = bonds.shape[0], nl_index.shape[0], mom2.shape[0], gdof.shape[0]
    oU, oV, oE, oL = 0, F2, 2 * F2, 2 * F2 + B
    sgn = (-1.0, 1.0)
    # ∂ė/∂u_j = (I − n nᵀ) Δv / d per element, and the same of Δv̇ per nonlinear element (geometric only)
    pdv = np.empty((E, 2))
    for el in range(E):
        pdv[el, 0], pdv[el, 1] = _transverse(n[el, 0], n[el, 1], dv[el, 0], dv[el, 1], d[el], geometric[el])
    pdvp = np.empty((B, 2))
    for m in range(B):
        el = nl_index[m]
        pdvp[m, 0], pdvp[m, 1] = _transverse(n[el, 0], n[el, 1], dvp_nl[m, 0], dvp_nl[m, 1], d[el], geometric[el])
    k = 0
    for block in range(2):                                        # 1. (from u) and 2. (from v)
        for el in range(E):
            nx, nz = n[el, 0], n[el, 1]
            inv_d = 1.0 / d[el] if geometric[el] else 0.0
            p00, p01, p11 = 1.0 - nx * nx, -nx * nz, 1.0 - nz * nz
            nv = (nx, nz)
            pv = (pdv[el, 0], pdv[el, 1])
            pr = ((p00, p01), (p01, p11))
            for a in range(2):
                for b in range(2):
                    s = sgn[a] * sgn[b]
                    ok = dof[bonds[el, a]] >= 0 and dof[bonds[el, b]] >= 0
                    for p in range(2):
                        for q in range(2):
                            if block == 0:
                                g = Fe[el] * nv[p] * nv[q] + Fed[el] * nv[p] * pv[q] + F[el] * inv_d * pr[p][q]
                            else:
                                g = Fed[el] * nv[p] * nv[q]
                            _emit(k, s * g, 0.0, slot, vals, vals_p)
                            if index:
                                rows[k] = oV + 2 * dof[bonds[el, a]] + p if ok else -1
                                cols[k] = (oU if block == 0 else oV) + 2 * dof[bonds[el, b]] + q
                            k += 1
    for block in range(2):                                        # 3. (ε_B) and 4. (λ)
        for m in range(B):
            el = nl_index[m]
            for a in range(2):
                ok = dof[bonds[el, a]] >= 0
                for p in range(2):
                    sn = sgn[a] * n[el, p]
                    _emit(k, (F_epsB[m] if block == 0 else F_lam[m]) * sn, F_epsBd[m] * sn if block == 0 else 0.0,
                          slot, vals, vals_p)
                    if index:
                        rows[k] = oV + 2 * dof[bonds[el, a]] + p if ok else -1
                        cols[k] = (oE if block == 0 else oL) + m
                    k += 1
    for block in range(3):                                        # 5.–7.
        for r in range(F2):
            _emit(k, -1.0 if block == 1 else 0.0, 1.0 if block == 0 else (mom2[r] if block == 2 else 0.0),
                  slot, vals, vals_p)
            if index:
                rows[k] = (oV if block == 2 else oU) + r
                cols[k] = (oU if block == 0 else oV) + r
            k += 1
    for block in range(2):                                        # 8.
        for r in range(nG):
            _emit(k, (alpha * alpha if block == 0 else 2.0 * alpha) * mf[r], 0.0, slot, vals, vals_p)
            if index:
                rows[k] = oV + gdof[r]
                cols[k] = (oU if block == 0 else oV) + gdof[r]
            k += 1
    for block in range(4):                                        # 9. ε_B from u, v; λ from u, v
        for m in range(B):
            el = nl_index[m]
            for b in range(2):
                ok = dof[bonds[el, b]] >= 0
                for q in range(2):
                    nq, pq = n[el, q], pdv[el, q]
                    w, wp = 0.0, 0.0
                    if block == 0:
                        w = dr_de[m] * nq + dr_dedot[m] * pq
                    elif block == 1:
                        w = dr_dedot[m] * nq
                    elif block == 2:
                        w = mu[m] * (a_s * a_s * nq + 2.0 * a_s * pq + pdvp[m, q])
                    else:
                        w = mu[m] * (2.0 * a_s * nq + 2.0 * pq)
                        wp = mu[m] * nq
                    _emit(k, sgn[b] * w, sgn[b] * wp, slot, vals, vals_p)
                    if index:
                        rows[k] = (oE if block < 2 else oL) + m if ok else -1
                        cols[k] = (oU if block % 2 == 0 else oV) + 2 * dof[bonds[el, b]] + q
                    k += 1
    for m in range(B):                                            # 10.
        _emit(k, dr_depsB[m], dr_depsBdot[m], slot, vals, vals_p)
        _emit(k + B, 0.0 if held[m] else 1.0, 0.0, slot, vals, vals_p)
        if index:
            rows[k], cols[k] = oE + m, oE + m
            rows[k + B], cols[k + B] = oL + m, oL + m
        k += 1
    return k + B
