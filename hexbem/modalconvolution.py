r"""The recursive far field: the boundary equation's history term for a modal compliance, advanced per step.

With the far field's compliance as a sum of damped oscillators (:mod:`hexbem.modal`),

    β(s) = Σ_p v_p v_pᵀ / (s² + 2ζλ_p s + λ_p),

the history term H(t) = ∫₀ᵗ β̈(t − τ) g(τ) dτ of the boundary equation (Eqs. 45–46; its stabilised form is that
of :mod:`hexbem.convolution`) is carried by the oscillators' states, each advanced exactly over an accepted step
with g linear over it. The cost per step is O(P n) for P components and n interface dofs, independent of the
history's length, which the product integration of :class:`hexbem.convolution.HistoryConvolution` is not.
:class:`ModalConvolution` has the same interface (``accept``, ``split``, ``stabilization``).

Units: dimensionless (hexbem.conventions §1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .convolution import check_stabilization

__all__ = ["ModalConvolution"]

#: numba's fast-math flags for the pass over V: reassociation lets its dot products vectorise (rounding only)
_FAST = {"reassoc", "contract", "nsz"}


@njit(cache=True)
def _oscillator_factors(r, c, h):
    """(e, A, B), each (P,) complex: e = e^{r h}, A = c h (φ1 − φ2)(r h), B = c h φ2(r h), the factors of the
    exact update ξ ← e ξ + A f0 + B f1 of an oscillator mode with root r under a force linear over a step h
    (:class:`ModalConvolution`), with φ1(x) = (eˣ − 1)/x and φ2(x) = (eˣ − 1 − x)/x².

    Compiled, because a run needs them for every new trial step size over all the far field's modes
    (N = 24: 14 162 modes, ~5 000 step sizes to t = 200): numpy's complex ``expm1`` and the separate
    passes took 1.2 ms per step size, this loop 0.4 ms. eˣ − 1 is formed from real ``expm1`` and the
    half-angle sine, (eᵃ − 1) cos b + i eᵃ sin b with cos b − 1 = −2 sin²(b/2), so that it keeps its relative
    accuracy for small |x|. The closed forms of φ1, φ2 still lose about 1e-16/|x| to cancellation; for
    |x| < 1e-2 (a few modes: the slowest over short steps) the Taylor series to x⁵ is used instead,
    truncated below 1e-16.
    """
    n = r.size
    e, A, B = np.empty(n, np.complex128), np.empty(n, np.complex128), np.empty(n, np.complex128)
    for p in range(n):
        a, b = r[p].real * h, r[p].imag * h
        x = complex(a, b)
        ea1 = math.expm1(a)
        sh, ch_ = math.sin(0.5 * b), math.cos(0.5 * b)
        em1 = complex(ea1 - 2.0 * (ea1 + 1.0) * sh * sh, 2.0 * (ea1 + 1.0) * sh * ch_)
        if a * a + b * b < 1e-4:
            p1 = 1 + x * (1 / 2 + x * (1 / 6 + x * (1 / 24 + x * (1 / 120 + x / 720))))
            p2 = 1 / 2 + x * (1 / 6 + x * (1 / 24 + x * (1 / 120 + x * (1 / 720 + x / 5040))))
        else:
            inv = 1.0 / (a * a + b * b)
            ix = complex(a * inv, -b * inv)           # 1/x, one division for both φ
            p1 = em1 * ix
            p2 = (em1 - x) * ix * ix
        scale = c[p] * h
        e[p] = em1 + 1.0
        A[p] = scale * (p1 - p2)
        B[p] = scale * p2
    return e, A, B


class ModalConvolution:
    """H(t) = ∫₀ᵗ β̈(t − τ) g(τ) dτ for a modal compliance, updated exactly per accepted step.

    The compliance is β(s) = Σ_p v_p v_pᵀ / (s² + 2ζλ_p s + λ_p) over rank-one components p (a
    residue of rank r contributes r components with the same λ). Each component is a damped
    oscillator z̈_p + 2ζλ_p ż_p + λ_p z_p = v_pᵀ g(t) with u_Γ = −Σ_p v_p z_p, so, with S = Σ v_p v_pᵀ,

        H(t) = −ü_Γ − M_F⁻¹ g = (S − M_F⁻¹) g(t) − Σ_p v_p (2ζλ_p ż_p + λ_p z_p).

    With g linear over a step of length h, each oscillator advances exactly: in the eigen-coordinates
    ξ_j of its two roots r_j, ξ_j(h) = e^{r_j h} ξ_j + c_j h [φ1(r_j h) f0 + φ2(r_j h)(f1 − f0)],
    c_1 = −c_2 = 1/(r_1 − r_2), z = ξ_1 + ξ_2, ż = r_1 ξ_1 + r_2 ξ_2. Same interface as
    :class:`HistoryConvolution`: :meth:`accept` and :meth:`split`.

    Cost. An underdamped component (ζ²λ < 1) has r_2 = r̄_1 and, g being real, ξ_2 = ξ̄_1: it is
    carried by ξ_1 alone (an overdamped one by both real roots). The products with V are the only
    O(P n) work: Vᵀ g for an accepted step and V @ y for a new trial time. :meth:`accept` only records g;
    the next :meth:`split` advances the oscillators and forms V @ y in one pass over V
    (:func:`_modal_pass`), so that V, the far field's largest array (16 MB at N = 24), is read once per
    step instead of twice. ``subspaces`` (orthonormal bases (n, b_g) of complementary subspaces, e.g. the
    two mirror parities of Γ, each v_p lying in one of them) lets the pass run on the (b_g, P_g)
    coordinate blocks, half the work for two parities. The implicit weight
    Q(h) = (S − M_F⁻¹) − V diag(c(h)) Vᵀ is an n × n matrix formed per step size from its power series in
    h (coefficients V diag(a_m) Vᵀ, precomputed once; the terms a step needs, :meth:`_series_terms`), so
    the residual's Q @ g costs n²; beyond the series' range (|r| h > 2) it is applied in low-rank form.
    """

    #: terms of the power series of Q(h) in h, and its range: |r_p| h ≤ SERIES_RANGE for every root,
    #: where the truncation is below (2^22/24!) ≈ 7e-18 of the leading term
    SERIES_TERMS = 22
    SERIES_RANGE = 2.0

    def __init__(self, poles, vectors, zeta: float, far_mass_inverse, stabilization: float = 0.0,
                 subspaces=None):
        lam = np.asarray(poles, dtype=float)
        V = np.asarray(vectors, dtype=float)
        if lam.ndim != 1 or V.ndim != 2 or V.shape[1] != len(lam):
            raise ValueError(f"vectors must have shape (n, P) for P = {len(lam)} poles, got {V.shape}")
        if (lam <= 0).any():
            raise ValueError("modal poles must be > 0 (a pole at 0 is a rigid far field)")
        self.lam, self.V, self.zeta = lam, V, float(zeta)
        self.n = V.shape[0]
        disc = np.sqrt((zeta * lam) ** 2 - lam + 0j)
        r1, r2 = -zeta * lam + disc, -zeta * lam - disc
        if (np.abs(r1 - r2) < 1e-12 * np.abs(r1)).any():
            raise ValueError("a critically damped modal component (repeated root) is not supported")
        # The modes: one per underdamped component (weight 2, for ξ_1 + ξ̄_1), two per overdamped one.
        is_over = zeta * zeta * lam > 1.0
        over = np.flatnonzero(is_over)
        self._comp = np.concatenate([np.arange(len(lam)), over])
        self._weight = np.concatenate([np.where(is_over, 1.0, 2.0), np.ones(len(over))])
        self.r = np.concatenate([r1, r2[over]])
        self.c = np.concatenate([1 / (r1 - r2), -1 / (r1 - r2)[over]])
        self._overdamped = len(over) > 0
        self._kappa_H = 2 * zeta * lam[self._comp] * self.r + lam[self._comp]     # 2ζλ r + λ
        self._blocks = _coordinate_blocks(V, subspaces)
        self.correction = V @ V.T - np.asarray(far_mass_inverse)                  # S − M_F⁻¹
        self._radius = float(np.abs(self.r).max())
        # The mode of each component's second root (overdamped components), else −1.
        self._second = np.full(len(lam), -1, dtype=np.int64)
        self._second[over] = len(lam) + np.arange(len(over))
        n_modes = len(self.r)
        self._identity = (np.ones(n_modes, complex), np.zeros(n_modes, complex), np.zeros(n_modes, complex))
        self._last_step = (None, None)
        self._xi = np.zeros(n_modes, dtype=complex)
        self._t = None
        self._f = np.zeros(n_modes)                   # Vᵀ g at the last accepted time, per mode
        self._pending = None                          # (Cᵀ g per block, step factors): an accept not yet applied
        self._cache = (None, None, None)
        self.stabilization = stabilization

    @property
    def times(self):
        return np.array([] if self._t is None else [self._t])

    @property
    def stabilization(self) -> float:
        return self._alpha

    @stabilization.setter
    def stabilization(self, alpha):
        self._alpha = alpha = check_stabilization(alpha)
        # H + 2α β̇*g + α² β*g = (S − M_F⁻¹) g − Σ_p v_p Σ_j κ_j ξ_j, as β̇*g = Σ v_p ż_p and β*g = Σ v_p z_p.
        self.kappa = self._kappa_H - 2 * alpha * self.r - alpha**2
        self._series = None
        self._q = (None, None)
        self._cache = (None, None, None)

    # --- the pass over V = [C_1 W_1, C_2 W_2, …] (coordinate blocks) ---------------------------
    def _pass(self, known_factors=None):
        """Apply the pending accept (if any) and, with ``known_factors`` (e, A) of a trial step, return
        V @ y_known, y_known = Σ over each component's modes of weight · Re κ (e ξ + A f)."""
        pending, self._pending = self._pending, None
        advance = pending is not None
        e0, A0, B0 = pending[1] if advance else self._identity
        e1, A1 = known_factors if known_factors is not None else self._identity[:2]
        out = np.zeros(self.n)
        for k, (C, Wt, cols) in enumerate(self._blocks):
            gc = pending[0][k] if advance else np.zeros(Wt.shape[1])
            z = _modal_pass(Wt, cols, self._second, gc, advance, self._xi, self._f, e0, A0, B0,
                            known_factors is not None, e1, A1, self.kappa, self._weight)
            out += z if C is None else C @ z
        return out

    def _per_component(self, x):
        """Σ over the modes of each component of weight · Re x."""
        y = self._weight * x.real
        if self._overdamped:
            return np.bincount(self._comp, weights=y, minlength=len(self.lam))
        return y

    def _gram(self, a):
        """V diag(a) Vᵀ (n × n) for a per component."""
        out = np.zeros((self.n, self.n))
        for C, Wt, cols in self._blocks:
            G = (Wt.T * a[cols]) @ Wt
            out += G if C is None else C @ G @ C.T
        return out

    # --- the step ---------------------------------------------------------------------------------
    def _step(self, h):
        # A trial time is usually accepted as it was tried: keep the last step's factors.
        if self._last_step[0] != h:
            self._last_step = (h, _oscillator_factors(self.r, self.c, float(h)))   # ξ ← e ξ + A f0 + B f1
        return self._last_step[1]

    @classmethod
    def _series_terms(cls, x) -> int:
        """The terms of Q's series that a step with |r| h ≤ x needs: the fewest M with x^M / (M + 2)! below the
        bound that SERIES_TERMS guarantees over SERIES_RANGE. IDA's steps are mostly far inside that range
        (|r| h ~ 0.1 takes 10 of the 22 terms), and the n² work of each term is the series' whole cost."""
        bound = cls.SERIES_RANGE ** cls.SERIES_TERMS / math.factorial(cls.SERIES_TERMS + 2)
        return next((m for m in range(1, cls.SERIES_TERMS)
                     if x ** m / math.factorial(m + 2) <= bound), cls.SERIES_TERMS)

    def _weight_matrix(self, h):
        """Q(h) as an n × n matrix from its power series in h: c_p(h) = Σ_m h^{m+1} a_{m,p}."""
        if self._q[0] == h:
            return self._q[1]
        if self._series is None:
            # a_m = Σ_modes weight · Re(κ c r^m) / (m + 2)!, from B = c h φ2(r h) = c h Σ_m (r h)^m / (m + 2)!
            terms, power, fact = [], self.kappa * self.c, 2.0
            for m in range(self.SERIES_TERMS):
                terms.append(self._gram(self._per_component(power) / fact))
                power = power * self.r
                fact *= m + 3
            self._series = np.array(terms)
        terms = self._series_terms(self._radius * h)
        Q = self.correction - np.tensordot(h ** np.arange(1, terms + 1), self._series[:terms], axes=1)
        self._q = (h, Q)
        return Q

    def accept(self, t: float, g) -> None:
        """Advance every oscillator exactly to the accepted time t with g linear since the last one.

        The update is recorded here and carried out by the next :meth:`split` in its pass over V (or by
        the next accept); either way it is the exact update of the class docstring.
        """
        g = np.asarray(g, dtype=float)
        if self._pending is not None:
            self._pass()
        factors = self._identity
        if self._t is not None:
            h = t - self._t
            if h < -1e-14:
                raise ValueError(f"history time {t} precedes the last accepted time {self._t}")
            if h > 1e-14:
                factors = self._step(h)
        self._pending = ([g if C is None else C.T @ g for C, _, _ in self._blocks], factors)
        self._t = float(t)
        self._cache = (None, None, None)

    def split(self, t: float):
        """(H_known, Q): H(t) = H_known + Q @ g(t) for a trial time t ≥ the last accepted time."""
        if self._cache[0] == t:
            return self._cache[1], self._cache[2]
        if self._t is None:
            raise ValueError("the history is empty: accept (0, g(0)) first")
        h = t - self._t
        if h < -1e-12:
            raise ValueError(f"trial time {t} precedes the last accepted time {self._t}")
        if h > 1e-14:
            e, A, B = self._step(h)
            known = -self._pass((e, A))
            if self._radius * h <= self.SERIES_RANGE:
                Q = self._weight_matrix(h)
            else:
                Q = _LowRankUpdate(self.correction, self.V, self._per_component(self.kappa * B))
        else:
            known = -self._pass(self._identity[:2])
            Q = self.correction
        self._cache = (t, known, Q)
        return known, Q


