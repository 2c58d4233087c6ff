r"""Newton solves of the lattice DAE on the displacements alone: the Schur complement of v, ε_B and λ.

IDA's Newton iteration solves J δ = r with J = ∂F/∂y + c_j ∂F/∂ẏ (:meth:`hexbem.model.LatticeDAE.jacobian`)
in the layout ``y = [u (2F), v (2F), z (2B)]``, z = [ε_B, λ] the element variables. Three facts of
that layout make most of J eliminable exactly, before any factorisation:

* the kinematic rows u̇ − v = 0 give ``c_j δu − δv = r_u``, so δv = c_j δu − r_u;
* the rows of the element variables hold no coupling between them: their block D = J[z, z] is
  diagonal (ε̇_B = … per element, λ = 0 or its own constraint), so every z_k with D_k ≠ 0 is
  z_k = (r'_k − W_k δu) / D_k, W = J[z, u] + c_j J[z, v];
* what remains is the momentum rows on δu, S = J[v, u] + c_j J[v, v] − C D⁻¹ W with C = J[v, z],
  a 2F × 2F matrix with the lattice's own particle-to-particle pattern (each element variable
  couples only the four dofs of its two particles).

Only a rigid lock's contact force has D_k = 0 (a Lagrange multiplier); those stay, as the border of a
saddle-point matrix [[S, C_k], [W_k, 0]]. At N = 24 (925 free particles, 2438 BKV elements) the
factorised matrix is 1850 + (rigid locks) instead of 8576 rows, and its LU costs ~5 ms against ~35 ms
for the full J (scipy's SuperLU, COLAMD, measured on one state with 10 % of the elements slipping or locked).

:class:`Reduction` holds what the pattern of J fixes (its blocks, computed once, and where every term of S
lands, so that S and its border are assembled from J's data by gathers and sums, without sparse products:
2 ms against 6 ms at N = 24); :meth:`Reduction.factor` is the per-Jacobian work, and :meth:`ReducedFactor.solve`
the per-iteration work.

>>> import scipy.sparse as sp
>>> rng = np.random.default_rng(1)
>>> F2, B2 = 4, 2                                 # 2 particles' dofs, one element's (ε_B, λ)
>>> n = 2 * F2 + B2
>>> cj = 3.0
>>> Jy = sp.random(n, n, density=0.5, random_state=2, format="lil")
>>> Jy[:F2, :] = 0; Jy[:F2, F2:2 * F2] = -np.eye(F2)       # the kinematic rows: −δv
>>> Jy[2 * F2:, 2 * F2:] = np.diag([2.0, 0.0])             # D: ε_B eliminable, λ held (D = 0)
>>> Jyp = sp.lil_matrix((n, n)); Jyp[:F2, :F2] = np.eye(F2)   # … + c_j δu
>>> J = (Jy + cj * Jyp).tocsc()
>>> pattern = (abs(J) + sp.identity(n)).tocsc()            # keeps D's structural zero
>>> red = Reduction.from_pattern(pattern, F2 // 2, 1)
>>> r = rng.standard_normal(n)
>>> x = red.factor(red.data_of(J), cj).solve(r)
>>> bool(np.allclose(J @ x, r))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

__all__ = ["Reduction", "ReducedFactor"]


@dataclass(frozen=True, eq=False)
class _Block:
    """One block J[rows, cols] of a fixed CSC pattern: its own CSC structure and where its data sit in J's."""

    indptr: np.ndarray
    indices: np.ndarray
    slot: np.ndarray
    shape: tuple

    @classmethod
    def of(cls, slots: sp.csc_matrix, rows: slice, cols: slice) -> "_Block":
        sub = slots[rows][:, cols].tocsc()
        sub.sort_indices()
        return cls(sub.indptr, sub.indices, sub.data.astype(np.int64) - 1, sub.shape)

    def matrix(self, data) -> sp.csc_matrix:
        """The block with J's ``data``."""
        return sp.csc_matrix((data[self.slot], self.indices, self.indptr), shape=self.shape)

    @property
    def nnz(self) -> int:
        return len(self.slot)


