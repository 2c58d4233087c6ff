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
history, which is what the recursive representation (:class:`hexbem.modalconvolution.ModalConvolution`)
removes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp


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


def check_stabilization(alpha) -> float:
    """The boundary equation's feedback rate α (1/ω0), checked: finite and ≥ 0 (0 turns the feedback off)."""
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
        self.stabilization = alpha = check_stabilization(stabilization)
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