@njit(cache=True, fastmath=_FAST)
def _modal_pass(Wt, cols, second, gc, advance, xi, f, e0, A0, B0, known, e1, A1, kappa, weight):
    """One pass over a coordinate block Wt (P_g, b) of V (:class:`ModalConvolution`), in place on ξ and f.

    With ``advance``: f_p = Wt[k] · gc for the block's components p = cols[k] (Vᵀ g in block coordinates) and
    ξ ← e0 ξ + A0 f_old + B0 f for their modes. With ``known``: returns z (b,) = Σ_k y_p Wt[k], y_p the sum
    over p's modes (p and ``second[p]``) of weight · Re κ (e1 ξ + A1 f). Both use row k while it is in cache.
    """
    b = Wt.shape[1]
    z = np.zeros(b)
    for k in range(cols.size):
        p = cols[k]
        q = second[p]
        row = Wt[k]
        if advance:
            fp = 0.0
            for i in range(b):
                fp += row[i] * gc[i]
            xi[p] = e0[p] * xi[p] + A0[p] * f[p] + B0[p] * fp
            f[p] = fp
            if q >= 0:
                xi[q] = e0[q] * xi[q] + A0[q] * f[q] + B0[q] * fp
                f[q] = fp
        if known:
            y = weight[p] * (kappa[p] * (e1[p] * xi[p] + A1[p] * f[p])).real
            if q >= 0:
                y += weight[q] * (kappa[q] * (e1[q] * xi[q] + A1[q] * f[q])).real
            for i in range(b):
                z[i] += y * row[i]
    return z