def _entries_of(block: _Block):
    """(rows, cols, slots in J's data) of a block's entries, in its CSC order."""
    return block.indices, np.repeat(np.arange(block.shape[1]), np.diff(block.indptr)), block.slot


@dataclass(frozen=True, eq=False)
class _Schur:
    """Where every entry of S = J[v, u] + c_j J[v, v] − C D⁻¹ W lands, for its assembly without sparse products.

    S has a fixed pattern (``indptr``, ``indices``, CSC); its data are sums over three lists of terms, each
    with the CSC position of the term in S (``pos_*``) and the slots of its factors in J's data (slot nnz:
    the zero appended to the data, for a factor the pattern does not hold). W = J[z, u] + c_j J[z, v] is held
    on the union of the two patterns, by rows (CSR: ``w_indptr``, ``w_cols``, slots ``w_u``, ``w_v``);
    C = J[v, z] by its entries (``c_rows``, ``c_cols``, ``c_slot``).
    """

    indptr: np.ndarray
    indices: np.ndarray
    cols: np.ndarray
    pos_vu: np.ndarray
    slot_vu: np.ndarray
    pos_vv: np.ndarray
    slot_vv: np.ndarray
    pos_cw: np.ndarray       # one term per pair of a C entry (i, k) and a W entry (k, j)
    cw_k: np.ndarray
    cw_c: np.ndarray
    cw_u: np.ndarray
    cw_v: np.ndarray
    w_indptr: np.ndarray
    w_rows: np.ndarray
    w_cols: np.ndarray
    w_u: np.ndarray
    w_v: np.ndarray
    c_rows: np.ndarray
    c_cols: np.ndarray
    c_slot: np.ndarray

    @classmethod
    def of(cls, blocks: dict, n2: int, nz: int, missing: int) -> "_Schur":
        vu_r, vu_c, vu_s = _entries_of(blocks["vu"])
        vv_r, vv_c, vv_s = _entries_of(blocks["vv"])
        c_r, c_k, c_s = _entries_of(blocks["vz"])              # sorted by element variable k
        zu_k, zu_c, zu_s = _entries_of(blocks["zu"])
        zv_k, zv_c, zv_s = _entries_of(blocks["zv"])
        key, where = np.unique(np.concatenate([zu_k * n2 + zu_c, zv_k * n2 + zv_c]), return_inverse=True)
        w_u, w_v = np.full(key.size, missing), np.full(key.size, missing)
        w_u[where[:zu_k.size]], w_v[where[zu_k.size:]] = zu_s, zv_s
        w_rows, w_cols = key // n2, key % n2
        w_indptr = np.searchsorted(w_rows, np.arange(nz + 1))
        # every C entry (i, k) meets every W entry (k, j) of its row k
        per = np.diff(w_indptr)[c_k]
        c_of = np.repeat(np.arange(c_k.size), per)
        w_of = np.repeat(w_indptr[c_k], per) + np.arange(c_of.size) - np.repeat(np.cumsum(per) - per, per)
        rows = np.concatenate([vu_r, vv_r, c_r[c_of]])
        cols = np.concatenate([vu_c, vv_c, w_cols[w_of]])
        S = sp.csc_matrix((np.ones(rows.size), (rows, cols)), shape=(n2, n2))
        S.sum_duplicates()
        S.sort_indices()
        s_cols = np.repeat(np.arange(n2), np.diff(S.indptr))
        pos = np.searchsorted(s_cols * n2 + S.indices, cols * n2 + rows)
        a, b = vu_r.size, vu_r.size + vv_r.size
        return cls(S.indptr, S.indices, s_cols, pos[:a], vu_s, pos[a:b], vv_s, pos[b:], c_k[c_of], c_s[c_of],
                   w_u[w_of], w_v[w_of], w_indptr, w_rows, w_cols, w_u, w_v, c_r, c_k, c_s)

    def assemble(self, x, cj: float, d_inv, D, held):
        """(K, W): the matrix to factorise, S bordered by the held multipliers' rows and columns, and W (CSR).

        ``x``: J's data with a zero appended; ``d_inv``: 1/D_k, 0 where held.
        """
        n2, nz = len(self.indptr) - 1, len(self.w_indptr) - 1
        w = x[self.w_u] + cj * x[self.w_v]
        W = sp.csr_matrix((w, self.w_cols, self.w_indptr), shape=(nz, n2))
        nnz = self.indices.size
        S = (np.bincount(self.pos_vu, x[self.slot_vu], nnz) + cj * np.bincount(self.pos_vv, x[self.slot_vv], nnz)
             - np.bincount(self.pos_cw, x[self.cw_c] * d_inv[self.cw_k] * (x[self.cw_u] + cj * x[self.cw_v]), nnz))
        keep = np.flatnonzero(held)
        if not keep.size:
            return sp.csc_matrix((S, self.indices, self.indptr), shape=(n2, n2)), W
        h = keep.size
        new = np.full(nz, -1)
        new[keep] = np.arange(h)
        c_in, w_in = held[self.c_cols], held[self.w_rows]
        rows = np.concatenate([self.indices, self.c_rows[c_in], n2 + new[self.w_rows[w_in]], n2 + np.arange(h)])
        cols = np.concatenate([self.cols, n2 + new[self.c_cols[c_in]], self.w_cols[w_in], n2 + np.arange(h)])
        vals = np.concatenate([S, x[self.c_slot[c_in]], w[w_in], D[keep]])
        return sp.csc_matrix((vals, (rows, cols)), shape=(n2 + h, n2 + h)), W


