"""The boundary equation's history convolution, by product integration (Eqs. 45–46).

On Γ the far field relates the interface force g(t) (the force the far field exerts on the near
field's Γ particles, g = M_Γ ü_Γ + f_int,Γ) to the interface displacement by u_Γ = −β * g
(Eq. 45). Differentiated twice, with β(0) = 0 and β̇(0) = M_F⁻¹ (hexbem.conventions §4),

    ü_Γ = −M_F⁻¹ g(t) − H(t),   H(t) = ∫₀ᵗ β̈(t − τ) g(τ) dτ,            (Eq. 46)

and eliminating g with the near-field Γ rows gives the index-1 form used by hexbem:

    (M_Γ + M_F) v̇_Γ + f_int,Γ + M_F H(t) = 0.

Enforced only through accelerations, this form leaves u_Γ + β*g = 0 itself to drift: a uniform
translation of the near field is a null mode of its error equation, so IDA's local errors and the
product rule's integrate into a rigid drift growing linearly in t (measured on ``cases/linear-N8``:
8e-4 relative L2 by t = 100). hexbem therefore feeds the constraint and its rate back (Baumgarte),

    (M_Γ + M_F) v̇_Γ + f_int,Γ + M_F [H + 2α (v_Γ + β̇*g) + α² (u_Γ + β*g)] = 0,

whose extra terms vanish on the exact solution; the constraint error then obeys ë + 2αė + α²e =
(discretisation error) and cannot drift. α is ``boundary.stabilization`` (default 1 ω0; 0 turns it
off). With B₁ = ∫β and B₂ = ∫B₁ the three convolutions share one kernel C = β + 2αB₁ + α²B₂.

The convolution is *product integration*: g is linear between the accepted steps t_k of IDA and the
kernel is integrated exactly against each linear piece, using the antiderivatives β̇ and β. For a
piece [t_a, t_b] of length h, with lags σ_a = t − t_a, σ_b = t − t_b,

    ∫ β̈(t − τ) g(τ) dτ = (β̇(σ_a) − β̇(σ_b) − Q) g_a + Q g_b,   Q = (β(σ_a) − β(σ_b) − h β̇(σ_b)) / h,

which is exact in the kernel and second order in h. The piece from the last accepted step to the
trial time t carries the unknown g(t); it stays implicit in the residual.

Cost per new trial time: O(K n) for the spreading of K accepted steps plus O(G n²) for the mat-vecs
over the G nodes of the graded kernel grid (n = 2(3N+1) interface dofs; G grows slowly with t);
memory O(K n) for the history plus the sampled kernel and its graded tables. Both grow with the
history, which is what the recursive representation (:class:`ModalConvolution`) removes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from numba import njit

#: numba's fast-math flags for the pass over V: reassociation lets its dot products vectorise (rounding only)
_FAST = {"reassoc", "contract", "nsz"}


@dataclass(frozen=True, eq=False)
class SampledKernel:
    """β(t), β̇(t), β̈(t) on the uniform grid t_j = j·dt, j = 0..J, each of shape (J+1, n, n).

    Values between grid points come from cubic Hermite interpolation (β with β̇, β̇ with β̈), so the
    interpolation error is O(dt⁴) in β and β̇.
    """

    dt: float
    beta: np.ndarray
    beta_dot: np.ndarray
    beta_ddot: np.ndarray

    def __post_init__(self):
        if not self.dt > 0:
            raise ValueError(f"kernel dt must be > 0, got {self.dt}")
        shapes = {a.shape for a in (self.beta, self.beta_dot, self.beta_ddot)}
        if len(shapes) != 1 or self.beta.ndim != 3 or self.beta.shape[1] != self.beta.shape[2]:
            raise ValueError(f"kernel arrays must share one shape (J+1, n, n), got {sorted(shapes)}")

    @property
    def n(self) -> int:
        return self.beta.shape[1]

    @property
    def t_max(self) -> float:
        return self.dt * (len(self.beta) - 1)

    def __call__(self, lag):
        """(β(lag), β̇(lag)) for lags ≥ 0 (array of shape (K,)), each of shape (K, n, n)."""
        lag = np.asarray(lag, dtype=float)
        if lag.size and (lag.min() < -1e-12 or lag.max() > self.t_max * (1 + 1e-12)):
            raise ValueError(f"kernel lag {lag.max():.6g} outside the sampled range [0, {self.t_max:.6g}]")
        return (_hermite(self.beta, self.beta_dot, self.dt, lag),
                _hermite(self.beta_dot, self.beta_ddot, self.dt, lag))

    def antiderivatives(self):
        """B₁(t_j) = ∫₀^{t_j} β and B₂(t_j) = ∫₀^{t_j} B₁ on the grid, each (J+1, n, n).

        Each is the exact integral of the cubic Hermite interpolant of its integrand (β with β̇, B₁ with
        β), ∫ over a grid interval = dt (f_j + f_{j+1})/2 + dt² (f'_j − f'_{j+1})/12, so the tables are
        consistent with the interpolation used for the convolution.
        """
        dt = self.dt

        def cumulative(f, df):
            piece = 0.5 * dt * (f[:-1] + f[1:]) + dt * dt / 12 * (df[:-1] - df[1:])
            return np.concatenate([np.zeros_like(f[:1]), np.cumsum(piece, axis=0)])

        B1 = cumulative(self.beta, self.beta_dot)
        return B1, cumulative(B1, self.beta)


def _hermite(f, df, dt, lag):
    """Cubic Hermite interpolation at ``lag`` (K,) of grid values f and derivatives df, each (J+1, n, n)."""
    x = np.clip(np.asarray(lag, dtype=float) / dt, 0.0, len(f) - 1 - 1e-12)
    j = np.floor(x).astype(np.int64)
    s = (x - j)[:, None, None]
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s * s * (3 - 2 * s)
    h11 = s * s * (s - 1)
    return h00 * f[j] + h10 * dt * df[j] + h01 * f[j + 1] + h11 * dt * df[j + 1]


def _check_stabilization(alpha) -> float:
    alpha = float(alpha)
    if not (np.isfinite(alpha) and alpha >= 0):
        raise ValueError(f"boundary stabilization must be a finite number >= 0, got {alpha}")
    return alpha


class HistoryConvolution:
    """H(t) = ∫₀ᵗ β̈(t − τ) g(τ) dτ over the accepted history, split as H = H_known(t) + Q(t) g(t).

    With g linear between accepted steps, two integrations by parts turn the convolution into a
    sum over the slope jumps Δs_j of g at the accepted times t_j (g(0) = 0, from rest):

        H(t) = Σ_j β(t − t_j) Δs_j − M_F⁻¹ g(t),

    exact in the kernel (and likewise β̇*g = Σ_j B₁(t − t_j) Δs_j, β*g = Σ_j B₂(t − t_j) Δs_j). With
    ``stabilization`` α > 0 everything below holds with β replaced by C = β + 2αB₁ + α²B₂, so H stands for
    H + 2αβ̇*g + α²β*g. The last slope involves the unknown g(t), so for t in (t_m, t_m + h]

        H_known = Σ_{j<m} β(t − t_j) Δs_j − β(h) (g_m / h + s_m),   Q = β(h)/h − M_F⁻¹ = O(h).

    Only β is needed at the lags. Its cubic Hermite interpolation from the kernel grid is linear in
    the grid values, so the sum is evaluated by spreading the weighted Δs_j onto the grid (one sparse
    (nodes × K) by (K × n) product) and two matrix–vector products with the grid tables — no n×n matrix
    is formed per history point. The grid is *graded* (:func:`_graded_levels`): spacing dt·2^ℓ wherever
    the kernel is smooth enough for the Hermite error to stay ≤ ``grading_tolerance`` · max|β| (measured
    on the fine grid), which cuts the nodes of a t = 100 history from 2001 to about 700–1200. Call
    :meth:`accept` with every accepted (t_k, g_k), starting from (0, 0).
    """

    def __init__(self, kernel: SampledKernel, stabilization: float = 0.0, grading_tolerance: float = 1e-9):
        self.kernel = kernel
        self.stabilization = alpha = _check_stabilization(stabilization)
        n = kernel.n
        # Growing arrays (capacity doubles) rather than lists, so that a trial time costs no O(K) copy.
        self._t = np.zeros(64)
        self._g = np.zeros((64, n))
        self._s = np.zeros((64, n))             # slope of g on the piece ending at each accepted time
        self._k = 0
        self._cache = (None, None, None)
        # The stabilised combination C = β + 2αB₁ + α²B₂ (B₁, B₂ the first and second antiderivatives of
        # β) and its derivative C' = β̇ + 2αβ + α²B₁ take the place of β and β̇: one spreading serves all
        # three levels of the boundary equation.
        value, slope = kernel.beta, kernel.beta_dot
        if alpha:
            B1, B2 = kernel.antiderivatives()
            value = value + 2 * alpha * B1 + alpha**2 * B2
            slope = slope + 2 * alpha * kernel.beta + alpha**2 * B1
        self._inv_mf = kernel.beta_dot[0]
        self.levels = _graded_levels(value, slope, kernel.dt, grading_tolerance, kernel.beta)

    @property
    def times(self) -> np.ndarray:
        """The accepted times t_0 = 0, …, t_m."""
        return self._t[: self._k]

    @property
    def values(self) -> np.ndarray:
        """g at the accepted times, shape (m+1, n)."""
        return self._g[: self._k]

    def accept(self, t: float, g: np.ndarray) -> None:
        """Record an accepted step; times must not decrease (an equal time replaces the last value)."""
        g = np.asarray(g, dtype=float)
        k = self._k
        if k and t < self._t[k - 1] - 1e-14:
            raise ValueError(f"history time {t} precedes the last accepted time {self._t[k - 1]}")
        if k and abs(t - self._t[k - 1]) <= 1e-14:
            self._g[k - 1] = g
            if k > 1:
                self._s[k - 1] = (g - self._g[k - 2]) / (self._t[k - 1] - self._t[k - 2])
        else:
            if k == len(self._t):
                self._t = np.concatenate([self._t, np.zeros(k)])
                self._g = np.concatenate([self._g, np.zeros_like(self._g)])
                self._s = np.concatenate([self._s, np.zeros_like(self._s)])
            self._t[k] = t
            self._g[k] = g
            self._s[k] = (g - self._g[k - 1]) / (t - self._t[k - 1]) if k else 0.0
            self._k = k + 1
        self._cache = (None, None, None)

    def _beta_sum(self, lags, x):
        """Σ_j C(lags_j) x_j by Hermite spreading onto each level's grid (lags within the sampled range)."""
        k = self.kernel
        if lags.max() > k.t_max * (1 + 1e-12):
            raise ValueError(f"kernel lag {lags.max():.6g} outside the sampled range [0, {k.t_max:.6g}]")
        out = np.zeros(k.n)
        for level in self.levels:
            sel = (lags >= level.start) & (lags < level.stop)
            if sel.any():
                out += level.spread(lags[sel], x[sel])
        return out

    def split(self, t: float):
        """(H_known, Q): H(t) = H_known + Q @ g(t) for a trial time t ≥ the last accepted time."""
        if self._cache[0] == t:
            return self._cache[1], self._cache[2]
        if self._k == 0:
            raise ValueError("the history is empty: accept (0, g(0)) first")
        tk = self.times
        h = t - tk[-1]
        if h < -1e-12:
            raise ValueError(f"trial time {t} precedes the last accepted time {tk[-1]}")
        n = self.kernel.n
        slopes = self._s[: self._k]                     # s_j on the piece ending at t_j (s_0 = 0)
        known = np.zeros(n)
        m = self._k - 1
        if m >= 1:
            jumps = slopes[1:] - slopes[:-1]            # Δs_j at t_j, j = 0..m-1
            known += self._beta_sum(t - tk[:m], jumps)
        if h > 1e-14:
            bh = self._matrix_at(h)
            known -= bh @ (self.values[-1] / h + slopes[-1])
            Q = bh / h - self._inv_mf
        else:
            # The limit h → 0: β(h)/h → β̇(0) = M_F⁻¹ and β(h) s_m → 0.
            Q = np.zeros((n, n))
            known -= self._inv_mf @ self.values[-1]
        self._cache = (t, known, Q)
        return known, Q

    def _matrix_at(self, lag: float) -> np.ndarray:
        """C(lag) = β + 2αB₁ + α²B₂ at one lag as an n×n matrix (β(lag) when α = 0)."""
        level = next(lv for lv in self.levels if lag < lv.stop)
        return level.matrix_at(lag)