def _coordinate_blocks(V, subspaces):
    """[(C_g, Wt_g, cols_g)] with V[:, cols_g] = C_g Wt_gᵀ, from orthonormal bases C_g of complementary
    subspaces holding every column of V; [(None, Vᵀ, all columns)] without ``subspaces``. Each Wt_g is
    C-contiguous (P_g, b_g), a component's coordinates in one row (:func:`_modal_pass`)."""
    if subspaces is None:
        return [(None, np.ascontiguousarray(V.T), np.arange(V.shape[1]))]
    bases = [np.asarray(C, dtype=float) for C in subspaces]
    coords = [C.T @ V for C in bases]
    norms = np.array([np.linalg.norm(W, axis=0) for W in coords])
    owner = norms.argmax(axis=0)
    blocks = []
    for g, (C, W) in enumerate(zip(bases, coords)):
        cols = np.flatnonzero(owner == g)
        blocks.append((C, np.ascontiguousarray(W[:, cols].T), cols))
    scale = np.abs(V).max()
    rebuilt = np.zeros_like(V)
    for C, Wt, cols in blocks:
        rebuilt[:, cols] = C @ Wt.T
    if np.abs(rebuilt - V).max() > 1e-12 * scale:
        raise ValueError("subspaces: some modal vectors do not lie in one of the given subspaces")
    return blocks


@dataclass(frozen=True, eq=False)
class _LowRankUpdate:
    """The linear map Q = A − V diag(c) Vᵀ, applied as ``Q @ g`` in O(n P) without forming it (P ≫ n)."""

    A: np.ndarray
    V: np.ndarray
    c: np.ndarray

    def __matmul__(self, g):
        return self.A @ g - self.V @ (self.c * (self.V.T @ g))

    def toarray(self) -> np.ndarray:
        return self.A - (self.V * self.c) @ self.V.T