@dataclass(frozen=True, eq=False)
class Reduction:
    """The pattern-fixed part of the reduction of J (see the module docstring); built once per pattern.

    Parameters (of :meth:`from_pattern`): the CSC sparsity pattern of J, the number F of free particles
    and B of nonlinear elements. The pattern must have the lattice DAE's structure (kinematic rows on
    u and v only, a diagonal element block); anything else is refused with a ValueError.
    """

    n2: int
    nz: int
    blocks: dict
    rows: np.ndarray     # the pattern's entries (row, column), in CSC order
    cols: np.ndarray
    schur: _Schur

    @classmethod
    def from_pattern(cls, pattern, n_free: int, n_nonlinear: int) -> "Reduction":
        pattern = sp.csc_matrix(pattern, copy=True)
        pattern.sort_indices()
        n2, nz = 2 * int(n_free), 2 * int(n_nonlinear)
        if pattern.shape != (2 * n2 + nz, 2 * n2 + nz):
            raise ValueError(f"pattern of shape {pattern.shape} does not fit F = {n_free}, B = {n_nonlinear}: "
                             f"expected ({2 * n2 + nz}, {2 * n2 + nz})")
        # Slot numbers 1..nnz as data, so that slicing tells where each block's entries sit in J's data.
        slots = sp.csc_matrix((np.arange(1, pattern.nnz + 1), pattern.indices, pattern.indptr), shape=pattern.shape)
        U, V, Z = slice(0, n2), slice(n2, 2 * n2), slice(2 * n2, 2 * n2 + nz)
        blocks = {name: _Block.of(slots, r, c) for name, (r, c) in {
            "uu": (U, U), "uv": (U, V), "uz": (U, Z), "vu": (V, U), "vv": (V, V), "vz": (V, Z),
            "zu": (Z, U), "zv": (Z, V), "zz": (Z, Z)}.items()}
        diag = np.arange(n2)
        for name in ("uu", "uv"):
            b = blocks[name]
            if b.nnz != n2 or not np.array_equal(b.indices, diag):
                raise ValueError(f"the kinematic rows' block J[u, {name[1]}] is not diagonal: not a lattice DAE "
                                 "pattern (u̇ − v = 0 rows expected)")
        if blocks["uz"].nnz:
            raise ValueError("the kinematic rows couple to the element variables: not a lattice DAE pattern")
        zz = blocks["zz"]
        if not (np.array_equal(zz.indices, np.arange(nz)) and np.array_equal(zz.indptr, np.arange(nz + 1))):
            raise ValueError("the element variables' block J[z, z] is not a full diagonal: not a lattice DAE pattern")
        cols = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
        return cls(n2, nz, blocks, pattern.indices.copy(), cols, _Schur.of(blocks, n2, nz, pattern.nnz))

    def data_of(self, J) -> np.ndarray:
        """The values of a sparse J at the pattern's entries, in its CSC order (zero where J has none)."""
        return np.asarray(sp.csr_matrix(J)[self.rows, self.cols]).ravel()

    def factor(self, data, cj: float, permc_spec: str = "MMD_AT_PLUS_A") -> "ReducedFactor":
        """Eliminate v and every element variable with D_k ≠ 0 from J, and LU-factor what remains.

        ``data`` are J's values on the pattern, in its CSC order (what IDA's sparse Jacobian holds,
        :meth:`hexbem.model.LatticeDAE.jacobian_values`; :meth:`data_of` for another sparse J); ``cj`` is
        IDA's c_j of this J (the kinematic rows' δu coefficient). ``permc_spec``: SuperLU's column ordering.
        The reduced matrix has the lattice's symmetric pattern, so the minimum degree ordering of Aᵀ + A
        fits it: measured on three N = 24 states (1850 rows), 17 % less fill than COLAMD, the LU 15 % and a
        solve 30 % faster.
        """
        data = np.asarray(data, dtype=float)
        if data.shape != self.rows.shape:
            raise ValueError(f"J's data have {data.size} values; the pattern has {self.rows.size} entries")
        x = np.append(data, 0.0)
        D = x[self.blocks["zz"].slot]
        held = np.abs(D) <= 1e-14 * max(np.abs(D).max(initial=0.0), 1.0)    # multipliers: D = 0
        d_inv = np.zeros_like(D)
        d_inv[~held] = 1.0 / D[~held]
        K, W = self.schur.assemble(x, cj, d_inv, D, held)
        m = {name: self.blocks[name].matrix(data) for name in ("vv", "zv", "vz")}     # for the back-substitution
        return ReducedFactor(self, cj, m, W, d_inv, np.flatnonzero(held), spl.splu(K, permc_spec=permc_spec))