@dataclass(frozen=True, eq=False)
class _Level:
    """One level of the graded kernel grid: nodes start + k·spacing, k = 0..K, for lags in [start, stop).

    ``value`` and ``slope`` are (n, (K+1)·n) layouts (slope pre-multiplied by the spacing), so that
    Σ_k C_k x_k is one matrix–vector product.
    """

    start: float
    stop: float
    spacing: float
    value: np.ndarray
    slope: np.ndarray

    @property
    def nodes(self) -> int:
        return self.value.shape[1] // self.value.shape[0]

    def spread(self, lags, x):
        xg = np.clip((lags - self.start) / self.spacing, 0.0, self.nodes - 1 - 1e-12)
        i = np.floor(xg).astype(np.int64)
        u = xg - i
        top = int(i.max()) + 2
        # Node weights of every lag (value weights for S, slope weights for T) as one sparse (2·top × K)
        # matrix, so that the spreading is a sparse–dense product over K lags rather than K·n scatters.
        K = len(lags)
        rows = np.concatenate([i, i + 1, top + i, top + i + 1])
        cols = np.tile(np.arange(K), 4)
        w = np.concatenate([(1 + 2 * u) * (1 - u) ** 2, u * u * (3 - 2 * u), u * (1 - u) ** 2, u * u * (u - 1)])
        ST = sp.csr_matrix((w, (rows, cols)), shape=(2 * top, K)) @ x
        n = x.shape[1]
        return self.value[:, : top * n] @ ST[:top].ravel() + self.slope[:, : top * n] @ ST[top:].ravel()

    def matrix_at(self, lag):
        n = self.value.shape[0]
        j = min(int(np.floor((lag - self.start) / self.spacing)), self.nodes - 2)
        pair = slice(j * n, (j + 2) * n)
        value = self.value[:, pair].reshape(n, 2, n).transpose(1, 0, 2)
        slope = self.slope[:, pair].reshape(n, 2, n).transpose(1, 0, 2) / self.spacing
        return _hermite(value, slope, self.spacing, np.array([lag - self.start - j * self.spacing]))[0]


