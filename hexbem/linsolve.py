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

:class:`Reduction` holds what the pattern of J fixes (its blocks, computed once); :meth:`Reduction.factor`
is the per-Jacobian work, and :meth:`ReducedFactor.solve` the per-iteration work.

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
        return cls(n2, nz, blocks, pattern.indices.copy(), cols)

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
        m = {name: b.matrix(data) for name, b in self.blocks.items()}
        D = m["zz"].diagonal() if self.nz else np.zeros(0)
        held = np.abs(D) <= 1e-14 * max(np.abs(D).max(initial=0.0), 1.0)    # multipliers: D = 0
        keep = np.flatnonzero(held)
        d_inv = np.zeros_like(D)
        d_inv[~held] = 1.0 / D[~held]
        W = (m["zu"] + cj * m["zv"]).tocsr()
        S = m["vu"] + cj * m["vv"]
        if self.nz:
            S = S - m["vz"] @ sp.diags(d_inv) @ W
        if keep.size:
            K = sp.bmat([[S, m["vz"][:, keep]], [W[keep], sp.diags(D[keep])]], format="csc")
        else:
            K = S.tocsc()
        return ReducedFactor(self, cj, m, W, d_inv, keep, spl.splu(K, permc_spec=permc_spec))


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