@dataclass(frozen=True, eq=False)
class ReducedFactor:
    """The LU factors of the reduced matrix for one J, and the back-substitution (:meth:`solve`)."""

    reduction: Reduction
    cj: float
    m: dict
    W: sp.csr_matrix
    d_inv: np.ndarray
    keep: np.ndarray
    lu: spl.SuperLU

    @property
    def size(self) -> int:
        """Rows of the factorised matrix (2F plus the held contact forces)."""
        return self.lu.shape[0]

    def solve(self, r) -> np.ndarray:
        """δ with J δ = r (r in the DAE layout [u, v, z]), exact to the LU's rounding."""
        n2, nz = self.reduction.n2, self.reduction.nz
        r = np.asarray(r, dtype=float)
        r_u, r_v, r_z = r[:n2], r[n2:2 * n2], r[2 * n2:2 * n2 + nz]
        m = self.m
        # δv = c_j δu − r_u moves J[·, v] r_u to the right-hand sides.
        rhs_v = r_v + m["vv"] @ r_u
        if nz:
            rhs_z = r_z + m["zv"] @ r_u
            rhs_v = rhs_v - m["vz"] @ (self.d_inv * rhs_z)
        if self.keep.size:
            sol = self.lu.solve(np.concatenate([rhs_v, rhs_z[self.keep]]))
            du = sol[:n2]
        else:
            du = self.lu.solve(rhs_v)
        out = np.empty(2 * n2 + nz)
        out[:n2] = du
        out[n2:2 * n2] = self.cj * du - r_u
        if nz:
            dz = self.d_inv * (rhs_z - self.W @ du)
            if self.keep.size:
                dz[self.keep] = sol[n2:]
            out[2 * n2:] = dz
        return out