def _layout(a):
    """(K, n, n) → (n, K·n) so that Σ_k a_k x_k is one matrix–vector product."""
    K, n, _ = a.shape
    return np.ascontiguousarray(a.transpose(1, 0, 2)).reshape(n, K * n)


def _graded_levels(value, slope, dt, tol, beta_scale, max_level=8):
    """Split the lag axis into levels of spacing dt·2^ℓ on which cubic Hermite interpolation of C stays
    within ``tol`` · max|β| (measured at every fine grid point, not estimated). The scale is β's, not
    C's: the α² B₂ part of C grows with the lag, but its errors are errors in u_Γ and must stay small absolutely.

    The kernel's fine structure is at short lags (the far field's high frequencies are damped by
    ζω²t), so coarse spacings serve the long history: the cost of a history sum falls from O(t/dt)
    grid nodes to a few hundred, while the interpolation error stays at or below the fine grid's own.
    Level ℓ has its nodes at multiples of 2^ℓ fine steps; the lags beyond the last level's last node
    (up to the end of the kernel) are served by a fine tail level.
    """
    J = len(value)
    scale = float(np.abs(beta_scale).max()) or 1.0
    lag = np.arange(J) * dt
    starts = [0]                                    # fine-grid index where each level begins
    for level in range(1, max_level + 1):
        step = 2**level
        coarse = np.arange(0, J, step)
        if len(coarse) < 4:
            break
        h = step * dt
        err = np.zeros(J)
        for c0 in range(0, coarse[-1], 256):        # in chunks: J·n² at N = 24 would not fit at once
            sl = slice(c0, min(coarse[-1], c0 + 256))
            nodes = coarse[c0 // step: (sl.stop - 1) // step + 2]     # the coarse nodes around this chunk
            interp = _hermite(value[nodes], slope[nodes], h, lag[sl] - nodes[0] * dt)
            err[sl] = np.abs(interp - value[sl]).max(axis=(1, 2))
        bad = np.flatnonzero(err > tol * scale)
        begin = max(int(np.ceil((bad[-1] + 1 if len(bad) else 0) / step)) * step, starts[-1])
        if begin + 2 * step > coarse[-1]:
            break                                   # this spacing would serve (almost) nothing
        starts.append(begin)
    levels = []
    for level, begin in enumerate(starts):
        step = 2**level
        end = starts[level + 1] if level + 1 < len(starts) else (J - 1) // step * step
        if end > begin:
            idx = np.arange(begin, end + 1, step)
            levels.append(_level(value, slope, idx, dt, step, begin, end))
    last = levels[-1]
    tail = int(round(last.start / dt)) + (last.nodes - 1) * int(round(last.spacing / dt))
    if tail < J - 1:
        levels.append(_level(value, slope, np.arange(tail, J), dt, 1, tail, J - 1))
    levels[-1] = replace(levels[-1], stop=np.inf)
    return levels


def _level(value, slope, idx, dt, step, begin, end):
    h = step * dt
    return _Level(start=begin * dt, stop=end * dt, spacing=h, value=_layout(value[idx]),
                  slope=_layout(slope[idx]) * h)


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
        self._alpha = alpha = _check_stabilization(alpha)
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
